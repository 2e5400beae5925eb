"""The fused-trajectory MCAP export: round trip through mcap_ros2's decoder."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from uwfuse.geometry import TRANS, rpy_to_matrix
from uwfuse.io.trajectory import Trajectory
from uwfuse.io.trajectory_mcap import (
    FRAME_ID,
    PATH_TOPIC,
    POSE_TOPIC,
    gtsam_to_ros_covariance,
    read_trajectory_mcap,
    write_trajectory_mcap,
)


def _traj(n=50, seed=0, cov=True):
    rng = np.random.default_rng(seed)
    t = 1_700_000_000.0 + np.arange(n) * 0.0333
    p = np.cumsum(rng.normal(size=(n, 3)), axis=0)
    rpy = np.stack([0.1 * np.sin(t), 0.05 * np.cos(t), np.linspace(-3, 3, n)], 1)
    C = None
    if cov:
        A = rng.normal(size=(n, 6, 6)) * 0.1
        C = A @ np.swapaxes(A, 1, 2) + np.eye(6) * 1e-4
    return Trajectory(t, p, rpy, C)


def test_mcap_round_trip_with_decoder(tmp_path):
    tr = _traj()
    out = tmp_path / "trajectory.mcap"
    write_trajectory_mcap(out, tr)
    with open(out, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        schemas = {s.name for s in summary.schemas.values()}
        assert schemas == {
            "geometry_msgs/msg/PoseWithCovarianceStamped",
            "nav_msgs/msg/Path",
            "tf2_msgs/msg/TFMessage",
        }
        assert all(s.encoding == "ros2msg" for s in summary.schemas.values())
        poses, paths, tfs = [], [], []
        for _, channel, message, ros in reader.iter_decoded_messages():
            assert channel.message_encoding == "cdr"
            lists = {POSE_TOPIC: poses, PATH_TOPIC: paths, "/tf": tfs, "/tf_static": []}
            lists[channel.topic].append((message, ros))
    assert len(poses) == len(tr) == len(paths) == len(tfs)
    m0, r0 = poses[0]
    assert r0.header.frame_id == FRAME_ID
    ns = round(tr.t[0] * 1e9)
    assert r0.header.stamp.sec * 10**9 + r0.header.stamp.nanosec == ns == m0.log_time
    assert len(r0.pose.covariance) == 36
    # the path grows: one message per node, each with the nodes so far
    assert [len(r.poses) for _, r in paths] == list(range(1, len(tr) + 1))
    path = paths[-1][1]
    assert len(path.poses) == len(tr) and path.header.frame_id == FRAME_ID
    np.testing.assert_allclose(
        [[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in path.poses],
        tr.positions_xyz,
    )
    # position block of the ROS covariance = world position covariance (trajectory.csv's)
    C = np.array(poses[7][1].pose.covariance).reshape(6, 6)
    np.testing.assert_allclose(C[:3, :3], tr.position_cov_world[7], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(C, C.T, atol=1e-15)

    back = read_trajectory_mcap(out)
    np.testing.assert_allclose(back.t, tr.t, atol=1e-9)
    np.testing.assert_allclose(back.positions_xyz, tr.positions_xyz)
    np.testing.assert_allclose(back.rotations, tr.rotations, atol=1e-12)
    np.testing.assert_allclose(back.cov6, tr.cov6, rtol=1e-9, atol=1e-14)


def test_covariance_conversion_order_and_frame():
    # a yaw of 90°: body x (forward) points east. Translation variance only along body x and
    # rotation variance only about body z: in ROS world order it is var(y) and var(rot z).
    R = rpy_to_matrix(0.0, 0.0, np.pi / 2)[None]
    cov6 = np.zeros((1, 6, 6))
    cov6[0, TRANS, TRANS] = np.diag([4.0, 0.0, 0.0])
    cov6[0, 2, 2] = 0.25
    C = gtsam_to_ros_covariance(R, cov6)[0]
    expect = np.zeros((6, 6))
    expect[1, 1] = 4.0
    expect[5, 5] = 0.25
    np.testing.assert_allclose(C, expect, atol=1e-12)


def test_no_covariance_marks_unknown(tmp_path):
    tr = _traj(cov=False, n=5)
    out = tmp_path / "t.mcap"
    write_trajectory_mcap(out, tr, frame_id="map")
    back = read_trajectory_mcap(out)
    assert back.cov6 is None and len(back) == 5


def test_mcap_reader_errors(tmp_path):
    from uwfuse.errors import InputError

    with pytest.raises(InputError, match="not found"):
        read_trajectory_mcap(tmp_path / "missing.mcap")


def test_mcap_frames_tf_baselines_and_ground_truth(tmp_path):
    """What Foxglove needs: a static world_enu → world_ned transform that turns north, east,
    down into y, x, −z (z up); the body on /tf at every node; baselines and ground truth on
    their own topics (ground truth without covariance as PoseStamped); long paths thinned."""
    from uwfuse.geometry import quat_wxyz_to_matrix_batch
    from uwfuse.io import trajectory_mcap as tm

    tr, sonar, gt = _traj(seed=0), _traj(seed=1), _traj(seed=2, cov=False, n=40)
    out = tmp_path / "t.mcap"
    write_trajectory_mcap(out, tr, baselines={"sonar": sonar}, ground_truth=gt)
    msgs: dict[str, list] = {}
    with open(out, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        types = {c.topic: reader.get_summary().schemas[c.schema_id].name
                 for c in reader.get_summary().channels.values()}  # fmt: skip
        for _, ch, m, ros in reader.iter_decoded_messages():
            msgs.setdefault(ch.topic, []).append((m, ros))
    assert types == {
        "/tf_static": "tf2_msgs/msg/TFMessage",
        "/tf": "tf2_msgs/msg/TFMessage",
        POSE_TOPIC: "geometry_msgs/msg/PoseWithCovarianceStamped",
        PATH_TOPIC: "nav_msgs/msg/Path",
        "/uwfuse/baselines/sonar/pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
        "/uwfuse/baselines/sonar/path": "nav_msgs/msg/Path",
        "/uwfuse/ground_truth/pose": "geometry_msgs/msg/PoseStamped",
        "/uwfuse/ground_truth/path": "nav_msgs/msg/Path",
    }
    (st,) = [r.transforms[0] for _, r in msgs["/tf_static"]]
    assert (st.header.frame_id, st.child_frame_id) == ("world_enu", FRAME_ID)
    q = st.transform.rotation
    R = quat_wxyz_to_matrix_batch(np.array([[q.w, q.x, q.y, q.z]]))[0]
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)  # north → ENU y
    np.testing.assert_allclose(R @ [0, 1, 0], [1, 0, 0], atol=1e-12)  # east → ENU x
    np.testing.assert_allclose(R @ [0, 0, 1], [0, 0, -1], atol=1e-12)  # down → −z
    tf = [r.transforms[0] for _, r in msgs["/tf"]]
    assert {(t.header.frame_id, t.child_frame_id) for t in tf} == {(FRAME_ID, "base_link")}
    np.testing.assert_allclose(
        [[t.transform.translation.x, t.transform.translation.y, t.transform.translation.z]
         for t in tf], tr.positions_xyz)  # fmt: skip
    stamps = [t.header.stamp.sec * 10**9 + t.header.stamp.nanosec for t in tf]
    assert stamps == [round(v * 1e9) for v in tr.t]
    son = [r for _, r in msgs["/uwfuse/baselines/sonar/pose"]]
    np.testing.assert_allclose([[r.pose.pose.position.x] for r in son], sonar.positions_xyz[:, :1])
    g = [r for _, r in msgs["/uwfuse/ground_truth/pose"]]
    assert len(g) == 40 and g[0].header.frame_id == FRAME_ID
    assert len(msgs["/uwfuse/ground_truth/path"][-1][1].poses) == 40
    # thinning: every k-th node (k a power of two) and always the newest
    idx = tm._path_indices(2500)
    assert len(idx) <= tm.MAX_PATH_POSES + 1 and idx[-1] == 2500 and idx[1] - idx[0] == 4
