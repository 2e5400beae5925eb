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

import struct
from pathlib import Path

import numpy as np

from uwfuse.errors import InputError
from uwfuse.geometry import ROT, TRANS, matrix_to_rpy_batch, quat_wxyz_to_matrix_batch
from uwfuse.io.atomic import atomic_path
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
    """(N,) int64 ns: the trajectory's stamps (``Trajectory.t_ns``)."""
    return np.asarray(traj.t_ns, dtype=np.int64)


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


class _Cdr:
    """Little-endian plain CDR (what ROS 2 and mcap-ros2-support read), built directly: the
    growing paths hold ~N²/2 poses, too many for a per-field encoder. ``start`` is the body
    offset (mod 8) the bytes will sit at, for alignment."""

    def __init__(self, start: int = 0):
        self.buf = bytearray(start)
        self.start = start

    def align(self, n: int) -> None:
        self.buf += bytes(-len(self.buf) % n)

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf += struct.pack("<I", v)

    def header(self, t_ns: int, frame_id: str) -> None:
        sec, nsec = divmod(int(t_ns), 10**9)
        self.align(4)
        self.buf += struct.pack("<iI", sec, nsec)
        self.string(frame_id)

    def string(self, s: str) -> None:
        b = s.encode() + b"\0"
        self.u32(len(b))
        self.buf += b

    def f64(self, values) -> None:
        self.align(8)
        self.buf += np.asarray(values, dtype="<f8").tobytes()

    def body(self) -> bytes:
        return bytes(self.buf[self.start :])


_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian


class _Out:
    """One MCAP being written: a schema and a channel per message type and topic."""

    def __init__(self, fh, frame_id: str):
        from mcap.writer import CompressionType, Writer

        self.w = Writer(fh, compression=CompressionType.ZSTD)
        self.w.start(profile="ros2", library="uwfuse")
        self.frame_id = frame_id
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.seq: dict[str, int] = {}

    def write(self, topic: str, type_: str, schema: str, body: bytes, t_ns: int) -> None:
        if type_ not in self.schemas:
            self.schemas[type_] = self.w.register_schema(type_, "ros2msg", schema.encode())
        if topic not in self.channels:
            self.channels[topic] = self.w.register_channel(topic, "cdr", self.schemas[type_])
        seq = self.seq.get(topic, 0)
        self.seq[topic] = seq + 1
        self.w.add_message(self.channels[topic], log_time=t_ns, data=_ENCAPSULATION + body,
                           publish_time=t_ns, sequence=seq)  # fmt: skip

    def track(self, prefix: str, traj: Trajectory, t_ns: np.ndarray, tf: bool) -> None:
        """Pose (with covariance where the trajectory has it, or on the fused track), growing
        path and, with ``tf``, the body on /tf; topics ``prefix`` + ``/pose``, ``/path``."""
        n = len(traj)
        q = traj.orientations_quat_wxyz if n else np.zeros((0, 4))
        pose7 = np.concatenate([traj.positions_xyz, q[:, [1, 2, 3, 0]]], axis=1)  # x y z, xyzw
        with_cov = traj.cov6 is not None or tf
        cov = _ros_covariance(traj)
        elems: dict[int, list[bytes]] = {0: [], 4: []}  # PoseStamped at body offset 0 / 4 mod 8
        for i in range(n):
            ti = int(t_ns[i])
            for m in (0, 4):
                c = _Cdr(m)
                c.header(ti, self.frame_id)
                c.f64(pose7[i])
                elems[m].append(c.body())
            c = _Cdr()
            c.header(ti, self.frame_id)
            c.f64(pose7[i])
            if with_cov:
                c.f64(cov[i])
                self.write(f"{prefix}/pose", "geometry_msgs/msg/PoseWithCovarianceStamped",
                           POSE_WITH_COV_STAMPED_SCHEMA, c.body(), ti)  # fmt: skip
            else:
                self.write(f"{prefix}/pose", "geometry_msgs/msg/PoseStamped",
                           POSE_STAMPED_SCHEMA, c.body(), ti)  # fmt: skip
            if tf:
                self._tf(TF_TOPIC, ti, self.frame_id, BODY_FRAME_ID, pose7[i])
            idx = _path_indices(i)
            c = _Cdr()
            c.header(ti, self.frame_id)
            c.u32(len(idx))
            first = elems[len(c.buf) % 8][idx[0]]
            body = c.body() + first + b"".join(elems[0][j] for j in idx[1:])
            self.write(f"{prefix}/path", "nav_msgs/msg/Path", PATH_SCHEMA, body, ti)

    def _tf(self, topic: str, t_ns: int, parent: str, child: str, pose7) -> None:
        c = _Cdr()
        c.u32(1)
        c.header(t_ns, parent)
        c.string(child)
        c.f64(pose7)
        self.write(topic, "tf2_msgs/msg/TFMessage", TF_SCHEMA, c.body(), t_ns)

    def static_enu(self, t_ns: int) -> None:
        w_, qx, qy, qz = Q_ENU_NED
        self._tf(TF_STATIC_TOPIC, t_ns, ENU_FRAME_ID, self.frame_id, (0, 0, 0, qx, qy, qz, w_))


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
    default the trajectory's own (``traj.t_ns``)."""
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
    t: list[int] = []
    p, q, c = [], [], []
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, _, _, ros in reader.iter_decoded_messages(topics=[pose_topic]):
            st = ros.header.stamp
            t.append(int(st.sec) * 1_000_000_000 + int(st.nanosec))
            pp, oo = ros.pose.pose.position, ros.pose.pose.orientation
            p.append([pp.x, pp.y, pp.z])
            q.append([oo.w, oo.x, oo.y, oo.z])
            c.append(list(ros.pose.covariance))
    if not t:
        raise InputError(f"{path}: no messages on {pose_topic}")
    R = quat_wxyz_to_matrix_batch(np.array(q))
    C = np.array(c).reshape(-1, 6, 6)
    cov6 = None if np.all(C[:, 0, 0] == -1.0) else ros_to_gtsam_covariance(R, C)
    return Trajectory.from_ns(np.array(t), np.array(p), matrix_to_rpy_batch(R), cov6)
