"""The fused trajectory as a ROS 2 MCAP that Foxglove (or ``ros2 bag``) opens beside the log.

Topics (``ros2msg`` schemas, CDR; log time = header stamp, ns):

- ``/tf_static`` — ``tf2_msgs/msg/TFMessage``, once: ``world_enu`` (x east, y north, z up,
  the frame Foxglove draws z-up) → ``world_ned`` (the data's frame). Pick ``world_enu`` as
  the 3D panel's display frame and the dive shows right side up.
- ``/tf`` — ``tf2_msgs/msg/TFMessage`` per node: ``world_ned`` → ``base_link`` (the body,
  FRD), so the vehicle moves in the 3D panel.
- ``/uwfuse/pose`` — ``geometry_msgs/msg/PoseWithCovarianceStamped`` per node, ``header.stamp``
  = node time.
- ``/uwfuse/path`` — ``nav_msgs/msg/Path`` per node: the track so far (it grows as the log
  plays; past ``MAX_PATH_POSES`` nodes every k-th node is kept, and always the newest).
- ``/uwfuse/baselines/<name>/pose`` and ``/path`` — the same for each single-sensor baseline;
  ``/uwfuse/ground_truth/pose`` (``geometry_msgs/msg/PoseStamped``) and ``/path`` for the
  ground truth, at its own stamps.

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
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
FRAME_ID = "world_ned"
ENU_FRAME_ID = "world_enu"
BODY_FRAME_ID = "base_link"
#: most poses one Path message carries (longer tracks keep every k-th node and the newest)
MAX_PATH_POSES = 1000
#: NED in ENU: x_ned = y_enu (north), y_ned = x_enu (east), z_ned = −z_enu; a half turn about
#: (1, 1, 0)/√2, as a quaternion (w, x, y, z)
Q_ENU_NED = (0.0, 0.5**0.5, 0.5**0.5, 0.0)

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
POSE_STAMPED_SCHEMA = _POSE_STAMPED.replace("Pose pose", "geometry_msgs/Pose pose") + _deps(
    *_COMMON
)
TF_SCHEMA = "geometry_msgs/TransformStamped[] transforms\n" + _deps(
    (
        "geometry_msgs/TransformStamped",
        "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
    ),
    ("std_msgs/Header", _HEADER),
    ("builtin_interfaces/Time", _TIME),
    ("geometry_msgs/Transform", "Vector3 translation\nQuaternion rotation\n"),
    ("geometry_msgs/Vector3", _POINT),
    ("geometry_msgs/Quaternion", _QUATERNION),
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


def stamps_ns(traj: Trajectory) -> np.ndarray:
    """(N,) int64 ns of the node times (s)."""
    return np.round(np.asarray(traj.t, dtype=np.float64) * 1e9).astype(np.int64)


def _ros_covariance(traj: Trajectory) -> np.ndarray:
    n = len(traj)
    if traj.cov6 is not None and n:
        return gtsam_to_ros_covariance(traj.rotations, traj.cov6).reshape(n, 36)
    cov = np.zeros((n, 36))
    cov[:, 0] = -1.0
    return cov


def _path_indices(i: int) -> np.ndarray:
    """Nodes the Path at node ``i`` carries: all up to ``MAX_PATH_POSES``, else every k-th
    (k fixed as the track grows) and ``i``."""
    k = 1
    while (i + 1) / k > MAX_PATH_POSES:
        k *= 2
    idx = np.arange(0, i + 1, k)
    return idx if idx[-1] == i else np.append(idx, i)


class _Out:
    """One MCAP being written: schemas registered once, a message per call."""

    def __init__(self, fh, frame_id: str):
        from mcap_ros2.writer import Writer

        self.w = Writer(fh)
        self.frame_id = frame_id
        self.schemas: dict[str, object] = {}
        self.seq: dict[str, int] = {}

    def write(self, topic: str, type_: str, schema: str, msg: dict, t_ns: int) -> None:
        if type_ not in self.schemas:
            self.schemas[type_] = self.w.register_msgdef(type_, schema)
        seq = self.seq.get(topic, 0)
        self.seq[topic] = seq + 1
        self.w.write_message(topic, self.schemas[type_], msg, log_time=t_ns,
                             publish_time=t_ns, sequence=seq)  # fmt: skip

    def track(self, prefix: str, traj: Trajectory, t_ns: np.ndarray, tf: bool) -> None:
        """Pose (with covariance where the trajectory has it), growing path and, for the
        fused track, the body's /tf; ``prefix`` + ``/pose``, ``/path``."""
        n = len(traj)
        q = traj.orientations_quat_wxyz if n else np.zeros((0, 4))
        has_cov = traj.cov6 is not None
        cov = _ros_covariance(traj)
        stamped = []
        for i in range(n):
            ti = int(t_ns[i])
            pose = pose_msg(traj.positions_xyz[i], q[i])
            header = header_msg(ti, self.frame_id)
            if has_cov or tf:
                msg = {"header": header, "pose": {"pose": pose, "covariance": cov[i].tolist()}}
                self.write(f"{prefix}/pose", "geometry_msgs/msg/PoseWithCovarianceStamped",
                           POSE_WITH_COV_STAMPED_SCHEMA, msg, ti)  # fmt: skip
            else:
                self.write(f"{prefix}/pose", "geometry_msgs/msg/PoseStamped",
                           POSE_STAMPED_SCHEMA, {"header": header, "pose": pose}, ti)  # fmt: skip
            stamped.append({"header": header, "pose": pose})
            if tf:
                x, y, z = (float(v) for v in traj.positions_xyz[i])
                w_, qx, qy, qz = (float(v) for v in q[i])
                tr = {"header": header, "child_frame_id": BODY_FRAME_ID,
                      "transform": {"translation": {"x": x, "y": y, "z": z},
                                    "rotation": {"x": qx, "y": qy, "z": qz, "w": w_}}}  # fmt: skip
                self.write(TF_TOPIC, "tf2_msgs/msg/TFMessage", TF_SCHEMA, {"transforms": [tr]}, ti)
            poses = [stamped[j] for j in _path_indices(i)]
            self.write(f"{prefix}/path", "nav_msgs/msg/Path", PATH_SCHEMA,
                       {"header": header, "poses": poses}, ti)  # fmt: skip

    def static_enu(self, t_ns: int) -> None:
        w_, qx, qy, qz = Q_ENU_NED
        tr = {"header": header_msg(t_ns, ENU_FRAME_ID), "child_frame_id": self.frame_id,
              "transform": {"translation": {"x": 0.0, "y": 0.0, "z": 0.0},
                            "rotation": {"x": qx, "y": qy, "z": qz, "w": w_}}}  # fmt: skip
        self.write(TF_STATIC_TOPIC, "tf2_msgs/msg/TFMessage", TF_SCHEMA, {"transforms": [tr]},
                   t_ns)  # fmt: skip


def write_trajectory_mcap(
    path: str | Path,
    traj: Trajectory,
    frame_id: str = FRAME_ID,
    pose_topic: str = POSE_TOPIC,
    path_topic: str = PATH_TOPIC,
    baselines: dict[str, Trajectory] | None = None,
    ground_truth: Trajectory | None = None,
    t_ns: np.ndarray | None = None,
) -> None:
    """Atomically write ``traj`` (and the ``baselines``, ``ground_truth`` where given) as an
    MCAP; see the module doc for topics and frames. ``t_ns``: the nodes' stamps (int ns),
    default the node times rounded to ns."""
    if pose_topic.rsplit("/", 1)[0] != path_topic.rsplit("/", 1)[0]:
        raise ValueError("pose_topic and path_topic must share their prefix")
    prefix = pose_topic.rsplit("/", 1)[0]
    stamps = stamps_ns(traj) if t_ns is None else np.asarray(t_ns, dtype=np.int64)
    others = {f"{prefix}/baselines/{k}": v for k, v in (baselines or {}).items()}
    if ground_truth is not None:
        others[f"{prefix}/ground_truth"] = ground_truth
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            out = _Out(fh, frame_id)
            if len(traj):
                out.static_enu(int(stamps[0]))
            out.track(prefix, traj, stamps, tf=True)
            for pre, tr in others.items():
                out.track(pre, tr, stamps_ns(tr), tf=False)
            out.w.finish()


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
