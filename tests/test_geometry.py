"""The Pose3 tangent order and the rotation conventions, pinned."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from uwfuse.fuse.covariance import marginal_covariances
from uwfuse.geometry import (
    ROT,
    TRANS,
    matrix_to_quat_wxyz_batch,
    matrix_to_rpy,
    pose_tangent,
    quat_wxyz_to_matrix_batch,
    rpy_to_matrix,
    world_position_covariance,
)


def test_gtsam_pose3_tangent_is_rotation_first():
    # GTSAM itself: Logmap of a pure rotation about z fills index 2, a pure x shift index 3
    xi_rot = gtsam.Pose3.Logmap(gtsam.Pose3(gtsam.Rot3.Rz(0.1), np.zeros(3)))
    xi_tr = gtsam.Pose3.Logmap(gtsam.Pose3(gtsam.Rot3(), np.array([0.5, 0.0, 0.0])))
    np.testing.assert_allclose(xi_rot, [0, 0, 0.1, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(xi_tr, [0, 0, 0, 0.5, 0, 0], atol=1e-12)
    assert (ROT, TRANS) == (slice(0, 3), slice(3, 6))


def test_pose_tangent_variances_land_on_the_right_axes():
    v = pose_tangent([1e-6, 2e-6, 3e-6], [1e-2, 2e-2, 3e-2])
    X0, X1 = gtsam.symbol("x", 0), gtsam.symbol("x", 1)
    g = gtsam.NonlinearFactorGraph()
    g.add(gtsam.PriorFactorPose3(X0, gtsam.Pose3(), gtsam.noiseModel.Isotropic.Variance(6, 1e-12)))
    g.add(gtsam.BetweenFactorPose3(X0, X1, gtsam.Pose3(), gtsam.noiseModel.Diagonal.Variances(v)))
    vals = gtsam.Values()
    vals.insert(X0, gtsam.Pose3())
    vals.insert(X1, gtsam.Pose3())
    cov = marginal_covariances(g, vals, gtsam.Ordering([X0, X1]), [X0, X1])
    np.testing.assert_allclose(np.diag(cov[1]), v, rtol=1e-5)  # + prior 1e-12


def test_euler_zyx_matches_gtsam_ypr():
    roll, pitch, yaw = 0.1, -0.2, 2.5
    R = rpy_to_matrix(roll, pitch, yaw)
    np.testing.assert_allclose(R, gtsam.Rot3.Ypr(yaw, pitch, roll).matrix(), atol=1e-12)
    assert matrix_to_rpy(R) == pytest.approx((roll, pitch, yaw))


def test_quaternion_round_trip_wxyz():
    R = np.stack([rpy_to_matrix(0.1, 0.2, 0.3), rpy_to_matrix(-1.0, 0.4, -2.9)])
    q = matrix_to_quat_wxyz_batch(R)
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0)
    np.testing.assert_allclose(quat_wxyz_to_matrix_batch(q), R, atol=1e-12)
    g = gtsam.Rot3.Ypr(0.3, 0.2, 0.1).toQuaternion()
    np.testing.assert_allclose(q[0], [g.w(), g.x(), g.y(), g.z()], atol=1e-12)


def test_world_position_covariance_rotates_body_frame_block():
    cov = np.zeros((6, 6))
    cov[TRANS, TRANS] = np.diag([4.0, 1.0, 0.0])  # 2 m sd along body x
    R = rpy_to_matrix(0.0, 0.0, np.pi / 2)  # body x points east
    P = world_position_covariance(R, cov)
    np.testing.assert_allclose(P, np.diag([1.0, 4.0, 0.0]), atol=1e-12)
