"""Sensor descriptions: camera.yaml / sonar.yaml keys (the same keys as the MCAP metadata
records ``uwfuse.camera`` / ``uwfuse.sonar``) → :class:`CameraInfo` / :class:`SonarGeometry`,
with the ``[input]`` config for what the input does not say; the mounts come resolved
(:mod:`uwfuse.io.mounts`).

Keys (docs/design.md, "Folder input"):

- camera: ``fx, fy, cx, cy`` (px), ``distortion`` (OpenCV order), optional
  ``distortion_model`` (``plumb_bob``, ``rational_polynomial``, ``equidistant``:
  :mod:`uwfuse.io.camera_model`), ``width, height``, ``T_body_sensor``; for video, optional
  ``start_time`` (s) and ``fps``.
- sonar: ``range_min_m, range_max_m, fov_deg`` (even bins/beams across the fan), or explicit
  ``ranges_m`` / ``bearings_deg`` lists (uneven); ``layout: polar|cartesian``; for Cartesian
  fans ``origin_col, origin_row, m_per_px``; ``T_body_sensor``.

``T_body_sensor`` may be a 4×4 nested list, 16 numbers (row-major), 6 numbers
``[x, y, z, roll_deg, pitch_deg, yaw_deg]`` or a table ``{xyz = [...], rpy_deg = [...]}``.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from uwfuse.errors import InputError
from uwfuse.io.camera_model import check_distortion, check_intrinsics, distortion_model
from uwfuse.io.config import InputConfig
from uwfuse.io.frames import CameraInfo, SonarGeometry
from uwfuse.io.mounts import Mount, extrinsic_matrix

__all__ = [
    "camera_info_from_mapping",
    "extrinsic_matrix",
    "number",
    "parse_metadata_values",
    "require_intrinsics",
    "sonar_geometry_from_mapping",
]


def number(d: dict, key: str, where: str, default: float | None = None) -> float:
    """``d[key]`` (or ``default``) as a finite float; :class:`InputError` naming the key."""
    v = d.get(key, default)
    if v is None:
        raise InputError(f"{where}missing key '{key}'")
    try:
        x = float(v)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{where}key '{key}': not a number: {v!r}") from None
    if not math.isfinite(x):
        raise InputError(f"{where}key '{key}': not a finite number: {v!r}")
    return x


def _size(d: dict, key: str, where: str, default: int) -> int:
    v = number(d, key, where, default)
    if v != int(v) or not 0 < v <= 1_000_000:
        raise InputError(f"{where}key '{key}': need a whole number of pixels in 1…1e6, got {v!r}")
    return int(v)


def _numbers(d: dict, key: str, where: str) -> np.ndarray:
    """A list of finite numbers (:class:`InputError` naming the key otherwise)."""
    try:
        a = np.asarray(d[key], dtype=float).ravel()
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{where}key '{key}': not a list of numbers") from None
    if not np.all(np.isfinite(a)):
        raise InputError(f"{where}key '{key}': not finite")
    return a


def parse_metadata_values(d: dict[str, str]) -> dict[str, Any]:
    """MCAP metadata values are strings: parse each as YAML (numbers, lists)."""
    import yaml

    out = {}
    for k, v in d.items():
        try:
            out[k] = yaml.safe_load(v) if isinstance(v, str) else v
        except yaml.YAMLError:
            out[k] = v
    return out


def require_intrinsics(cfg: InputConfig, what: str) -> None:
    """A camera without intrinsics is an :class:`InputError` unless the ``[input]`` config
    sets ``camera_intrinsics``, which is then used."""
    if cfg.camera_intrinsics is None:
        raise InputError(
            f"{what}; give them, or set camera_intrinsics = [fx, fy, cx, cy] in the [input] config"
        )
    logging.getLogger("uwfuse").info("%s; using [input] camera_intrinsics", what)


def camera_info_from_mapping(
    d: dict[str, Any] | None,
    width: int,
    height: int,
    cfg: InputConfig,
    mount: Mount,
    where: str = "",
) -> CameraInfo:
    """CameraInfo from camera.yaml-style keys, falling back to the [input] config; the
    intrinsics pass :func:`~uwfuse.io.camera_model.check_intrinsics` (or ``[input]
    accept_intrinsics``); the mount as resolved (:func:`uwfuse.io.mounts.resolve_mount`)."""
    d = d or {}
    fx0, fy0, cx0, cy0 = cfg.camera_intrinsics or (None, None, -1.0, -1.0)
    width = _size(d, "width", where, width)
    height = _size(d, "height", where, height)
    fx = number(d, "fx", where, fx0)
    fy = number(d, "fy", where, fy0)
    cx = number(d, "cx", where, cx0 if cx0 >= 0 else (width - 1) / 2.0)
    cy = number(d, "cy", where, cy0 if cy0 >= 0 else (height - 1) / 2.0)
    model = distortion_model(d.get("distortion_model"), where)
    check_intrinsics(fx, fy, cx, cy, width, height, model, cfg.accept_intrinsics, where)
    try:
        D = np.asarray(d.get("distortion", d.get("D", [])) or [], dtype=float).ravel()
    except (TypeError, ValueError) as e:
        raise InputError(f"{where}key 'distortion': not a list of numbers ({e})") from None
    if not np.all(np.isfinite(D)):
        raise InputError(f"{where}key 'distortion': not finite: {D.tolist()}")
    check_distortion(D, model, where)
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return CameraInfo(
        width=width,
        height=height,
        K=K,
        D=D,
        T_body_sensor=mount.T,
        distortion_model=model,
        mount_source=mount.source,
    )


def sonar_geometry_from_mapping(
    d: dict[str, Any] | None,
    shape: tuple[int, int],
    cfg: InputConfig,
    mount: Mount,
    where: str = "",
    layout: str | None = None,
) -> SonarGeometry:
    """SonarGeometry for frames of ``shape`` (rows, cols) from sonar.yaml-style keys.

    Polar: rows = range bins, cols = beams. Cartesian fan (``layout: cartesian``): apex at
    (``origin_col``, ``origin_row``) px (default bottom centre), ``m_per_px`` (default
    ``range_max_m / rows``); missing keys fall back to the ``[input.fan]`` config.
    """
    d = d or {}
    fan = cfg.fan
    layout = str(d.get("layout", layout or "polar")).lower()
    if layout not in ("polar", "cartesian"):
        raise InputError(f"{where}layout must be 'polar' or 'cartesian', got {layout!r}")
    T, src = mount.T, mount.source
    rmin = number(d, "range_min_m", where, fan.range_min_m)
    rmax = number(d, "range_max_m", where, fan.range_max_m)
    fov = math.radians(number(d, "fov_deg", where, fan.fov_deg))
    if not (rmax > rmin >= 0 and 0 < fov < 2 * math.pi):
        raise InputError(f"{where}need 0 ≤ range_min_m < range_max_m and 0 < fov_deg < 360")
    rows, cols = shape
    if layout == "cartesian":
        oc = number(d, "origin_col", where, fan.origin_col)
        orow = number(d, "origin_row", where, fan.origin_row)
        s = number(d, "m_per_px", where, fan.m_per_px)
        if oc < 0:
            oc = (cols - 1) / 2.0
        if orow < 0:
            orow = rows - 1.0
        if s <= 0:
            s = rmax / rows
        n_r = max(2, int(round((rmax - rmin) / s)))
        n_b = max(2, int(round(fov * rmax / s)))
        ranges = np.linspace(rmin, rmax, n_r)
        bearings = np.linspace(-fov / 2, fov / 2, n_b)
        return SonarGeometry(
            ranges,
            bearings,
            T,
            cartesian_origin_px=(oc, orow),
            cartesian_m_per_px=s,
            mount_source=src,
        )
    if "ranges_m" in d:
        ranges = _numbers(d, "ranges_m", where)
    else:
        ranges = np.linspace(rmin, rmax, rows)
    if "bearings_deg" in d:
        bearings = np.radians(_numbers(d, "bearings_deg", where))
    else:
        bearings = np.linspace(-fov / 2, fov / 2, cols)
    if len(ranges) != rows or len(bearings) != cols:
        raise InputError(
            f"{where}geometry has {len(ranges)} ranges × {len(bearings)} beams but frames are "
            f"{rows} × {cols} (rows = range bins, cols = beams)"
        )
    if np.any(np.diff(ranges) <= 0) or np.any(np.diff(bearings) <= 0):
        raise InputError(f"{where}ranges and bearings must increase")
    ap = math.radians(number(d, "vertical_aperture_deg", where, 20.0))
    return SonarGeometry(ranges, bearings, T, vertical_aperture_rad=ap, mount_source=src)
