"""2-D rigid registration: Kabsch/Umeyama by SVD (Sorkine, ref. [14]) and a vectorised
3-point RANSAC around it.

The model maps points ``P`` to ``Q``: ``Q ≈ R P + t`` with ``R`` a proper rotation (no scale,
no reflection).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def kabsch_batch(P: np.ndarray, Q: np.ndarray):
    """Least-squares rigid fits for a batch: ``P``, ``Q`` (M, k, 2) → ``R`` (M, 2, 2), ``t`` (M, 2).

    Sorkine, "Least-squares rigid motion using SVD": centre both sets, ``H = Pcᵀ Qc``,
    ``H = U S Vᵀ``, ``R = V diag(1, det(V Uᵀ)) Uᵀ``, ``t = q̄ − R p̄``.
    """
    pc = P.mean(axis=1)
    qc = Q.mean(axis=1)
    A = P - pc[:, None, :]
    B = Q - qc[:, None, :]
    H = np.einsum("mki,mkj->mij", A, B)
    U, _, Vt = np.linalg.svd(H)
    V = np.swapaxes(Vt, 1, 2)
    Ut = np.swapaxes(U, 1, 2)
    d = np.sign(np.linalg.det(V @ Ut))
    d[d == 0] = 1.0
    D = np.zeros((len(P), 2, 2))
    D[:, 0, 0] = 1.0
    D[:, 1, 1] = d
    R = V @ D @ Ut
    t = qc - np.einsum("mij,mj->mi", R, pc)
    return R, t


def kabsch(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid fit of (N, 2) point sets: ``Q ≈ R P + t``."""
    R, t = kabsch_batch(P[None], Q[None])
    return R[0], t[0]


@dataclass(frozen=True)
class RigidFit:
    """Result of :func:`ransac_rigid2d`: ``R`` (2, 2), ``t`` (2,), boolean ``inliers`` (N,)."""

    R: np.ndarray
    t: np.ndarray
    inliers: np.ndarray

    @property
    def n_inliers(self) -> int:
        return int(self.inliers.sum())

    @property
    def angle(self) -> float:
        return float(np.arctan2(self.R[1, 0], self.R[0, 0]))


def ransac_rigid2d(
    P: np.ndarray,
    Q: np.ndarray,
    threshold: float,
    iterations: int = 400,
    seed: int = 0,
    refits: int = 2,
) -> RigidFit | None:
    """RANSAC over the 3-point rigid model, then least-squares refits on the inliers.

    ``threshold``: inlier residual ``|Q − (R P + t)|`` in the units of the points. Samples are
    drawn with ``np.random.default_rng(seed)`` so results are reproducible. Returns None with
    fewer than 3 matches. The inlier count is the number of matches consistent with the one
    rigid motion found.
    """
    P = np.asarray(P, dtype=float)
    Q = np.asarray(Q, dtype=float)
    n = len(P)
    if n < 3:
        return None
    rng = np.random.default_rng(seed)
    # three distinct indices per hypothesis
    idx = np.argsort(rng.random((iterations, n)), axis=1)[:, :3] if n <= 64 else None
    if idx is None:
        idx = rng.integers(0, n, size=(iterations * 2, 3))
        ok = (idx[:, 0] != idx[:, 1]) & (idx[:, 0] != idx[:, 2]) & (idx[:, 1] != idx[:, 2])
        idx = idx[ok][:iterations]
    Ps, Qs = P[idx], Q[idx]
    # skip near-degenerate samples (points within a threshold of each other)
    spread = np.linalg.norm(Ps - Ps.mean(axis=1, keepdims=True), axis=2).max(axis=1)
    keep = spread > threshold
    if not keep.any():
        keep[:] = True
    R, t = kabsch_batch(Ps[keep], Qs[keep])
    # residuals of every point under every hypothesis, (M, N) (an einsum was 4× slower)
    px, py = P[:, 0], P[:, 1]
    ex = R[:, 0, 0, None] * px + R[:, 0, 1, None] * py + (t[:, 0, None] - Q[:, 0])
    ey = R[:, 1, 0, None] * px + R[:, 1, 1, None] * py + (t[:, 1, None] - Q[:, 1])
    res2 = ex * ex + ey * ey
    thr2 = threshold * threshold
    inl = res2 < thr2
    counts = inl.sum(axis=1)
    # best = most inliers; ties broken by the smaller truncated residual (MSAC-like)
    cost = np.minimum(res2, thr2).sum(axis=1)
    best = int(np.lexsort((cost, -counts))[0])
    mask = inl[best]
    Rb, tb = R[best], t[best]
    for _ in range(refits):
        if mask.sum() < 3:
            break
        Rb, tb = kabsch(P[mask], Q[mask])
        r2 = (((P @ Rb.T + tb) - Q) ** 2).sum(axis=1)
        new = r2 < thr2
        if np.array_equal(new, mask):
            break
        mask = new
    return RigidFit(Rb, tb, mask)
