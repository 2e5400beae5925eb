"""A ROS 2 MCAP written by someone else's code: ``mcap-ros2-support``'s own writer and
encoder (sharing nothing with uwfuse's writers), with the topics a navigation stack logs
(odometry, tf, a localiser's pose) and no camera or sonar. For reader tests of foreign files.
Its message-definition pieces (:func:`msgdef`, ``TF_MESSAGE``) serve
:mod:`tests.helpers.ros2_writer` too."""

from __future__ import annotations

from pathlib import Path

SEP = "=" * 80
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_TIME = "int32 sec\nuint32 nanosec\n"
#: geometry_msgs Point / Vector3 fields
VECTOR3 = "float64 x\nfloat64 y\nfloat64 z\n"
_QUAT = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
_POSE = "Point position\nQuaternion orientation\n"
_POSE_COV = "Pose pose\nfloat64[36] covariance\n"
_TWIST = "Vector3 linear\nVector3 angular\n"
_TWIST_COV = "Twist twist\nfloat64[36] covariance\n"


def msgdef(top: str, *deps: tuple[str, str]) -> str:
    """A ROS 2 message definition as MCAP stores it: ``top``, then each dependency."""
    return top + "".join(f"{SEP}\nMSG: {name}\n{text}" for name, text in deps)


_GEOM = (
    ("geometry_msgs/Pose", _POSE),
    ("geometry_msgs/Point", VECTOR3),
    ("geometry_msgs/Quaternion", _QUAT),
)
#: the dependencies of a ``std_msgs/Header``
STAMP = (("std_msgs/Header", _HEADER), ("builtin_interfaces/Time", _TIME))
ODOMETRY = msgdef(
    "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n"
    "geometry_msgs/TwistWithCovariance twist\n",
    *STAMP,
    ("geometry_msgs/PoseWithCovariance", _POSE_COV),
    *_GEOM,
    ("geometry_msgs/TwistWithCovariance", _TWIST_COV),
    ("geometry_msgs/Twist", _TWIST),
    ("geometry_msgs/Vector3", VECTOR3),
)
TWIST_WITH_COV_STAMPED = msgdef(
    "std_msgs/Header header\ngeometry_msgs/TwistWithCovariance twist\n",
    *STAMP,
    ("geometry_msgs/TwistWithCovariance", _TWIST_COV),
    ("geometry_msgs/Twist", _TWIST),
    ("geometry_msgs/Vector3", VECTOR3),
)
POSE_WITH_COV_STAMPED = msgdef(
    "std_msgs/Header header\ngeometry_msgs/PoseWithCovariance pose\n",
    *STAMP,
    ("geometry_msgs/PoseWithCovariance", _POSE_COV),
    *_GEOM,
)
TF_MESSAGE = msgdef(
    "geometry_msgs/TransformStamped[] transforms\n",
    (
        "geometry_msgs/TransformStamped",
        "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
    ),
    *STAMP,
    ("geometry_msgs/Transform", "Vector3 translation\nQuaternion rotation\n"),
    ("geometry_msgs/Vector3", VECTOR3),
    ("geometry_msgs/Quaternion", _QUAT),
)


def _stamp(t_ns: int) -> dict:
    return {"sec": t_ns // 10**9, "nanosec": t_ns % 10**9}


def _pose(x: float) -> dict:
    return {"position": {"x": x, "y": 0.0, "z": 0.0}, "orientation": {"w": 1.0}}


def write_nav_mcap(path: Path, n_odom: int = 60, n_tf: int = 90, n_amcl: int = 7) -> Path:
    """``path``: an MCAP with ``/odom`` (``nav_msgs/msg/Odometry``, 20 Hz), ``/tf``
    (``tf2_msgs/msg/TFMessage``, 30 Hz) and ``/amcl_pose``
    (``geometry_msgs/msg/PoseWithCovarianceStamped``, 2 Hz), written by mcap-ros2-support."""
    from mcap_ros2.writer import Writer

    t0 = 1_600_000_000_000_000_000
    with open(path, "wb") as fh:
        w = Writer(fh)
        odom = w.register_msgdef("nav_msgs/msg/Odometry", ODOMETRY)
        tf = w.register_msgdef("tf2_msgs/msg/TFMessage", TF_MESSAGE)
        amcl = w.register_msgdef("geometry_msgs/msg/PoseWithCovarianceStamped",
                                 POSE_WITH_COV_STAMPED)  # fmt: skip
        msgs = []
        for i in range(n_odom):
            t = t0 + i * 50_000_000
            body = {"header": {"stamp": _stamp(t), "frame_id": "odom"},
                    "child_frame_id": "base_link", "pose": {"pose": _pose(0.01 * i)}}  # fmt: skip
            msgs.append((t, "/odom", odom, body))
        for i in range(n_tf):
            t = t0 + i * 33_333_333
            move = {"translation": {"x": 0.01 * i}, "rotation": {"w": 1.0}}
            tr = {"header": {"stamp": _stamp(t), "frame_id": "odom"},
                  "child_frame_id": "base_link", "transform": move}  # fmt: skip
            msgs.append((t, "/tf", tf, {"transforms": [tr]}))
        for i in range(n_amcl):
            t = t0 + i * 500_000_000
            body = {"header": {"stamp": _stamp(t), "frame_id": "map"},
                    "pose": {"pose": _pose(0.1 * i)}}  # fmt: skip
            msgs.append((t, "/amcl_pose", amcl, body))
        for t, topic, schema, body in sorted(msgs, key=lambda m: (m[0], m[1])):
            w.write_message(topic, schema, body, log_time=t, publish_time=t)
        w.finish()
    return path
