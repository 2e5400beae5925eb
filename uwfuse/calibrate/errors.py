"""Per-pair errors of the sonar and camera estimates against the ground truth.

Each estimate pair (t0 → t1) is compared with the true relative motion of the body,
``T_t0_t1 = T_w_t0⁻¹ T_w_t1`` (FRD body frame at t0), the truth interpolated at the pair's times.
Failed pairs (no motion) are left out.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from uwfuse.evaluate.associate import poses_at
from uwfuse.fuse.noise import across_basis
from uwfuse.geometry import matrix_to_rpy_batch, rpy_to_matrix_batch
from uwfuse.io.estimates import CameraEstimates, SonarEstimates
from uwfuse.io.trajectory import Trajectory

#: A true step shorter than this (m) gives no direction to compare with.
MIN_STEP_M = 1e-3


@dataclass(frozen=True)
class PairErrors:
    """Per-pair errors of one factor type: ``errors`` (M, k) in the factor's units, the
    pair's ``inliers`` (M,), the true step length ``step_m`` (M,), the estimate's own
    rotation angle ``turn_rad`` (M,; what the fusion knows of the pair's turn) and the pair's
    duration ``dt_s`` (M,)."""

    errors: np.ndarray
    inliers: np.ndarray
    step_m: np.ndarray
    turn_rad: np.ndarray
    dt_s: np.ndarray

    def subset(self, keep: np.ndarray) -> PairErrors:
        """The pairs where ``keep`` (M,) bool or an index array selects."""
        return PairErrors(*(getattr(self, f.name)[keep] for f in fields(PairErrors)))

    @staticmethod
    def concat(parts: list[PairErrors]) -> PairErrors:
        """Several runs' errors pooled."""
        return PairErrors(
            *(np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(PairErrors))
        )


def _truth(gt: Trajectory, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
    """(M, 4, 4) true body motion over each pair; NaN outside the truth's span."""
    A, B = poses_at(gt, t0), poses_at(gt, t1)
    Ainv = np.linalg.inv(A)
    T = Ainv @ B
    outside = (t0 < gt.t[0] - 1e-6) | (t1 > gt.t[-1] + 1e-6)
    T[outside] = np.nan
    return T


def _rotvec(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_rotvec()


def sonar_errors(sonar: SonarEstimates, gt: Trajectory) -> dict[str, PairErrors]:
    """The sonar's (dx, dy) error, m, and yaw error, rad, per pair (estimate − truth).

    Where the sonar table gives heave columns, the sonar's reading of the body's true heave is
    taken out first (as the fusion does with the camera's heave), so the error is that of the
    factor the graph gets."""
    T = _truth(gt, sonar.t0, sonar.t1)
    dz = T[:, 2, 3]
    dxy = np.asarray(sonar.dxy_m, dtype=float)
    dyaw = np.asarray(sonar.dyaw_rad, dtype=float)
    if sonar.heave is not None:
        h = np.nan_to_num(np.asarray(sonar.heave, dtype=float))
        dxy = dxy - h[:, :2] * dz[:, None]
        dyaw = dyaw - h[:, 2] * dz
    yaw_true = matrix_to_rpy_batch(np.where(np.isfinite(T[:, :3, :3]), T[:, :3, :3], np.eye(3)))
    e_xy = dxy - T[:, :2, 3]
    e_yaw = (dyaw - yaw_true[:, 2] + np.pi) % (2 * np.pi) - np.pi
    ok = np.isfinite(e_xy).all(axis=1) & np.isfinite(e_yaw) & np.isfinite(T).all(axis=(1, 2))
    step = np.linalg.norm(T[:, :3, 3], axis=1)
    n = np.asarray(sonar.inliers, dtype=float)
    turn = np.abs(dyaw)
    dt = np.asarray(sonar.t1, dtype=float) - np.asarray(sonar.t0, dtype=float)
    return {
        "sonar_trans": PairErrors(e_xy[ok], n[ok], step[ok], turn[ok], dt[ok]),
        "sonar_rot": PairErrors(e_yaw[ok, None], n[ok], step[ok], turn[ok], dt[ok]),
    }


def camera_errors(
    camera: CameraEstimates, gt: Trajectory, lever_arm_m: np.ndarray | None = None
) -> dict[str, PairErrors]:
    """The camera's rotation error (rotation vector of ``R_trueᵀ R_est``, rad, 3 axes) and
    direction error (rad, the estimated unit direction's two components across the true one:
    the vertical first, where the step is not steep) per pair. The true direction is the
    lens's: ``t − (I − R)·p`` with ``p`` the lever arm (body frame, m)."""
    T = _truth(gt, camera.t0, camera.t1)
    ok = np.isfinite(T).all(axis=(1, 2))
    ok &= np.isfinite(camera.drpy_rad).all(axis=1) & np.isfinite(camera.u).all(axis=1)
    T, drpy, u = T[ok], np.asarray(camera.drpy_rad)[ok], np.asarray(camera.u, dtype=float)[ok]
    n = np.asarray(camera.inliers, dtype=float)[ok]
    dt = (np.asarray(camera.t1, dtype=float) - np.asarray(camera.t0, dtype=float))[ok]
    R_true = T[:, :3, :3]
    R_est = rpy_to_matrix_batch(drpy)
    e_rot = _rotvec(np.swapaxes(R_true, 1, 2) @ R_est)
    turn = np.linalg.norm(_rotvec(R_est), axis=1)
    p = np.zeros(3) if lever_arm_m is None else np.asarray(lever_arm_m, dtype=float)
    t_lens = T[:, :3, 3] - (p - R_true @ p)
    step = np.linalg.norm(t_lens, axis=1)
    moving = step >= MIN_STEP_M
    d = t_lens[moving] / step[moving, None]
    e1, e2, _ = across_basis(d)  # across the true direction, as in the fusion
    um = u[moving] / np.linalg.norm(u[moving], axis=1)[:, None]
    e_dir = np.column_stack([np.einsum("ij,ij->i", um, e1), np.einsum("ij,ij->i", um, e2)])
    return {
        "camera_rot": PairErrors(e_rot, n, step, turn, dt),
        "camera_dir": PairErrors(e_dir, n[moving], step[moving], turn[moving], dt[moving]),
    }
