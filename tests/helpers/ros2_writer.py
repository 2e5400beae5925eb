"""A mission folder rewritten as a ROS 2 MCAP the way a vehicle logs it, by a writer that shares
no code with uwfuse (``mcap_ros2.writer.Writer`` and the message definitions written out here):

- ``/camera/image_raw`` ``sensor_msgs/msg/Image`` mono8 (the folder's PNGs, lossless) and
  ``/camera/camera_info`` (``plumb_bob``), frame ``camera_optical_frame``;
- ``/sonar/image`` ``marine_acoustic_msgs/msg/ProjectedSonarImage``: beam directions in the
  current convention (X forward, Y starboard, Z down: ``(cos b, sin b, 0)``), ranges float32,
  data range-major uint8, frame ``sonar_link``;
- the mounts only as ROS transforms (REP 103/105): ``base_link`` (FLU) → ``camera_link`` (FLU,
  x along the lens axis) → ``camera_optical_frame`` (x right, y down, z forward), and
  ``base_link`` → ``sonar_link`` (FLU), on ``/tf_static`` or, with ``tf="dynamic"``, on ``/tf``
  at 5 Hz over the dive (from 2.5 s before it; until 1 s before the first message the camera
  link is logged yawed 30° off, so only a look-up at the message's time finds the mount);
  ``tf=None`` writes none. No uwfuse metadata record.

:func:`write_dvl_mcap` writes ``marine_acoustic_msgs/msg/Dvl`` reports (definition written out
here from UW-APL's) and their frames' transforms on ``/tf_static``.

The folder's ``T_body_sensor`` (body FRD; camera optical, sonar FRD) is turned into ROS's here,
independently of ``uwfuse.io.tf_tree``: with ``F = diag(1, -1, -1)``, the FLU body's pose of the
optical frame is ``F T``, the FLU sonar frame's ``F T F``.
"""

from __future__ import annotations

from decimal import Decimal
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from tests.helpers.foreign_mcap import STAMP, TF_MESSAGE, TWIST_WITH_COV_STAMPED, VECTOR3, msgdef

DEFINITIONS = {
    "sensor_msgs/msg/Image": msgdef(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
        "uint8 is_bigendian\nuint32 step\nuint8[] data\n",
        *STAMP,
    ),
    "sensor_msgs/msg/CameraInfo": msgdef(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n"
        "float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n"
        "uint32 binning_y\nRegionOfInterest roi\n",
        *STAMP,
        (
            "sensor_msgs/RegionOfInterest",
            "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
        ),
    ),
    "marine_acoustic_msgs/msg/ProjectedSonarImage": msgdef(
        "std_msgs/Header header\nPingInfo ping_info\ngeometry_msgs/Vector3[] beam_directions\n"
        "float32[] ranges\nSonarImageData image\n",
        *STAMP,
        (
            "marine_acoustic_msgs/PingInfo",
            "float32 frequency\nfloat32 sound_speed\nfloat32[] tx_beamwidths\n"
            "float32[] rx_beamwidths\n",
        ),
        ("geometry_msgs/Vector3", VECTOR3),
        (
            "marine_acoustic_msgs/SonarImageData",
            "bool is_bigendian\nuint32 DTYPE_UINT8=0\nuint32 DTYPE_INT8=1\n"
            "uint32 DTYPE_UINT16=2\nuint32 DTYPE_INT16=3\nuint32 DTYPE_UINT32=4\n"
            "uint32 DTYPE_INT32=5\nuint32 DTYPE_UINT64=6\nuint32 DTYPE_INT64=7\n"
            "uint32 DTYPE_FLOAT32=8\nuint32 DTYPE_FLOAT64=9\nuint32 dtype\nuint32 beam_count\n"
            "uint8[] data\n",
        ),
    ),
    "tf2_msgs/msg/TFMessage": TF_MESSAGE,
}

DVL = msgdef(
    "std_msgs/Header header\nuint8 DVL_MODE_BOTTOM=1\nuint8 DVL_MODE_WATER=2\n"
    "uint8 velocity_mode\nuint8 DVL_TYPE_PISTON=0\nuint8 DVL_TYPE_PHASED_ARRAY=1\n"
    "uint8 dvl_type\ngeometry_msgs/Vector3 velocity\nfloat64[9] velocity_covar\n"
    "float64 altitude\nfloat64 course_gnd\nfloat64 speed_gnd\nuint8 num_good_beams\n"
    "float32 sound_speed\nbool beam_ranges_valid\nbool beam_velocities_valid\n"
    "geometry_msgs/Vector3[4] beam_unit_vec\nfloat64[4] range\nfloat32[4] range_covar\n"
    "float32[4] beam_quality\nfloat32[4] beam_velocity\nfloat32[4] beam_velocity_covar\n",
    *STAMP,
    ("geometry_msgs/Vector3", VECTOR3),
)

F = np.diag([1.0, -1.0, -1.0, 1.0])
#: camera_link (FLU, x along the lens axis) → optical frame: x_opt = -y, y_opt = -z, z_opt = x
LINK_OPTICAL = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1.0]])


def _ns(text: str) -> int:
    return int((Decimal(text.strip()) * 1_000_000_000).to_integral_value())


def _times(folder: Path) -> list[tuple[Path, int]]:
    lines = (folder / "times.csv").read_text().splitlines()[1:]
    return [(folder / f, _ns(t)) for f, t in (ln.split(",") for ln in lines if ln)]


def _stamp(t: int) -> dict:
    return {"sec": t // 1_000_000_000, "nanosec": t % 1_000_000_000}


def _transform(parent: str, child: str, T: np.ndarray, t: int) -> dict:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    tx, ty, tz = (float(v) for v in T[:3, 3])
    return {
        "header": {"stamp": _stamp(t), "frame_id": parent},
        "child_frame_id": child,
        "transform": {
            "translation": {"x": tx, "y": ty, "z": tz},
            "rotation": {"x": float(x), "y": float(y), "z": float(z), "w": float(w)},
        },
    }


def ros_mounts(folder: Path) -> list[tuple[str, str, np.ndarray]]:
    """(parent, child, T_parent_child) of the folder's mounts in ROS conventions."""
    cam = np.asarray(yaml.safe_load((folder / "camera.yaml").read_text())["T_body_sensor"])
    son = np.asarray(yaml.safe_load((folder / "sonar.yaml").read_text())["T_body_sensor"])
    T_flu_optical = F @ cam
    return [
        ("base_link", "camera_link", T_flu_optical @ np.linalg.inv(LINK_OPTICAL)),
        ("camera_link", "camera_optical_frame", LINK_OPTICAL),
        ("base_link", "sonar_link", F @ son @ F),
    ]


def write_ros2_mcap(
    folder: Path, out: Path, tf: str | None = "static", camera_frame: str = "camera_optical_frame"
) -> Path:
    """The folder's camera and sonar as ``out`` (module docstring); ``tf``: "static",
    "dynamic" or None; ``camera_frame``: the images' ``frame_id``."""
    import cv2
    from mcap_ros2.writer import Writer

    cam_yaml = yaml.safe_load((folder / "camera.yaml").read_text())
    son_yaml = yaml.safe_load((folder / "sonar.yaml").read_text())
    cams, pings = _times(folder / "camera"), _times(folder / "sonar")
    t0 = min(cams[0][1], pings[0][1])
    with open(out, "wb") as fh:
        w = Writer(fh)
        schemas = {k: w.register_msgdef(k, v) for k, v in DEFINITIONS.items()}

        def put(topic: str, kind: str, msg: dict, t: int) -> None:
            w.write_message(topic, schemas[kind], msg, log_time=t, publish_time=t)

        mounts = ros_mounts(folder)
        if tf == "static":
            msg = {"transforms": [_transform(p, c, T, t0) for p, c, T in mounts]}
            put("/tf_static", "tf2_msgs/msg/TFMessage", msg, t0)
        events = [(t, "camera", p) for p, t in cams] + [(t, "sonar", p) for p, t in pings]
        if tf == "dynamic":
            t_end = max(cams[-1][1], pings[-1][1])
            for t in range(t0 - 2_500_000_000, t_end + 200_000_000, 200_000_000):
                events.append((t, "tf", None))
        cy, sy = np.cos(np.radians(30)), np.sin(np.radians(30))
        yaw30 = np.array([[cy, -sy, 0, 0], [sy, cy, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
        decoy = [(p, ch, yaw30 @ T if ch == "camera_link" else T) for p, ch, T in mounts]
        K = [cam_yaml["fx"], 0.0, cam_yaml["cx"], 0.0, cam_yaml["fy"], cam_yaml["cy"], 0, 0, 1]
        n_r, n_b = int(son_yaml["n_ranges"]), int(son_yaml["n_beams"])
        ranges = np.linspace(son_yaml["range_min_m"], son_yaml["range_max_m"], n_r)
        half = np.radians(son_yaml["fov_deg"]) / 2
        bearings = np.linspace(-half, half, n_b)
        dirs = [{"x": float(np.cos(b)), "y": float(np.sin(b)), "z": 0.0} for b in bearings]
        ap = float(np.radians(son_yaml["vertical_aperture_deg"]))
        for t, kind, path in sorted(events, key=lambda e: (e[0], e[1])):
            if kind == "tf":
                now = decoy if t < t0 - 1_000_000_000 else mounts
                msg = {"transforms": [_transform(p, c, T, t) for p, c, T in now]}
                put("/tf", "tf2_msgs/msg/TFMessage", msg, t)
                continue
            img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            if kind == "camera":
                h, wd = img.shape
                head = {"stamp": _stamp(t), "frame_id": camera_frame}
                im = {"header": head, "height": h, "width": wd, "encoding": "mono8",
                      "is_bigendian": 0, "step": wd, "data": img.tobytes()}  # fmt: skip
                put("/camera/image_raw", "sensor_msgs/msg/Image", im, t)
                P = [K[0], 0.0, K[2], 0.0, 0.0, K[4], K[5], 0.0, 0.0, 0.0, 1.0, 0.0]
                info = {"header": head, "height": h, "width": wd, "distortion_model": "plumb_bob",
                        "d": [float(v) for v in cam_yaml["distortion"]],
                        "k": [float(v) for v in K], "r": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
                        "p": P, "binning_x": 0, "binning_y": 0,
                        "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0,
                                "do_rectify": False}}  # fmt: skip
                put("/camera/camera_info", "sensor_msgs/msg/CameraInfo", info, t)
                continue
            assert img.shape == (n_r, n_b) and img.dtype == np.uint8
            ping = {
                "header": {"stamp": _stamp(t), "frame_id": "sonar_link"},
                "ping_info": {"frequency": float(son_yaml["frequency_hz"]),
                              "sound_speed": float(son_yaml["sound_speed_mps"]),
                              "tx_beamwidths": [ap] * n_b,
                              "rx_beamwidths": [float(2 * half / (n_b - 1))] * n_b},
                "beam_directions": dirs,
                "ranges": [float(r) for r in ranges],
                "image": {"is_bigendian": False, "dtype": 0, "beam_count": n_b,
                          "data": np.ascontiguousarray(img).tobytes()},
            }  # fmt: skip
            put("/sonar/image", "marine_acoustic_msgs/msg/ProjectedSonarImage", ping, t)
        w.finish()
    return out


def _write_tf_static(w: Any, mounts: list[tuple[str, str, np.ndarray]], t0: int) -> None:
    """One ``/tf_static`` message at ``t0`` ns of ``mounts`` (parent, child, T_parent_child)."""
    tf = w.register_msgdef("tf2_msgs/msg/TFMessage", TF_MESSAGE)
    msg = {"transforms": [_transform(p, ch, T, t0) for p, ch, T in mounts]}
    w.write_message("/tf_static", tf, msg, log_time=t0, publish_time=t0)


def write_twist_dvl_mcap(
    out: Path,
    reports: list[tuple[int, str, tuple[float, float, float], bool]],
    mounts: list[tuple[str, str, np.ndarray]],
) -> Path:
    """``out``: ``/dvl/twist`` TwistWithCovarianceStamped reports (stamp ns, frame_id,
    velocity m/s, locked: covariance[0] 1e-6, else −1) and ``mounts`` (parent, child,
    T_parent_child) on ``/tf_static`` before them."""
    from mcap_ros2.writer import Writer

    with open(out, "wb") as fh:
        w = Writer(fh)
        twist = w.register_msgdef("geometry_msgs/msg/TwistWithCovarianceStamped",
                                  TWIST_WITH_COV_STAMPED)  # fmt: skip
        _write_tf_static(w, mounts, reports[0][0] - 1_000_000)
        for t, frame, (vx, vy, vz), locked in reports:
            cov = [0.0] * 36
            cov[0] = cov[7] = cov[14] = 1e-6 if locked else -1.0
            body = {
                "linear": {"x": vx, "y": vy, "z": vz},
                "angular": {"x": 0.0, "y": 0.0, "z": 0.0},
            }
            msg = {"header": {"stamp": _stamp(t), "frame_id": frame},
                   "twist": {"twist": body, "covariance": cov}}  # fmt: skip
            w.write_message("/dvl/twist", twist, msg, log_time=t, publish_time=t)
        w.finish()
    return out


def write_dvl_mcap(
    out: Path,
    reports: list[tuple[int, str, int, int, tuple[float, float, float]]],
    mounts: list[tuple[str, str, np.ndarray]] | None = None,
) -> Path:
    """``out``: ``/dvl/data`` Dvl reports (stamp ns, frame_id, velocity_mode, num_good_beams,
    velocity m/s; covariance −1: unknown) and ``mounts`` (parent, child, T_parent_child) on
    ``/tf_static`` before them."""
    from mcap_ros2.writer import Writer

    c, s = np.cos(np.radians(20)), np.sin(np.radians(20))
    beams = [{"x": c * x, "y": c * y, "z": s} for x, y in ((1, 0), (0, 1), (-1, 0), (0, -1))]
    with open(out, "wb") as fh:
        w = Writer(fh)
        dvl = w.register_msgdef("marine_acoustic_msgs/msg/Dvl", DVL)
        if mounts:
            _write_tf_static(w, mounts, reports[0][0] - 1_000_000)
        for t, frame, mode, good, (vx, vy, vz) in reports:
            msg = {
                "header": {"stamp": _stamp(t), "frame_id": frame},
                "velocity_mode": mode, "dvl_type": 1,
                "velocity": {"x": vx, "y": vy, "z": vz}, "velocity_covar": [-1.0] * 9,
                "altitude": 12.5, "course_gnd": 0.0, "speed_gnd": 0.0,
                "num_good_beams": good, "sound_speed": 1440.0,
                "beam_ranges_valid": True, "beam_velocities_valid": True,
                "beam_unit_vec": beams, "range": [13.0] * 4, "range_covar": [0.01] * 4,
                "beam_quality": [1.0] * 4, "beam_velocity": [0.0] * 4,
                "beam_velocity_covar": [1e-6] * 4,
            }  # fmt: skip
            w.write_message("/dvl/data", dvl, msg, log_time=t, publish_time=t)
        w.finish()
    return out
