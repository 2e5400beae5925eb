"""ROS 2 MCAP writing: message definitions and a streaming mission writer.

Schemas are ``ros2msg`` texts assembled from the ``.msg`` files in ``uwfuse/io/msgdefs``
(flat names ``<package>__<Name>.msg``): the top-level definition, then each dependency after
a line of 80 ``=`` and a ``MSG: <package>/<Name>`` line, the layout ``ros2 bag`` and
mcap-ros2-support use. Messages are CDR, written with mcap-ros2-support's ``Writer``.

Topics written by :class:`McapMissionWriter` (times: ``header.stamp`` = log time = publish
time = the sample time, int ns):

- ``/camera/image_raw/compressed`` ``sensor_msgs/msg/CompressedImage`` (format ``png`` or
  ``jpeg``, mono8) or ``/camera/image_raw`` ``sensor_msgs/msg/Image`` (``mono8``);
- ``/camera/camera_info`` ``sensor_msgs/msg/CameraInfo`` (one per image, same stamp;
  ``plumb_bob`` = OpenCV k1 k2 p1 p2 k3);
- ``/sonar/image`` ``marine_acoustic_msgs/msg/ProjectedSonarImage``: ``beam_directions`` unit
  vectors (cos b, sin b, 0) in the sonar frame (X forward along the fan centre, Y starboard,
  Z down; bearing b positive to starboard), ``ranges`` float32 m, ``image.data`` range-major
  (``data[(range_index * beam_count + beam_index) * bytes]``, as sonar_image_proc reads it),
  little-endian uint8 or uint16; ``ping_info.tx_beamwidths`` = vertical aperture (rad) and
  ``rx_beamwidths`` = horizontal beam spacing (rad), one per beam;
- ``/ground_truth/pose`` ``geometry_msgs/msg/PoseStamped``: body FRD in world NED,
  frame_id ``world_ned``;
- ``/depth/pressure`` ``sensor_msgs/msg/FluidPressure``: absolute pressure, Pa, with its
  variance, Pa² (the simulator's water density and surface pressure give depth);
- ``/imu/data`` ``sensor_msgs/msg/Imu``: the AHRS orientation of the body FLU in world ENU
  (REP 103, frame_id ``imu_link``), ``orientation_covariance`` diagonal rad² (a heading
  variance of 1e6: no heading); no rates or accelerations (their covariance[0] = −1).

Metadata records ``uwfuse.camera`` and ``uwfuse.sonar`` carry the same keys as
``camera.yaml`` / ``sonar.yaml`` of the folder layout (values JSON-encoded strings), including
the extrinsics ``T_body_sensor`` (ROS messages have no place for them); readers take the
extrinsics from there, else from their config. ``uwfuse.scenario`` carries the scenario and
its sensor-outage windows.
"""

from __future__ import annotations

import importlib.resources
import json
import re
from typing import IO, Any

import numpy as np

_PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
}  # fmt: skip

SEPARATOR = "=" * 80


def _msgdef_text(pkg: str, name: str) -> str:
    res = importlib.resources.files("uwfuse.io") / "msgdefs" / f"{pkg}__{name}.msg"
    return res.read_text(encoding="utf-8")


def _deps(pkg: str, text: str) -> list[tuple[str, str]]:
    """(package, Name) of the complex field types of one definition, in order."""
    out: list[tuple[str, str]] = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        ftype = line.split()[0]
        if "=" in line[len(ftype) :]:
            continue  # a constant
        base = re.sub(r"\[.*\]$", "", ftype)
        base = base.split("<=")[0]
        if base in _PRIMITIVES:
            continue
        if "/" in base:
            parts = base.split("/")
            dep = (parts[0], parts[-1])
        else:
            dep = (pkg, base)
        if dep not in out:
            out.append(dep)
    return out


def schema_text(datatype: str) -> str:
    """The full ``ros2msg`` schema of ``datatype`` (e.g. ``"sensor_msgs/msg/Image"``)."""
    parts = datatype.split("/")
    pkg, name = parts[0], parts[-1]
    top = _msgdef_text(pkg, name)
    seen: list[tuple[str, str]] = []
    stack = list(reversed(_deps(pkg, top)))
    while stack:
        dep = stack.pop()
        if dep in seen:
            continue
        seen.append(dep)
        stack.extend(reversed(_deps(dep[0], _msgdef_text(*dep))))
    chunks = [top.rstrip("\n")]
    for dpkg, dname in seen:
        chunks.append(f"{SEPARATOR}\nMSG: {dpkg}/{dname}\n{_msgdef_text(dpkg, dname).rstrip()}")
    return "\n".join(chunks) + "\n"


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": int(t_ns // 1_000_000_000), "nanosec": int(t_ns % 1_000_000_000)}


def header_msg(t_ns: int, frame_id: str) -> dict[str, Any]:
    """``std_msgs/Header`` stamped ``t_ns``."""
    return {"stamp": _stamp(t_ns), "frame_id": frame_id}


def pose_msg(position: np.ndarray, quat_wxyz: np.ndarray) -> dict[str, dict[str, float]]:
    """``geometry_msgs/Pose`` of a position (x, y, z) and a quaternion (w, x, y, z)."""
    p, q = position, quat_wxyz
    return {
        "position": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
        "orientation": {"x": float(q[1]), "y": float(q[2]), "z": float(q[3]), "w": float(q[0])},
    }


TOPIC_IMAGE_RAW = "/camera/image_raw"
TOPIC_IMAGE_COMPRESSED = "/camera/image_raw/compressed"
TOPIC_CAMERA_INFO = "/camera/camera_info"
TOPIC_SONAR = "/sonar/image"
TOPIC_POSE = "/ground_truth/pose"
TOPIC_PRESSURE = "/depth/pressure"
TOPIC_IMU = "/imu/data"


class McapMissionWriter:
    """Stream camera images, sonar pings and ground-truth poses into a ROS 2 MCAP.

    ``encoding``: ``"png"`` / ``"jpeg"`` (CompressedImage) or ``"raw"`` (Image mono8).
    Call :meth:`close` (or use as a context manager) to finish the file.
    """

    def __init__(self, output: IO[bytes], encoding: str = "png", jpeg_quality: int = 92):
        from mcap_ros2.writer import Writer

        self._w = Writer(output, chunk_size=4 * 1024 * 1024)
        self.encoding = encoding
        self.jpeg_quality = int(jpeg_quality)
        self._schemas: dict[str, Any] = {}
        self._seq: dict[str, int] = {}

    def _schema(self, datatype: str):
        s = self._schemas.get(datatype)
        if s is None:
            s = self._w.register_msgdef(datatype, schema_text(datatype))
            self._schemas[datatype] = s
        return s

    def _write(self, topic: str, datatype: str, msg: dict, t_ns: int) -> None:
        seq = self._seq.get(topic, 0)
        self._w.write_message(
            topic, self._schema(datatype), msg, log_time=int(t_ns), publish_time=int(t_ns),
            sequence=seq,
        )  # fmt: skip
        self._seq[topic] = seq + 1

    def add_metadata(self, name: str, data: dict[str, Any]) -> None:
        """Metadata record; non-string values are JSON-encoded."""
        self._w.add_metadata(
            name, {k: v if isinstance(v, str) else json.dumps(v) for k, v in data.items()}
        )

    def write_camera(
        self, t_ns: int, image: np.ndarray, frame_id: str = "camera", encoded: bytes | None = None
    ) -> None:
        """One grayscale uint8 frame (H, W); ``encoded``: its png/jpeg bytes if already made."""
        import cv2

        msg: dict[str, Any]
        if encoded is not None and self.encoding != "raw":
            msg = {"header": header_msg(t_ns, frame_id), "format": self.encoding, "data": encoded}
            self._write(TOPIC_IMAGE_COMPRESSED, "sensor_msgs/msg/CompressedImage", msg, t_ns)
            return
        img = np.ascontiguousarray(image, dtype=np.uint8)
        if self.encoding == "raw":
            h, w = img.shape[:2]
            msg = {
                "header": header_msg(t_ns, frame_id), "height": h, "width": w,
                "encoding": "mono8", "is_bigendian": 0, "step": w, "data": img.tobytes(),
            }  # fmt: skip
            self._write(TOPIC_IMAGE_RAW, "sensor_msgs/msg/Image", msg, t_ns)
            return
        if self.encoding == "jpeg":
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        else:
            ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 3])
        if not ok:  # pragma: no cover
            raise RuntimeError("image encoding failed")
        msg = {"header": header_msg(t_ns, frame_id), "format": self.encoding, "data": buf.tobytes()}
        self._write(TOPIC_IMAGE_COMPRESSED, "sensor_msgs/msg/CompressedImage", msg, t_ns)

    def write_camera_info(
        self, t_ns: int, width: int, height: int, K: np.ndarray, D: np.ndarray,
        frame_id: str = "camera",
    ) -> None:  # fmt: skip
        """CameraInfo (plumb_bob, k = K, r = I, p = [K | 0])."""
        P = np.zeros((3, 4))
        P[:, :3] = K
        msg = {
            "header": header_msg(t_ns, frame_id), "height": int(height), "width": int(width),
            "distortion_model": "plumb_bob", "d": [float(x) for x in D],
            "k": [float(x) for x in np.asarray(K).ravel()],
            "r": [float(x) for x in np.eye(3).ravel()],
            "p": [float(x) for x in P.ravel()], "binning_x": 0, "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
        }  # fmt: skip
        self._write(TOPIC_CAMERA_INFO, "sensor_msgs/msg/CameraInfo", msg, t_ns)

    def write_sonar(
        self, t_ns: int, image: np.ndarray, ranges_m: np.ndarray, bearings_rad: np.ndarray,
        vertical_aperture_rad: float, frequency_hz: float, sound_speed_mps: float,
        frame_id: str = "sonar",
    ) -> None:  # fmt: skip
        """One ping: ``image`` (n_ranges, n_beams) uint8 or uint16, rows = ranges."""
        img = np.ascontiguousarray(image)
        if img.dtype == np.uint8:
            dtype = 0
        elif img.dtype == np.uint16:
            dtype = 2
            img = img.astype("<u2", copy=False)
        else:
            raise ValueError(f"sonar image dtype {img.dtype} not uint8/uint16")
        n_ranges, n_beams = img.shape
        b = np.asarray(bearings_rad, float)
        spacing = float(np.abs(np.diff(b)).mean()) if len(b) > 1 else 0.0
        msg = {
            "header": header_msg(t_ns, frame_id),
            "ping_info": {
                "frequency": float(frequency_hz), "sound_speed": float(sound_speed_mps),
                "tx_beamwidths": [float(vertical_aperture_rad)] * n_beams,
                "rx_beamwidths": [spacing] * n_beams,
            },
            "beam_directions": [
                {"x": float(np.cos(a)), "y": float(np.sin(a)), "z": 0.0} for a in b
            ],
            "ranges": [float(r) for r in ranges_m],
            "image": {
                "is_bigendian": False, "dtype": dtype, "beam_count": n_beams,
                "data": img.tobytes(),
            },
        }  # fmt: skip
        self._write(TOPIC_SONAR, "marine_acoustic_msgs/msg/ProjectedSonarImage", msg, t_ns)

    def write_pose(
        self, t_ns: int, position: np.ndarray, quat_wxyz: np.ndarray, frame_id: str = "world_ned"
    ) -> None:
        """Ground-truth pose of the body (FRD) in the world (NED)."""
        msg = {"header": header_msg(t_ns, frame_id), "pose": pose_msg(position, quat_wxyz)}
        self._write(TOPIC_POSE, "geometry_msgs/msg/PoseStamped", msg, t_ns)

    def write_pressure(
        self, t_ns: int, pressure_pa: float, variance_pa2: float, frame_id: str = "depth"
    ) -> None:
        """One absolute pressure reading (Pa) with its variance (Pa², 0 = unknown)."""
        msg = {
            "header": header_msg(t_ns, frame_id),
            "fluid_pressure": float(pressure_pa),
            "variance": float(variance_pa2),
        }
        self._write(TOPIC_PRESSURE, "sensor_msgs/msg/FluidPressure", msg, t_ns)

    def write_imu(
        self, t_ns: int, quat_wxyz: np.ndarray, orientation_cov: list[float],
        frame_id: str = "imu_link",
    ) -> None:  # fmt: skip
        """One orientation (body FLU in world ENU, REP 103) with its 3×3 covariance, row-major;
        angular velocity and acceleration marked absent (covariance[0] = −1)."""
        q = quat_wxyz
        absent = [-1.0] + [0.0] * 8
        zero = {"x": 0.0, "y": 0.0, "z": 0.0}
        msg = {
            "header": header_msg(t_ns, frame_id),
            "orientation": {"x": float(q[1]), "y": float(q[2]), "z": float(q[3]), "w": float(q[0])},
            "orientation_covariance": [float(v) for v in orientation_cov],
            "angular_velocity": zero, "angular_velocity_covariance": absent,
            "linear_acceleration": zero, "linear_acceleration_covariance": absent,
        }  # fmt: skip
        self._write(TOPIC_IMU, "sensor_msgs/msg/Imu", msg, t_ns)

    def close(self) -> None:
        self._w.finish()

    def __enter__(self) -> McapMissionWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
