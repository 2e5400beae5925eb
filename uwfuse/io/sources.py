"""Open a dive log (``.mcap`` file or mission folder) as a :class:`~uwfuse.io.frames.Source`.

Also the small pieces both readers share: sensor descriptions (camera.yaml / sonar.yaml keys,
the same keys as the MCAP metadata records ``uwfuse.camera`` / ``uwfuse.sonar``), extrinsics,
and the conversion of decoded pixels to the grayscale images the estimators track on.

Sensor description keys (docs/design.md, "Folder input"):

- camera: ``fx, fy, cx, cy`` (px), ``distortion`` (OpenCV order), optional ``width, height``,
  ``T_body_sensor``; for video, optional ``start_time`` (s) and ``fps``.
- sonar: ``range_min_m, range_max_m, fov_deg`` (even bins/beams across the fan), or explicit
  ``ranges_m`` / ``bearings_deg`` lists (uneven); ``layout: polar|cartesian``; for Cartesian
  fans ``origin_col, origin_row, m_per_px``; ``T_body_sensor``.

``T_body_sensor`` may be a 4×4 nested list, 16 numbers (row-major), 6 numbers
``[x, y, z, roll_deg, pitch_deg, yaw_deg]`` or a table ``{xyz = [...], rpy_deg = [...]}``.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from uwfuse.errors import InputError, StreamNotFoundError
from uwfuse.geometry import make_T, rpy_to_matrix
from uwfuse.io.frames import CameraInfo, SonarGeometry, Source, StreamInfo

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".npy")


def open_source(
    path: str | Path,
    config: Any = None,
    camera_topic: str | None = None,
    sonar_topic: str | None = None,
) -> Source:
    """Open ``path`` (an ``.mcap`` file or a mission folder) for streaming.

    ``config`` is an :class:`~uwfuse.estimate.config.EstimateConfig` (defaults when None);
    topics choose among several camera/sonar streams of an MCAP file.
    """
    from uwfuse.estimate.config import EstimateConfig

    cfg = config if config is not None else EstimateConfig()
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file or folder")
    if p.is_dir():
        from uwfuse.io.folder_reader import FolderSource

        if camera_topic or sonar_topic:
            raise InputError(f"{p}: --camera-topic/--sonar-topic apply to MCAP input only")
        return FolderSource(p, cfg)
    if p.suffix.lower() == ".mcap":
        from uwfuse.io.mcap_reader import McapSource

        return McapSource(p, cfg, camera_topic=camera_topic, sonar_topic=sonar_topic)
    raise InputError(f"{p}: not an .mcap file or a mission folder")


def input_files(path: str | Path) -> list[Path]:
    """The input file itself, or every file below an input folder, sorted."""
    p = Path(path)
    return [p] if p.is_file() else sorted(f for f in p.rglob("*") if f.is_file())


def describe_streams(streams: list[StreamInfo], limit: int = 12) -> str:
    """``/odom (nav_msgs/msg/Odometry, 2639 msgs), ...`` for error messages."""
    parts = [f"{s.name} ({s.message_type}, {s.count} msgs)" for s in streams[:limit]]
    if len(streams) > limit:
        parts.append(f"... {len(streams) - limit} more")
    return ", ".join(parts) if parts else "nothing readable"


def no_stream_error(what: str, where: str | Path, streams: list[StreamInfo]) -> StreamNotFoundError:
    return StreamNotFoundError(
        f"no {what} stream found in {where}; it has: {describe_streams(streams)}"
    )


# ----------------------------------------------------------------------------- extrinsics


def extrinsic_matrix(value: Any, default6: tuple[float, ...], where: str = "") -> np.ndarray:
    """``T_body_sensor`` (4×4) from any accepted spelling (module docstring); ``None`` →
    ``default6`` = [x, y, z, roll_deg, pitch_deg, yaw_deg]."""
    if value is None:
        value = list(default6)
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


def _num(d: dict, key: str, where: str, default: float | None = None) -> float:
    v = d.get(key, default)
    if v is None:
        raise InputError(f"{where}missing key '{key}'")
    try:
        return float(v)
    except (TypeError, ValueError):
        raise InputError(f"{where}key '{key}': not a number: {v!r}") from None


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


def require_intrinsics(cfg: Any, what: str) -> None:
    """A camera without intrinsics is an :class:`InputError` unless the ``[estimate]`` config
    sets ``camera_intrinsics`` (to anything but its default), which is then used."""
    from uwfuse.estimate.config import EstimateConfig

    if tuple(cfg.camera_intrinsics) == tuple(EstimateConfig().camera_intrinsics):
        raise InputError(
            f"{what}; give them, or set camera_intrinsics = [fx, fy, cx, cy] in the "
            "[estimate] config"
        )
    logging.getLogger("uwfuse").info("%s; using [estimate] camera_intrinsics", what)


def camera_info_from_mapping(
    d: dict[str, Any] | None, width: int, height: int, cfg: Any, where: str = ""
) -> CameraInfo:
    """CameraInfo from camera.yaml-style keys, falling back to the [estimate] defaults."""
    d = d or {}
    fx0, fy0, cx0, cy0 = cfg.camera_intrinsics
    width = int(d.get("width", width))
    height = int(d.get("height", height))
    fx = _num(d, "fx", where, fx0)
    fy = _num(d, "fy", where, fy0)
    cx = _num(d, "cx", where, cx0 if cx0 >= 0 else (width - 1) / 2.0)
    cy = _num(d, "cy", where, cy0 if cy0 >= 0 else (height - 1) / 2.0)
    D = np.asarray(d.get("distortion", d.get("D", [])) or [], dtype=float).ravel()
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    T = extrinsic_matrix(d.get("T_body_sensor"), cfg.camera_extrinsic, where)
    return CameraInfo(width=width, height=height, K=K, D=D, T_body_sensor=T)


def sonar_geometry_from_mapping(
    d: dict[str, Any] | None,
    shape: tuple[int, int],
    cfg: Any,
    where: str = "",
    layout: str | None = None,
) -> SonarGeometry:
    """SonarGeometry for frames of ``shape`` (rows, cols) from sonar.yaml-style keys.

    Polar: rows = range bins, cols = beams. Cartesian fan (``layout: cartesian``): apex at
    (``origin_col``, ``origin_row``) px (default bottom centre), ``m_per_px`` (default
    ``range_max_m / rows``); missing keys fall back to the ``[estimate.fan]`` config.
    """
    d = d or {}
    fan = cfg.fan
    layout = str(d.get("layout", layout or "polar")).lower()
    if layout not in ("polar", "cartesian"):
        raise InputError(f"{where}layout must be 'polar' or 'cartesian', got {layout!r}")
    T = extrinsic_matrix(d.get("T_body_sensor"), cfg.sonar_extrinsic, where)
    rmin = _num(d, "range_min_m", where, fan.range_min_m)
    rmax = _num(d, "range_max_m", where, fan.range_max_m)
    fov = math.radians(_num(d, "fov_deg", where, fan.fov_deg))
    if not (rmax > rmin >= 0 and 0 < fov < 2 * math.pi):
        raise InputError(f"{where}need 0 ≤ range_min_m < range_max_m and 0 < fov_deg < 360")
    rows, cols = shape
    if layout == "cartesian":
        oc = _num(d, "origin_col", where, fan.origin_col)
        orow = _num(d, "origin_row", where, fan.origin_row)
        s = _num(d, "m_per_px", where, fan.m_per_px)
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
            ranges, bearings, T, cartesian_origin_px=(oc, orow), cartesian_m_per_px=s
        )
    if "ranges_m" in d:
        ranges = np.asarray(d["ranges_m"], dtype=float).ravel()
    else:
        ranges = np.linspace(rmin, rmax, rows)
    if "bearings_deg" in d:
        bearings = np.radians(np.asarray(d["bearings_deg"], dtype=float).ravel())
    else:
        bearings = np.linspace(-fov / 2, fov / 2, cols)
    if len(ranges) != rows or len(bearings) != cols:
        raise InputError(
            f"{where}geometry has {len(ranges)} ranges × {len(bearings)} beams but frames are "
            f"{rows} × {cols} (rows = range bins, cols = beams)"
        )
    if np.any(np.diff(ranges) <= 0) or np.any(np.diff(bearings) <= 0):
        raise InputError(f"{where}ranges and bearings must increase")
    ap = math.radians(_num(d, "vertical_aperture_deg", where, 20.0))
    return SonarGeometry(ranges, bearings, T, vertical_aperture_rad=ap)


# ----------------------------------------------------------------------------- pixels


def to_gray(img: np.ndarray, order: str = "bgr") -> np.ndarray:
    """Decoded pixels → one channel (uint8 or uint16 kept as is). ``order``: channel order of
    3/4-channel input ("bgr", "rgb", "bgra", "rgba")."""
    import cv2

    if img.ndim == 2:
        return img
    if img.ndim == 3 and img.shape[2] == 1:
        return img[:, :, 0]
    codes = {
        ("bgr", 3): cv2.COLOR_BGR2GRAY,
        ("rgb", 3): cv2.COLOR_RGB2GRAY,
        ("bgra", 4): cv2.COLOR_BGRA2GRAY,
        ("rgba", 4): cv2.COLOR_RGBA2GRAY,
        ("bgr", 4): cv2.COLOR_BGRA2GRAY,
        ("rgb", 4): cv2.COLOR_RGBA2GRAY,
    }
    code = codes.get((order, img.shape[2]))
    if code is None:
        raise InputError(f"cannot convert a {img.shape} image with channel order {order}")
    return cv2.cvtColor(np.ascontiguousarray(img), code)


def read_image_file(path: Path) -> np.ndarray:
    """One image file (png/jpg/tiff/npy) as decoded (colour as BGR)."""
    import cv2

    if path.suffix.lower() == ".npy":
        try:
            a = np.load(path, allow_pickle=False)
        except (OSError, ValueError, EOFError) as e:
            raise InputError(f"{path}: unreadable .npy: {e}") from None
        if a.dtype.kind not in "uif" or a.ndim not in (2, 3):
            raise InputError(f"{path}: unsupported pixel array {a.dtype} {a.shape}")
        return a
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{path}: cannot decode image")
    return img


# ----------------------------------------------------------------------------- warnings

#: (kind, key) pairs already logged by this process: a fault seen by several tasks (or by the
#: reader and again by the pipeline) is logged once
_LOGGED: set[tuple[str, str]] = set()
_PER_KIND: dict[str, int] = {}
#: warnings of one kind logged at WARNING before the rest go to DEBUG
LOG_PER_KIND = 5


def reset_warning_log() -> None:
    """Forget which warnings were logged (at the start of each run)."""
    _LOGGED.clear()
    _PER_KIND.clear()


class Warnings:
    """Counted, de-duplicated warnings of one run: ``kind`` → {``key``: message}.

    ``key`` identifies the fault (e.g. the frame time or the byte offset), so a fault seen by
    two overlapping tasks counts once and merging is order-independent. Kinds used:
    ``skipped_frames``, ``duplicate_timestamps``, ``backwards_timestamps``,
    ``reordered_timestamps``, ``gaps``, ``sonar_geometry_changes``, ``mcap_truncated``,
    ``mcap_corrupt_chunks``, ``mcap_corrupt_summary``.
    """

    def __init__(self) -> None:
        self.items: dict[str, dict[str, str]] = {}

    def add(self, kind: str, key: Any, message: str, level: int = 30) -> None:
        """Record (and log once per process, at ``level``, default WARNING) one fault."""
        k = str(key)
        self.items.setdefault(kind, {}).setdefault(k, message)
        if (kind, k) not in _LOGGED:
            _LOGGED.add((kind, k))
            n = _PER_KIND[kind] = _PER_KIND.get(kind, 0) + 1
            lg = logging.getLogger("uwfuse")
            if n <= LOG_PER_KIND:
                lg.log(level, "%s", message)
            else:  # an hour of dropped frames must not flood stderr: the count is in the summary
                lg.debug("%s", message)
            if n == LOG_PER_KIND:
                lg.log(level, "(further %s warnings at -v only; all are counted)", kind)

    def merge(self, other: Warnings | dict[str, dict[str, str]] | None) -> None:
        """Union with another run's warnings (no logging)."""
        if other is None:
            return
        items = other.items if isinstance(other, Warnings) else other
        for kind, d in items.items():
            mine = self.items.setdefault(kind, {})
            for k, msg in d.items():
                mine.setdefault(k, msg)

    def counts(self) -> dict[str, int]:
        return {k: len(v) for k, v in sorted(self.items.items())}

    def summary(self, examples: int = 3) -> dict[str, dict[str, Any]]:
        """``{kind: {"count": n, "examples": [first few messages by key]}}`` (manifest.json)."""

        def order(k: str):
            try:
                return (0, int(k), k)
            except ValueError:
                return (1, 0, k)

        return {
            kind: {"count": len(d), "examples": [d[k] for k in sorted(d, key=order)[:examples]]}
            for kind, d in sorted(self.items.items())
        }
