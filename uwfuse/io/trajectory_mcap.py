"""The fused trajectory as a ROS 2 MCAP that Foxglove (or ``ros2 bag``) opens beside the log.

Topics (``ros2msg`` schemas, CDR):

- ``/uwfuse/pose`` — ``geometry_msgs/msg/PoseWithCovarianceStamped``, one message per node,
  ``header.stamp`` = node time, log time = node time (ns).
- ``/uwfuse/path`` — ``nav_msgs/msg/Path``, one message with every node as a
  ``geometry_msgs/msg/PoseStamped``, stamped with the last node time.

Frames: ``header.frame_id`` is the world frame, ``"world_ned"`` by default (x north, y east,
z down); the pose is the vehicle body (FRD) in that frame, orientation as a unit quaternion.

Covariance: ROS orders the 6×6 as [x, y, z, rot x, rot y, rot z] (translation first,
row-major) and expresses it in the header frame, i.e. the world. GTSAM's marginal
(``Trajectory.cov6``) is [rx, ry, rz, tx, ty, tz] (rotation first) in the body frame (right
perturbation ``T·Exp(ξ)``). To first order a body-frame translation error δt is the world
position error ``R δt`` and a body rotation error δθ is the world rotation error ``R δθ``
(``R Exp(δθ) = Exp(R δθ) R``), so we write ``Σ_ros = B Σ' Bᵀ`` with ``Σ'`` the GTSAM
matrix reordered to translation-first and ``B = diag(R, R)``. The position block equals
``trajectory.csv``'s world position covariance. Nodes without covariance get all −1 (ROS:
"unknown") in element 0 and zeros elsewhere.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uwfuse.errors import InputError
from uwfuse.geometry import ROT, TRANS, matrix_to_rpy_batch, quat_wxyz_to_matrix_batch
from uwfuse.io.atomic import atomic_path
from uwfuse.io.mcap_writer import header_msg, pose_msg
from uwfuse.io.trajectory import Trajectory

POSE_TOPIC = "/uwfuse/pose"
PATH_TOPIC = "/uwfuse/path"
FRAME_ID = "world_ned"

# ROS 2 message definitions (ros2/common_interfaces, rcl_interfaces), concatenated as MCAP's
# ros2msg encoding wants: the top-level definition, then each dependency after a line of
# '=' and a 'MSG: pkg/Name' line.
_SEP = "=" * 80 + "\n"
_TIME = "int32 sec\nuint32 nanosec\n"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_POINT = "float64 x\nfloat64 y\nfloat64 z\n"
_QUATERNION = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
_POSE = "Point position\nQuaternion orientation\n"
_POSE_WITH_COV = "Pose pose\nfloat64[36] covariance\n"
_POSE_STAMPED = "std_msgs/Header header\nPose pose\n"


def _deps(*items: tuple[str, str]) -> str:
    return "".join(f"{_SEP}MSG: {name}\n{text}" for name, text in items)


_COMMON = (
    ("std_msgs/Header", _HEADER),
    ("builtin_interfaces/Time", _TIME),
    ("geometry_msgs/Pose", _POSE),
    ("geometry_msgs/Point", _POINT),
    ("geometry_msgs/Quaternion", _QUATERNION),
)
POSE_WITH_COV_STAMPED_SCHEMA = "std_msgs/Header header\nPoseWithCovariance pose\n" + _deps(
    ("geometry_msgs/PoseWithCovariance", _POSE_WITH_COV), *_COMMON
)
PATH_SCHEMA = "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n" + _deps(
    ("geometry_msgs/PoseStamped", _POSE_STAMPED), *_COMMON
)


def gtsam_to_ros_covariance(R_w_b: np.ndarray, cov6: np.ndarray) -> np.ndarray:
    """(N, 6, 6) GTSAM body-frame [rot, trans] → ROS world-frame [trans, rot] covariance."""
    cov6 = np.asarray(cov6, dtype=float)
    order = np.r_[np.arange(6)[TRANS], np.arange(6)[ROT]]
    S = cov6[:, order][:, :, order]
    n = len(cov6)
    B = np.zeros((n, 6, 6))
    B[:, :3, :3] = R_w_b
    B[:, 3:, 3:] = R_w_b
    return B @ S @ np.swapaxes(B, 1, 2)


def ros_to_gtsam_covariance(R_w_b: np.ndarray, cov_ros: np.ndarray) -> np.ndarray:
    """Inverse of :func:`gtsam_to_ros_covariance`."""
    n = len(cov_ros)
    B = np.zeros((n, 6, 6))
    B[:, :3, :3] = R_w_b
    B[:, 3:, 3:] = R_w_b
    S = np.swapaxes(B, 1, 2) @ np.asarray(cov_ros, dtype=float) @ B
    order = np.r_[np.arange(3, 6), np.arange(0, 3)]  # [trans, rot] → [rot, trans]
    return S[:, order][:, :, order]


def write_trajectory_mcap(
    path: str | Path,
    traj: Trajectory,
    frame_id: str = FRAME_ID,
    pose_topic: str = POSE_TOPIC,
    path_topic: str = PATH_TOPIC,
) -> None:
    """Atomically write ``traj`` as an MCAP (see the module doc for topics, frames, order)."""
    from mcap_ros2.writer import Writer

    n = len(traj)
    t_ns = np.round(np.asarray(traj.t, dtype=np.float64) * 1e9).astype(np.int64)
    q = traj.orientations_quat_wxyz if n else np.zeros((0, 4))
    if traj.cov6 is not None and n:
        cov = gtsam_to_ros_covariance(traj.rotations, traj.cov6).reshape(n, 36)
    else:
        cov = np.zeros((n, 36))
        cov[:, 0] = -1.0
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            w = Writer(fh)
            s_pose = w.register_msgdef(
                "geometry_msgs/msg/PoseWithCovarianceStamped", POSE_WITH_COV_STAMPED_SCHEMA
            )
            s_path = w.register_msgdef("nav_msgs/msg/Path", PATH_SCHEMA)
            stamped = []
            for i in range(n):
                pose = pose_msg(traj.positions_xyz[i], q[i])
                header = header_msg(int(t_ns[i]), frame_id)
                w.write_message(
                    pose_topic,
                    s_pose,
                    {"header": header, "pose": {"pose": pose, "covariance": cov[i].tolist()}},
                    log_time=int(t_ns[i]),
                    publish_time=int(t_ns[i]),
                    sequence=i,
                )
                stamped.append({"header": header, "pose": pose})
            if n:
                w.write_message(
                    path_topic,
                    s_path,
                    {"header": header_msg(int(t_ns[-1]), frame_id), "poses": stamped},
                    log_time=int(t_ns[-1]),
                    publish_time=int(t_ns[-1]),
                )
            w.finish()


def read_trajectory_mcap(path: str | Path, pose_topic: str = POSE_TOPIC) -> Trajectory:
    """Read the per-node poses written by :func:`write_trajectory_mcap` back (covariances
    converted to GTSAM order and body frame; None if they were marked unknown)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: file not found")
    t, p, q, c = [], [], [], []
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, _, _, ros in reader.iter_decoded_messages(topics=[pose_topic]):
            st = ros.header.stamp
            t.append(st.sec + st.nanosec * 1e-9)
            pp, oo = ros.pose.pose.position, ros.pose.pose.orientation
            p.append([pp.x, pp.y, pp.z])
            q.append([oo.w, oo.x, oo.y, oo.z])
            c.append(list(ros.pose.covariance))
    if not t:
        raise InputError(f"{path}: no messages on {pose_topic}")
    R = quat_wxyz_to_matrix_batch(np.array(q))
    C = np.array(c).reshape(-1, 6, 6)
    cov6 = None if np.all(C[:, 0, 0] == -1.0) else ros_to_gtsam_covariance(R, C)
    return Trajectory(np.array(t), np.array(p), matrix_to_rpy_batch(R), cov6)
