"""Where each sensor's mount ``T_body_sensor`` comes from, in order (docs/design.md, "Mounts"):

1. the ``[input]`` config's ``camera_extrinsic`` / ``sonar_extrinsic``, when set;
2. the log's own description: ``camera.yaml`` / ``sonar.yaml`` ``T_body_sensor``, or the MCAP
   metadata records ``uwfuse.camera`` / ``uwfuse.sonar``;
3. the log's transform tree: ``/tf_static``, then ``/tf`` at the sensor's first message,
   from ``[input] body_frame`` to the message's ``header.frame_id``
   (:mod:`uwfuse.io.tf_tree` converts it);
4. with ``[input] assume_mounts = true``: :data:`ASSUMED` (warning ``assumed_mounts``);

else :class:`MountNotFound`, naming the frame and the places looked. When the description
(2.) wins but ``/tf_static`` also gives the mount and the two differ by more than
:data:`DISAGREE_M` or :data:`DISAGREE_DEG`, warning ``mount_disagrees_with_tf`` names both.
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
#: a described mount and /tf_static's disagree beyond this translation (m) ...
DISAGREE_M = 0.01
#: ... or this rotation angle (deg, the angle of ``R_a⁻¹ R_b``)
DISAGREE_DEG = 0.5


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
    tf_static: Callable[[], Mount | None] | None = None,
) -> Mount:
    """The mount of sensor ``kind`` ("camera" / "sonar") by the order of the module docstring.

    ``described``: the log's ``T_body_sensor`` value (None: absent), found in
    ``described_name``; ``tf``: looks the mount up in the log's transforms, returning (the
    mount or None, the sensor's frame id, why none), having looked in ``tf_places``;
    ``tf_static``: the mount ``/tf_static`` alone gives (or None), compared with a described
    one (:func:`warn_if_disagree`)."""
    key = config_key(kind)
    value = getattr(cfg, key)
    if value is not None:
        return Mount(extrinsic_matrix(value, f"[input] {key}: "), "config")
    if described is not None:
        used = Mount(extrinsic_matrix(described, where), described_name)
        other = tf_static() if tf_static is not None else None
        if other is not None:
            warn_if_disagree(kind, used, other, where, warnings)
        return used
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


def mount_difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(translation distance m, rotation angle deg) between two 4×4 mounts."""
    d = float(np.linalg.norm(np.asarray(a)[:3, 3] - np.asarray(b)[:3, 3]))
    R = np.asarray(a)[:3, :3].T @ np.asarray(b)[:3, :3]
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    return d, float(np.degrees(np.arccos(c)))


def warn_if_disagree(kind: str, used: Mount, other: Mount, where: str, warnings: Warnings) -> None:
    """Warning ``mount_disagrees_with_tf`` when ``used`` (the one taken) and ``other`` differ
    by more than :data:`DISAGREE_M` / :data:`DISAGREE_DEG`; both are named, [x, y, z] m and
    [roll, pitch, yaw] deg in the body FRD."""
    d, ang = mount_difference(used.T, other.T)
    if d <= DISAGREE_M and ang <= DISAGREE_DEG:
        return

    def show(m: Mount) -> str:
        r = mount_record(m)
        xyz = ", ".join(f"{v:.3f}" for v in r["xyz_m"])
        rpy = ", ".join(f"{v:.2f}" for v in r["rpy_deg"])
        return f"{m.source} (xyz [{xyz}] m, rpy [{rpy}] deg)"

    warnings.add(
        "mount_disagrees_with_tf",
        kind,
        f"{where}{kind} mount: {show(used)} and {show(other)} differ by {d:.3f} m and "
        f"{ang:.2f} deg; using {used.source}",
    )


def mount_record(m: Mount) -> dict[str, Any]:
    """``{"source", "xyz_m", "rpy_deg"}`` of a mount for ``manifest.json`` (Z-Y-X Euler)."""
    from uwfuse.geometry import matrix_to_rpy

    T = np.asarray(m.T, dtype=float)
    return {
        "source": m.source,
        "xyz_m": [float(v) for v in T[:3, 3]],
        "rpy_deg": [float(v) for v in np.degrees(matrix_to_rpy(T[:3, :3]))],
    }
