"""Time association and pose interpolation between an estimate and a reference trajectory.

:func:`matching_time_indices` and :func:`associate` follow evo's ``sync.matching_time_indices``
/ ``associate_trajectories`` (nearest stamp within ``max_dt``, iterating over the shorter
trajectory so none of its poses is lost), so ATE/RPE on the associated pairs equal evo's.
"""

from __future__ import annotations

import numpy as np

from uwfuse.errors import InputError
from uwfuse.geometry import make_T_batch, matrix_to_rpy_batch
from uwfuse.io.trajectory import Trajectory


def matching_time_indices(
    stamps_1: np.ndarray, stamps_2: np.ndarray, max_dt: float = 0.01, offset_2: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """For every stamp of ``stamps_1`` the index of the nearest of ``stamps_2`` (sorted, s),
    kept where ``|Δt| ≤ max_dt``. Returns (indices into 1, indices into 2), int arrays.

    Same choice as evo's ``matching_time_indices`` (ties go to the earlier stamp).
    """
    s1 = np.asarray(stamps_1, dtype=float)
    s2 = np.asarray(stamps_2, dtype=float) + offset_2
    if len(s1) == 0 or len(s2) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    idx = np.searchsorted(s2, s1, side="right")
    idx = np.minimum(idx, len(s2) - 1)
    diff_ub = s2[idx] - s1
    prev = np.maximum(idx - 1, 0)
    diff_lb = np.where(idx > 0, s1 - s2[prev], np.inf)
    in_range = (s1 >= s2[0] - max_dt) & (s1 <= s2[-1] + max_dt)
    take_ub = (diff_ub <= max_dt) & (diff_ub < diff_lb)
    take_lb = ~take_ub & (diff_lb <= max_dt) & (diff_lb <= diff_ub)
    keep = in_range & (take_ub | take_lb)
    best = np.where(take_ub, idx, prev)
    return np.nonzero(keep)[0].astype(np.int64), best[keep].astype(np.int64)


def subset(traj: Trajectory, idx: np.ndarray) -> Trajectory:
    """The nodes ``idx`` of a trajectory (covariances kept)."""
    return traj.take(idx)


def associate(
    est: Trajectory, ref: Trajectory, max_dt: float = 0.01
) -> tuple[Trajectory, Trajectory]:
    """Pair estimate and reference poses by nearest timestamp within ``max_dt`` seconds.

    Like evo, the shorter trajectory drives the search. Returns (est, ref) subsets of equal
    length; raises :class:`InputError` if nothing matches.
    """
    if len(ref) > len(est):
        i_est, i_ref = matching_time_indices(est.t, ref.t, max_dt)
    else:
        i_ref, i_est = matching_time_indices(ref.t, est.t, max_dt)
    if len(i_est) == 0:
        raise InputError(
            f"no estimate/ground-truth timestamps match within {max_dt} s "
            f"(estimate {_span(est)}, ground truth {_span(ref)})"
        )
    return subset(est, i_est), subset(ref, i_ref)


def _span(traj: Trajectory) -> str:
    if len(traj) == 0:
        return "empty"
    return f"{traj.t[0]:.3f}–{traj.t[-1]:.3f} s"


def interpolate(traj: Trajectory, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses of ``traj`` at times ``t`` (s): linear in position, slerp in rotation.

    Times outside the trajectory are clamped to its ends. Returns ((M, 3) positions m,
    (M, 3, 3) body → world rotations).
    """
    from scipy.spatial.transform import Rotation, Slerp

    t = np.asarray(t, dtype=float)
    if len(traj) == 0:
        raise InputError("cannot interpolate an empty trajectory")
    if len(traj) == 1:
        return (
            np.repeat(traj.positions_xyz, len(t), axis=0),
            np.repeat(traj.rotations, len(t), axis=0),
        )
    tc = np.clip(t, traj.t[0], traj.t[-1])
    p = np.stack([np.interp(tc, traj.t, traj.positions_xyz[:, k]) for k in range(3)], axis=1)
    R = Slerp(traj.t, Rotation.from_matrix(traj.rotations))(tc).as_matrix()
    return p, R


def resample(traj: Trajectory, t: np.ndarray) -> Trajectory:
    """A trajectory interpolated at times ``t`` (no covariances)."""
    p, R = interpolate(traj, t)
    return Trajectory(np.asarray(t, dtype=float), p, matrix_to_rpy_batch(R))


def poses_at(traj: Trajectory, t: np.ndarray) -> np.ndarray:
    """(M, 4, 4) body → world transforms of ``traj`` interpolated at times ``t`` (s), clamped to
    its ends (:func:`interpolate`)."""
    p, R = interpolate(traj, t)
    return make_T_batch(R, p)


def poses_se3(traj: Trajectory) -> np.ndarray:
    """(N, 4, 4) homogeneous body → world transforms of a trajectory."""
    return make_T_batch(traj.rotations, traj.positions_xyz)


def from_poses(t: np.ndarray, T: np.ndarray, cov6: np.ndarray | None = None) -> Trajectory:
    """A :class:`Trajectory` from stamps (s) and (N, 4, 4) body → world transforms."""
    T = np.asarray(T, dtype=float)
    return Trajectory(
        np.asarray(t, dtype=float), T[:, :3, 3].copy(), matrix_to_rpy_batch(T[:, :3, :3]), cov6
    )
