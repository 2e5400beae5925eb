"""Rotations, poses and the GTSAM Pose3 tangent order: this module owns them.

Conventions (docs/design.md): world NED, body FRD; Euler angles roll, pitch, yaw composed Z-Y-X,
``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (GTSAM ``Rot3.Ypr(yaw, pitch, roll)``). Code works in
radians; files carry degrees and convert at the boundary (``np.degrees``/``np.radians``).

GTSAM's Pose3 tangent vector is ``[rx, ry, rz, tx, ty, tz]``: rotation first. Every 6-vector
or 6×6 matrix of noise or covariance in uwfuse is in that order; build them only with
:func:`pose_tangent` so the order cannot be got wrong elsewhere.
"""

from __future__ import annotations

import numpy as np

#: Slices of the GTSAM Pose3 tangent vector: rotation (rad) then translation (m).
ROT = slice(0, 3)
TRANS = slice(3, 6)


def pose_tangent(
    rot_xyz: np.ndarray | list[float], trans_xyz: np.ndarray | list[float]
) -> np.ndarray:
    """Stack a rotation part [rx, ry, rz] (rad) and a translation part [tx, ty, tz] (m)
    into a GTSAM Pose3 tangent 6-vector (rotation first)."""
    out = np.empty(6)
    out[ROT] = rot_xyz
    out[TRANS] = trans_xyz
    return out


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Euler angles (rad) → rotation matrix ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (body → world)."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def matrix_to_rpy(R: np.ndarray) -> tuple[float, float, float]:
    """Rotation matrix → (roll, pitch, yaw) in rad, inverse of :func:`rpy_to_matrix`."""
    pitch = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
    roll = float(np.arctan2(R[2, 1], R[2, 2]))
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    return roll, pitch, yaw


def rpy_to_matrix_batch(rpy: np.ndarray) -> np.ndarray:
    """(N, 3) roll, pitch, yaw (rad) → (N, 3, 3) rotation matrices."""
    rpy = np.asarray(rpy, dtype=float)
    cr, sr = np.cos(rpy[:, 0]), np.sin(rpy[:, 0])
    cp, sp = np.cos(rpy[:, 1]), np.sin(rpy[:, 1])
    cy, sy = np.cos(rpy[:, 2]), np.sin(rpy[:, 2])
    R = np.empty((len(rpy), 3, 3))
    R[:, 0, 0] = cy * cp
    R[:, 0, 1] = cy * sp * sr - sy * cr
    R[:, 0, 2] = cy * sp * cr + sy * sr
    R[:, 1, 0] = sy * cp
    R[:, 1, 1] = sy * sp * sr + cy * cr
    R[:, 1, 2] = sy * sp * cr - cy * sr
    R[:, 2, 0] = -sp
    R[:, 2, 1] = cp * sr
    R[:, 2, 2] = cp * cr
    return R


def matrix_to_rpy_batch(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices → (N, 3) roll, pitch, yaw (rad)."""
    R = np.asarray(R, dtype=float)
    pitch = np.arcsin(np.clip(-R[:, 2, 0], -1.0, 1.0))
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    return np.stack([roll, pitch, yaw], axis=1)


def matrix_to_quat_wxyz_batch(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices → (N, 4) unit quaternions [qw, qx, qy, qz], qw ≥ 0."""
    from scipy.spatial.transform import Rotation

    q_xyzw = Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat()
    q = np.concatenate([q_xyzw[:, 3:4], q_xyzw[:, :3]], axis=1)
    q[q[:, 0] < 0] *= -1.0
    return q


def quat_wxyz_to_matrix_batch(q_wxyz: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions [qw, qx, qy, qz] → (N, 3, 3) rotation matrices."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(q_wxyz, dtype=float)
    return Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4×4 homogeneous transform from a 3×3 rotation and a 3-vector translation."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def make_T_batch(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(N, 4, 4) homogeneous transforms from (N, 3, 3) rotations and (N, 3) translations."""
    T = np.zeros((len(R), 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = t
    T[:, 3, 3] = 1.0
    return T


def inv_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a 4×4 rigid transform."""
    R, t = T[:3, :3], T[:3, 3]
    return make_T(R.T, -R.T @ t)


def relative_T(T_w_a: np.ndarray, T_w_b: np.ndarray) -> np.ndarray:
    """``T_a_b = T_w_a⁻¹ T_w_b``: pose of b seen from a (docs/design.md relative motion)."""
    return inv_T(T_w_a) @ T_w_b


def world_position_covariance(R_w_b: np.ndarray, cov6: np.ndarray) -> np.ndarray:
    """World-frame position covariance (m²) from a GTSAM Pose3 marginal.

    GTSAM perturbs poses on the right (``T ⊕ ξ = T·Exp(ξ)``), so the translation block of its
    marginal lives in the body frame; rotate it: ``Σ_w = R Σ_tt Rᵀ``. Works batched on
    (N, 3, 3) and (N, 6, 6).
    """
    S = np.asarray(cov6)[..., TRANS, TRANS]
    return R_w_b @ S @ np.swapaxes(R_w_b, -1, -2)


def rotation_angles(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations → their angles (rad), robust near 0 and π."""
    c = (np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0
    # sin from the skew part is accurate near 0 where arccos is not
    w = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], 1)
    s = np.linalg.norm(w, axis=1) / 2.0
    return np.arctan2(s, np.clip(c, -1.0, 1.0))
