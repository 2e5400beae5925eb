"""Hand-built ROS 2 MCAP files: the message definitions and a writer of Image, CameraInfo and
ProjectedSonarImage messages, for reader tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

SEP = "=" * 80
HEADER = """builtin_interfaces/Time stamp
string frame_id
"""
TIME = """int32 sec
uint32 nanosec
"""


def _deps(*pairs: tuple[str, str]) -> str:
    return "".join(f"\n{SEP}\nMSG: {name}\n{text}" for name, text in pairs)


COMMON = (("std_msgs/Header", HEADER), ("builtin_interfaces/Time", TIME))
IMAGE_DEF = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
    "uint32 step\nuint8[] data\n" + _deps(*COMMON)
)
COMPRESSED_DEF = "std_msgs/Header header\nstring format\nuint8[] data\n" + _deps(*COMMON)
CAMERA_INFO_DEF = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\n"
    "float64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\n"
    "RegionOfInterest roi\n"
    + _deps(
        *COMMON,
        (
            "sensor_msgs/RegionOfInterest",
            "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
        ),
    )
)
POSE_DEF = "std_msgs/Header header\nPose pose\n" + _deps(
    *COMMON,
    ("geometry_msgs/Pose", "Point position\nQuaternion orientation\n"),
    ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n"),
    ("geometry_msgs/Quaternion", "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"),
)
SONAR_DEF = (
    "std_msgs/Header header\nPingInfo ping_info\ngeometry_msgs/Vector3[] beam_directions\n"
    "float32[] ranges\nSonarImageData image\n"
    + _deps(
        *COMMON,
        (
            "marine_acoustic_msgs/PingInfo",
            "float32 frequency\nfloat32 sound_speed\n"
            "float32[] tx_beamwidths\nfloat32[] rx_beamwidths\n",
        ),
        ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n"),
        (
            "marine_acoustic_msgs/SonarImageData",
            "bool is_bigendian\nuint32 DTYPE_UINT8=0\nuint32 DTYPE_INT8=1\nuint32 DTYPE_UINT16=2\n"
            "uint32 DTYPE_INT16=3\nuint32 DTYPE_UINT32=4\nuint32 DTYPE_INT32=5\n"
            "uint32 DTYPE_UINT64=6\nuint32 DTYPE_INT64=7\nuint32 DTYPE_FLOAT32=8\n"
            "uint32 DTYPE_FLOAT64=9\nuint32 dtype\nuint32 beam_count\nuint8[] data\n",
        ),
    )
)


def header(t_ns: int, frame: str = "") -> dict:
    return {"stamp": {"sec": t_ns // 10**9, "nanosec": t_ns % 10**9}, "frame_id": frame}


class McapFixture:
    """A tiny ROS 2 MCAP writer for tests (one schema per type, registered lazily)."""

    DEFS = {
        "sensor_msgs/msg/Image": IMAGE_DEF,
        "sensor_msgs/msg/CompressedImage": COMPRESSED_DEF,
        "sensor_msgs/msg/CameraInfo": CAMERA_INFO_DEF,
        "geometry_msgs/msg/PoseStamped": POSE_DEF,
        "marine_acoustic_msgs/msg/ProjectedSonarImage": SONAR_DEF,
    }

    def __init__(self, path: Path):
        from mcap_ros2.writer import Writer

        self.fh = open(path, "wb")  # noqa: SIM115
        self.w = Writer(self.fh, chunk_size=256 * 1024)
        self.schemas = {}

    def write(self, topic: str, type_: str, msg: dict, log_ns: int) -> None:
        if type_ not in self.schemas:
            self.schemas[type_] = self.w.register_msgdef(type_, self.DEFS[type_])
        self.w.write_message(topic, self.schemas[type_], msg, log_time=log_ns, publish_time=log_ns)

    def metadata(self, name: str, d: dict) -> None:
        self.w.add_metadata(name, {k: str(v) for k, v in d.items()})

    def close(self) -> None:
        self.w.finish()
        self.fh.close()


def image_mcap(
    path: Path,
    topic: str,
    img: np.ndarray,
    encoding: str,
    stamps_ns: list[int],
    bigendian: bool = False,
    log_delay_ns: int = 0,
) -> Path:
    """An MCAP of one ``sensor_msgs/msg/Image`` topic: ``img`` stamped at each of
    ``stamps_ns``, logged ``log_delay_ns`` after its stamp."""
    f = McapFixture(path)
    for t in stamps_ns:
        f.write(
            topic, "sensor_msgs/msg/Image", image_msg(t, img, encoding, bigendian), t + log_delay_ns
        )
    f.close()
    return path


def image_msg(t_ns: int, img: np.ndarray, encoding: str, bigendian: bool = False) -> dict:
    h, w = img.shape[:2]
    a = img.astype(img.dtype.newbyteorder(">" if bigendian else "<"))
    return {
        "header": header(t_ns),
        "height": h,
        "width": w,
        "encoding": encoding,
        "is_bigendian": int(bigendian),
        "step": a.strides[0],
        "data": a.tobytes(),
    }


def sonar_msg(
    t_ns: int,
    img: np.ndarray,
    ranges: np.ndarray,
    bearings: np.ndarray,
    dtype_code: int,
    z_forward: bool = False,
    bigendian: bool = False,
    tilt_rad: float = 0.0,
    sound_speed: float = 1500.0,
) -> dict:
    """A ProjectedSonarImage of ``img`` (rows = ``ranges``, cols = ``bearings``, rad, positive
    to starboard). Beam directions as the message definition states them (X forward, +Y
    starboard, Z down; the fan pitched up by ``tilt_rad``), or ``z_forward`` as the older
    Oculus driver / the package's migration rule wrote them: (0, −sin b, cos b), +Y to port."""
    if z_forward:
        dirs = [{"x": 0.0, "y": float(-np.sin(b)), "z": float(np.cos(b))} for b in bearings]
    else:
        ce, se = np.cos(tilt_rad), np.sin(tilt_rad)
        dirs = [
            {"x": float(ce * np.cos(b)), "y": float(np.sin(b)), "z": float(-se * np.cos(b))}
            for b in bearings
        ]
    a = img.astype(img.dtype.newbyteorder(">" if bigendian else "<"))
    return {
        "header": header(t_ns, "sonar"),
        "ping_info": {
            "frequency": 9e5,
            "sound_speed": float(sound_speed),
            "tx_beamwidths": [0.35],
            "rx_beamwidths": [0.01],
        },
        "beam_directions": dirs,
        "ranges": [float(r) for r in ranges],
        "image": {
            "is_bigendian": bigendian,
            "dtype": dtype_code,
            "beam_count": len(bearings),
            "data": a.tobytes(),
        },
    }


def camera_info_msg(t_ns: int, w: int, h: int, K: np.ndarray, D: list[float]) -> dict:
    return {
        "header": header(t_ns),
        "height": h,
        "width": w,
        "distortion_model": "plumb_bob",
        "d": D,
        "k": [float(x) for x in K.ravel()],
        "r": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
        "p": [
            float(K[0, 0]),
            0,
            float(K[0, 2]),
            0,
            0,
            float(K[1, 1]),
            float(K[1, 2]),
            0,
            0,
            0,
            1.0,
            0,
        ],
        "binning_x": 0,
        "binning_y": 0,
        "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
    }
