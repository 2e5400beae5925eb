"""Covariance consistency: normalised estimation error squared (NEES) per node.

A filter/smoother is consistent when its errors are as large as its covariances say
(Bar-Shalom, Li, Kirubarajan 2001, §5.4). For node i with error e_i and covariance P_i,
``NEES_i = e_iᵀ P_i⁻¹ e_i`` follows χ²(k) if the estimate is consistent, with mean k.

- **Position (3-DOF)**: ``e = p_gt − p_est`` in the world frame, ``P`` the world-frame position
  covariance ``R Σ_tt Rᵀ`` (``Trajectory.position_cov_world``).
- **Pose (6-DOF)**: GTSAM perturbs on the right, ``T_gt = T_est · Exp(ξ)``, so
  ``ξ = Log(T_est⁻¹ T_gt)`` in GTSAM's tangent order [rx, ry, rz, tx, ty, tz] (what
  ``gtsam.Pose3.Logmap`` returns) and ``P = cov6``. :func:`se3_log` computes it batched.
- **Inside the 3σ ellipsoid**: "3σ" is taken as the probability of ±3σ in 1-D, 0.9973, which
  for 3 DOF is ``NEES ≤ χ²₃(0.9973) = 14.16`` (and 20.06 for 6 DOF). A consistent estimate
  puts 99.73 % of its nodes inside. The literal Mahalanobis distance ≤ 3 (``NEES ≤ 9``,
  probability 97.07 % for 3 DOF) is reported as well, as ``inside_mahalanobis3_share``.

The average NEES (ANEES) comes with the two-sided 95 % interval ``χ²_{kN}(0.025, 0.975)/N``,
which holds for independent errors; the nodes of one trajectory are strongly correlated, so
treat it as a guide, not a test. Errors are taken without alignment: the covariances are
relative to the known start pose (the prior on the first node).
"""

from __future__ import annotations

import numpy as np

from uwfuse.evaluate.associate import poses_se3
from uwfuse.evaluate.metrics import _check_pair, _rel, statistics
from uwfuse.io.trajectory import Trajectory

P_3SIGMA = 0.9973002039367398  # P(|x| ≤ 3σ) in 1-D


def chi2_threshold(dof: int, prob: float = P_3SIGMA) -> float:
    """χ² quantile: NEES below which a consistent k-DOF error falls with probability ``prob``."""
    from scipy.stats import chi2

    return float(chi2.ppf(prob, dof))


def nees(err: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Batched ``eᵀ P⁻¹ e`` for (N, k) errors and (N, k, k) covariances.

    Nodes whose covariance is not positive definite (or not finite) get NaN.
    """
    err = np.asarray(err, dtype=float)
    cov = np.asarray(cov, dtype=float)
    out = np.full(len(err), np.nan)
    ok = np.isfinite(cov).all(axis=(1, 2)) & np.isfinite(err).all(axis=1)
    if not ok.any():
        return out
    idx = np.nonzero(ok)[0]
    C = 0.5 * (cov[idx] + np.swapaxes(cov[idx], 1, 2))
    # Cholesky per node; fall back node by node where it fails
    try:
        L = np.linalg.cholesky(C)
        y = np.linalg.solve(L, err[idx][..., None])[..., 0]
        out[idx] = np.sum(y**2, axis=1)
    except np.linalg.LinAlgError:
        for n, i in enumerate(idx):
            try:
                Li = np.linalg.cholesky(C[n])
            except np.linalg.LinAlgError:
                continue
            y = np.linalg.solve(Li, err[i])
            out[i] = float(y @ y)
    return out


def _skew(w: np.ndarray) -> np.ndarray:
    S = np.zeros(w.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -w[..., 2], w[..., 1]
    S[..., 1, 0], S[..., 1, 2] = w[..., 2], -w[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -w[..., 1], w[..., 0]
    return S


def se3_log(T: np.ndarray) -> np.ndarray:
    """Batched SE(3) logarithm of (N, 4, 4) transforms in GTSAM's order [ω (rad), v (m)],
    equal to ``gtsam.Pose3.Logmap`` (``t = V(ω) v``)."""
    from scipy.spatial.transform import Rotation

    T = np.asarray(T, dtype=float)
    w = Rotation.from_matrix(T[:, :3, :3]).as_rotvec()
    th = np.linalg.norm(w, axis=1)
    W = _skew(w)
    small = th < 1e-6
    ths = np.where(small, 1.0, th)
    # V⁻¹ = I − ½W + (1/θ²)(1 − θ sinθ / (2(1 − cosθ))) W²
    coef = np.where(
        small, 1.0 / 12.0, (1.0 - ths * np.sin(ths) / (2.0 * (1.0 - np.cos(ths)))) / ths**2
    )
    Vinv = np.eye(3)[None] - 0.5 * W + coef[:, None, None] * (W @ W)
    v = np.einsum("nij,nj->ni", Vinv, T[:, :3, 3])
    return np.concatenate([w, v], axis=1)


def position_nees(est: Trajectory, ref: Trajectory) -> np.ndarray:
    """Per-node 3-DOF position NEES with the world-frame position covariance (NaN if none)."""
    _check_pair(est, ref)
    P = est.position_cov_world
    if P is None:
        return np.full(len(est), np.nan)
    return nees(ref.positions_xyz - est.positions_xyz, P)


def pose_errors(est: Trajectory, ref: Trajectory) -> np.ndarray:
    """Per-node right-perturbation errors ``ξ = Log(T_est⁻¹ T_gt)``, (N, 6) GTSAM order."""
    _check_pair(est, ref)
    return se3_log(_rel(poses_se3(est), poses_se3(ref)))


def pose_nees(est: Trajectory, ref: Trajectory) -> np.ndarray:
    """Per-node 6-DOF pose NEES with ``cov6`` (GTSAM tangent order, body frame; NaN if none)."""
    if est.cov6 is None:
        return np.full(len(est), np.nan)
    return nees(pose_errors(est, ref), est.cov6)


def consistency(est: Trajectory, ref: Trajectory) -> dict | None:
    """NEES summary of associated trajectories (None if the estimate has no covariances).

    Keys: ``position`` and ``pose``, each with NEES statistics, ``anees``, the 95 % ANEES
    interval, ``inside_3sigma_share`` (χ² threshold, see module doc), ``inside_mahalanobis3_share``
    and the threshold used; ``n_invalid`` counts nodes without a positive-definite covariance.
    """
    from scipy.stats import chi2

    if est.cov6 is None:
        return None
    out = {}
    for name, dof, values in (
        ("position", 3, position_nees(est, ref)),
        ("pose", 6, pose_nees(est, ref)),
    ):
        v = values[np.isfinite(values)]
        n = len(v)
        thr = chi2_threshold(dof)
        out[name] = {
            "dof": dof,
            "nees": statistics(v),
            "anees": float(np.mean(v)) if n else float("nan"),
            "anees_95_interval": (
                [float(chi2.ppf(0.025, dof * n) / n), float(chi2.ppf(0.975, dof * n) / n)]
                if n
                else [float("nan"), float("nan")]
            ),
            "threshold_3sigma": thr,
            "inside_3sigma_share": float(np.mean(v <= thr)) if n else float("nan"),
            "inside_mahalanobis3_share": float(np.mean(v <= 9.0)) if n else float("nan"),
            "n_invalid": int(len(values) - n),
        }
    return out
