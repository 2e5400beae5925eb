"""ROS 2 message payloads → numpy: images, compressed images, sonar pings, stamps.

- camera: ``sensor_msgs/msg/Image`` (mono8, mono16, rgb8, bgr8, bgra8, rgba8) or
  ``sensor_msgs/msg/CompressedImage`` (jpeg, png).
- sonar: ``marine_acoustic_msgs/msg/ProjectedSonarImage`` (every SonarImageData dtype, data
  range-major as ``sonar_image_proc`` reads it: ``data[(range * n_beams + beam) * size]``).

Beam directions (:mod:`uwfuse.io.sonar_beams`): the current convention X forward, +Y
starboard, Z down (bearing = atan2(y, x), the tilt from their elevation); the older one Z
forward, +Y to port (bearing = atan2(-y, z), as ``sonar_image_proc`` reads it); detected per
message. Bearings come out positive to starboard, increasing along the image columns.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, NamedTuple

import numpy as np

from uwfuse.errors import InputError
from uwfuse.io.camera_model import distortion_model
from uwfuse.io.frames import GroundTruth
from uwfuse.io.images import check_pixels, decode_bytes, to_gray
from uwfuse.io.sonar_beams import Convention, beam_bearings, beam_convention, beam_tilt

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
SONAR = "marine_acoustic_msgs/msg/ProjectedSonarImage"
POSE = "geometry_msgs/msg/PoseStamped"

#: SonarImageData.dtype → numpy dtype (little-endian; byte-swapped when is_bigendian)
SONAR_DTYPES = {
    0: np.uint8,
    1: np.int8,
    2: np.uint16,
    3: np.int16,
    4: np.uint32,
    5: np.int32,
    6: np.uint64,
    7: np.int64,
    8: np.float32,
    9: np.float64,
}

#: sensor_msgs/Image encodings: (numpy dtype, channels, channel order)
IMAGE_ENCODINGS = {
    "mono8": (np.uint8, 1, ""),
    "8uc1": (np.uint8, 1, ""),
    "mono16": (np.uint16, 1, ""),
    "16uc1": (np.uint16, 1, ""),
    "rgb8": (np.uint8, 3, "rgb"),
    "bgr8": (np.uint8, 3, "bgr"),
    "8uc3": (np.uint8, 3, "bgr"),
    "bgra8": (np.uint8, 4, "bgra"),
    "rgba8": (np.uint8, 4, "rgba"),
}


class BadFrame(InputError):
    """One message's payload is corrupt (too short, undecodable): the frame is skipped with a
    warning. Unsupported encodings / dtypes stay :class:`InputError` (the stream is unusable)."""


#: what decoding a message of a damaged-but-parsable schema raises: the frame is skipped
MALFORMED = (BadFrame, AttributeError, TypeError, KeyError, IndexError, ValueError, OverflowError)


def normalize_schema(name: str) -> str:
    """'sensor_msgs/Image' and 'sensor_msgs/msg/Image' → 'sensor_msgs/msg/Image';
    the pre-rename package 'acoustic_msgs' counts as 'marine_acoustic_msgs'."""
    parts = name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if parts[0] == "acoustic_msgs":
        parts[0] = "marine_acoustic_msgs"
    return "/".join(parts)


def stamp_ns(msg: Any, log_time: int) -> int:
    """``header.stamp`` in ns, or the log time when the stamp is zero."""
    st = msg.header.stamp
    t = int(st.sec) * 1_000_000_000 + int(st.nanosec)
    return t if t != 0 else int(log_time)


def decode_image(msg: Any, where: str, max_pixels: int = 50_000_000) -> np.ndarray:
    """sensor_msgs/Image → grayscale array (uint8 or uint16); a declared ``width × height``
    over ``max_pixels`` is :class:`~uwfuse.io.images.OversizedImage`."""
    enc = msg.encoding.lower()
    if enc not in IMAGE_ENCODINGS:
        raise InputError(f"{where}: unsupported image encoding {msg.encoding!r}")
    dt, ch, order = IMAGE_ENCODINGS[enc]
    dtype = np.dtype(dt).newbyteorder(">" if msg.is_bigendian else "<")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    check_pixels(w, h, max_pixels, where)
    buf = np.frombuffer(msg.data, dtype=np.uint8)
    if step < w * ch * dtype.itemsize or len(buf) < step * h:
        raise BadFrame(f"{where}: image data too short for {w}×{h} {msg.encoding}")
    rows = buf[: step * h].reshape(h, step)[:, : w * ch * dtype.itemsize]
    img = np.ascontiguousarray(rows).view(dtype).reshape((h, w, ch) if ch > 1 else (h, w))
    if dtype.byteorder == ">":
        img = img.astype(dtype.newbyteorder("="))
    return to_gray(img, order) if ch > 1 else img


def decode_compressed(msg: Any, where: str, max_pixels: int = 50_000_000) -> np.ndarray:
    """sensor_msgs/CompressedImage (jpeg, png) → grayscale array; the size its header
    declares is checked against ``max_pixels`` before decoding
    (:class:`~uwfuse.io.images.OversizedImage`); an empty or undecodable one is a
    :class:`BadFrame`."""
    fmt = msg.format.lower()
    if fmt and not any(k in fmt for k in ("jpeg", "jpg", "png")):
        raise InputError(f"{where}: unsupported compressed format {msg.format!r}")
    img = decode_bytes(bytes(msg.data), where, max_pixels)
    if img is None:
        raise BadFrame(f"{where}: cannot decode {msg.format or 'compressed'} image")
    order = "rgb" if fmt.startswith("rgb") else "bgr"
    return to_gray(img, order)


class SonarPing(NamedTuple):
    """One decoded ProjectedSonarImage: ``image`` (n_ranges, n_beams), ``ranges_m`` (as the
    message gives them), ``bearings_rad`` (increasing, positive to starboard, in the fan's own
    frame), the beam-direction ``convention``, the fan's ``tilt_rad`` (positive up, 0 when the
    beams give none) and the ping's ``sound_speed`` (m/s, 0 = not given)."""

    image: np.ndarray
    ranges_m: np.ndarray
    bearings_rad: np.ndarray
    convention: Convention
    tilt_rad: float
    sound_speed: float


def decode_sonar(msg: Any, where: str, convention: str = "auto") -> SonarPing:
    """ProjectedSonarImage → :class:`SonarPing`; ``convention`` ``"auto"`` detects the
    beam-direction convention (:func:`~uwfuse.io.sonar_beams.beam_convention`)."""
    im = msg.image
    if int(im.dtype) not in SONAR_DTYPES:
        raise InputError(f"{where}: unknown SonarImageData dtype {im.dtype}")
    dtype = np.dtype(SONAR_DTYPES[int(im.dtype)]).newbyteorder(">" if im.is_bigendian else "<")
    ranges = np.asarray(msg.ranges, dtype=float)
    dirs = np.array([(d.x, d.y, d.z) for d in msg.beam_directions], dtype=float).reshape(-1, 3)
    n_b = int(im.beam_count) or len(dirs)
    n_r = len(ranges)
    if len(dirs) != n_b:
        raise BadFrame(f"{where}: beam_count {n_b} but {len(dirs)} beam_directions")
    if len(im.data) % dtype.itemsize:
        raise BadFrame(f"{where}: {len(im.data)} data bytes is not a whole number of samples")
    data = np.frombuffer(im.data, dtype=dtype)
    if data.size != n_r * n_b:
        raise BadFrame(
            f"{where}: {data.size} samples, expected {n_r} ranges × {n_b} beams = {n_r * n_b}"
        )
    img = data.reshape(n_r, n_b)
    if dtype.byteorder == ">":
        img = img.astype(dtype.newbyteorder("="))
    conv = beam_convention(dirs, convention)
    bearings = beam_bearings(dirs, conv)
    if n_b > 1 and bearings[-1] < bearings[0]:  # beams listed port-last: flip to increasing
        img, bearings = img[:, ::-1], bearings[::-1]
    c = float(getattr(msg.ping_info, "sound_speed", 0.0) or 0.0)
    return SonarPing(img, ranges, bearings, conv, beam_tilt(dirs, conv), c)


def camera_info_values(m: Any, where: str) -> dict[str, Any]:
    """sensor_msgs/CameraInfo → camera.yaml-style keys (fx, fy, cx, cy, distortion,
    distortion_model[, width, height]); an unsupported ``distortion_model`` is refused by name
    here, the values are checked where they are used
    (:func:`~uwfuse.io.sensors.camera_info_from_mapping`)."""
    try:
        K = np.asarray(m.k, dtype=float).reshape(3, 3)
        model = m.distortion_model
        d: dict[str, Any] = dict(fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2])
        d["distortion"] = [float(x) for x in m.d]
        if m.width and m.height:
            d.update(width=int(m.width), height=int(m.height))
    except MALFORMED as e:
        raise InputError(f"{where}: malformed CameraInfo: {e}") from None
    d["distortion_model"] = distortion_model(model, f"{where}: ")
    return d


def ground_truth_from_poses(items: Iterable[tuple[int, Any]]) -> GroundTruth | None:
    """(log_time, geometry_msgs/PoseStamped) → :class:`GroundTruth` sorted by stamp; poses
    that are malformed, not finite or with a zero quaternion are left out. None if none is
    left."""
    from uwfuse.geometry import matrix_to_rpy_batch, quat_wxyz_to_matrix_batch

    t, p, q = [], [], []
    for log_t, m in items:
        try:
            pos, o = m.pose.position, m.pose.orientation
            row = (stamp_ns(m, log_t), (pos.x, pos.y, pos.z), (o.w, o.x, o.y, o.z))
            vals = np.asarray(row[1] + row[2], dtype=float)
        except MALFORMED:
            continue
        if not np.isfinite(vals).all() or not np.linalg.norm(vals[3:]) > 1e-9:
            continue
        t.append(row[0])
        p.append(row[1])
        q.append(row[2])
    if not t:
        return None
    rpy = matrix_to_rpy_batch(quat_wxyz_to_matrix_batch(np.asarray(q, dtype=float)))
    order = np.argsort(np.asarray(t), kind="stable")
    return GroundTruth(
        np.asarray(t, dtype=np.int64)[order], np.asarray(p, dtype=float)[order], rpy[order]
    )
