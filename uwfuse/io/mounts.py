"""Where each sensor's mount ``T_body_sensor`` comes from, in order (docs/design.md, "Mounts"):

1. the ``[input]`` config's ``camera_extrinsic`` / ``sonar_extrinsic``, when set;
2. the log's own description: ``camera.yaml`` / ``sonar.yaml`` ``T_body_sensor``, or the MCAP
   metadata records ``uwfuse.camera`` / ``uwfuse.sonar``;
3. the log's transform tree: ``/tf_static``, then ``/tf`` at the sensor's first message,
   from ``[input] body_frame`` to the message's ``header.frame_id``
   (:mod:`uwfuse.io.tf_tree` converts it);
4. with ``[input] assume_mounts = true``: :data:`ASSUMED` (warning ``assumed_mounts``);

else :class:`MountNotFound`, naming the frame and the places looked.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from uwfuse.errors import InputError
from uwfuse.geometry import make_T, rpy_to_matrix
from uwfuse.io.config import InputConfig
from uwfuse.io.warnings import Warnings

#: the mounts ``assume_mounts`` takes, [x, y, z, roll_deg, pitch_deg, yaw_deg] in the body FRD:
#: a camera looking forward (optical z = body x, x = body y, y = body z), a level sonar
#: looking forward
ASSUMED = {"camera": (0.0, 0.0, 0.0, 90.0, 0.0, 90.0), "sonar": (0.0,) * 6}


def extrinsic_matrix(value: Any, where: str = "") -> np.ndarray:
    """``T_body_sensor`` (4×4) from any accepted spelling: a 4×4 nested list, 16 numbers
    (row-major), ``[x, y, z, roll_deg, pitch_deg, yaw_deg]``, a table ``{xyz, rpy_deg}``, or a
    YAML string of one of those."""
    if isinstance(value, str):
        import yaml

        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError:
            raise InputError(f"{where}T_body_sensor: not valid YAML: {value[:60]!r}") from None
    try:
        if isinstance(value, dict):
            xyz = np.asarray(value.get("xyz", [0, 0, 0]), dtype=float).reshape(3)
            rpy = np.radians(np.asarray(value.get("rpy_deg", [0, 0, 0]), dtype=float).reshape(3))
            return make_T(rpy_to_matrix(*rpy), xyz)
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise InputError(f"{where}T_body_sensor: not numbers: {e}") from None
    if not np.all(np.isfinite(a)):
        raise InputError(f"{where}T_body_sensor: not finite")
    if a.size == 6:
        return make_T(rpy_to_matrix(*np.radians(a[3:6])), a[:3])
    if a.size == 16:
        T = a.reshape(4, 4)
        R = T[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
            raise InputError(f"{where}T_body_sensor: rotation block is not a proper rotation")
        return T.copy()
    raise InputError(
        f"{where}T_body_sensor: expected 4×4, 16 or 6 numbers, got {a.size} (shape {a.shape})"
    )


@dataclass(frozen=True)
class Mount:
    """A sensor's ``T_body_sensor`` (4×4, body FRD) and where it came from (``"config"``,
    ``"camera.yaml"``, ``"mcap metadata uwfuse.camera"``, ``"/tf_static base_link→cam"``...)."""

    T: np.ndarray
    source: str


class MountNotFound(InputError):
    """No mount for a sensor: ``kind``, its ``frame`` id (or None) and the places looked."""

    def __init__(self, kind: str, frame: str | None, looked: list[str], detail: str = ""):
        self.kind, self.frame, self.looked, self.detail = kind, frame, looked, detail
        super().__init__(self.part() + "; " + _HINT)

    def part(self) -> str:
        f = f" (frame '{self.frame}')" if self.frame else ""
        d = f"; {self.detail}" if self.detail else ""
        return f"no mount for the {self.kind}{f}: looked in {', '.join(self.looked)}{d}"


_HINT = (
    "set [input] camera_extrinsic / sonar_extrinsic, or assume_mounts = true for a forward "
    "camera and a level sonar"
)


def combined_error(where: str, errors: list[MountNotFound]) -> InputError:
    """One line for every sensor without a mount."""
    return InputError(f"{where}: " + "; ".join(e.part() for e in errors) + "; " + _HINT)


def config_key(kind: str) -> str:
    return f"{kind}_extrinsic"


def resolve_mount(
    kind: str,
    cfg: InputConfig,
    described: Any,
    described_name: str,
    where: str,
    warnings: Warnings,
    tf: Callable[[], tuple[Mount | None, str | None, str]] | None = None,
    tf_places: list[str] | None = None,
) -> Mount:
    """The mount of sensor ``kind`` ("camera" / "sonar") by the order of the module docstring.

    ``described``: the log's ``T_body_sensor`` value (None: absent), found in
    ``described_name``; ``tf``: looks the mount up in the log's transforms, returning (the
    mount or None, the sensor's frame id, why none), having looked in ``tf_places``."""
    key = config_key(kind)
    value = getattr(cfg, key)
    if value is not None:
        return Mount(extrinsic_matrix(value, f"[input] {key}: "), "config")
    if described is not None:
        return Mount(extrinsic_matrix(described, where), described_name)
    looked = [f"[input] {key}", described_name]
    frame, detail = None, ""
    if tf is not None:
        m, frame, detail = tf()
        if m is not None:
            return m
        looked += tf_places or []
    if cfg.assume_mounts:
        warnings.add(
            "assumed_mounts",
            kind,
            f"{where}no {kind} mount in the log (looked in {', '.join(looked)}); assuming "
            f"{list(ASSUMED[kind])} (assume_mounts)",
        )
        return Mount(extrinsic_matrix(ASSUMED[kind]), "assumed (assume_mounts)")
    raise MountNotFound(kind, frame, looked, detail)


def mount_record(m: Mount) -> dict[str, Any]:
    """``{"source", "xyz_m", "rpy_deg"}`` of a mount for ``manifest.json`` (Z-Y-X Euler)."""
    from uwfuse.geometry import matrix_to_rpy

    T = np.asarray(m.T, dtype=float)
    return {
        "source": m.source,
        "xyz_m": [float(v) for v in T[:3, 3]],
        "rpy_deg": [float(v) for v in np.degrees(matrix_to_rpy(T[:3, :3]))],
    }
