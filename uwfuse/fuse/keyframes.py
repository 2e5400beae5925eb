"""Keyframe sonar pairs in the fusion (docs/design.md, "Keyframe sonar pairs").

A keyframe table (``keyframe`` column, :mod:`uwfuse.io.estimates`) holds a star of pairs per
keyframe, all sharing one ping at ``t0``: they share that ping's error, so only one of them
may become a factor. :func:`keyframe_chain` keeps the last pair of each keyframe, the one that
ends at the next keyframe, so the kept pairs chain keyframe to keyframe and no two share a
ping's registration. :func:`sonar_spans` makes each kept pair with a motion one factor
between the camera nodes nearest its two ping times.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

import uwfuse.fuse.noise as noise
from uwfuse.errors import InputError
from uwfuse.fuse.config import NoiseConfig
from uwfuse.fuse.timing import TIME_TOL_NS
from uwfuse.io.estimates import SonarEstimates


def keyframe_chain(sonar: SonarEstimates) -> SonarEstimates:
    """``sonar`` with each keyframe's star cut to its last pair (rows marked ``keyframe``
    sharing one ``t0``); a table without keyframe rows as it is. Raises :class:`InputError`
    where the kept pairs still overlap (a keyframe's last pair ends after the next row
    starts, or rows not marked overlap)."""
    kf = sonar.keyframe
    if kf is None or not kf.any() or len(sonar) == 0:
        return sonar
    n = len(sonar)
    same_next = np.zeros(n, dtype=bool)  # the next row shares this row's keyframe
    same_next[:-1] = kf[:-1] & kf[1:] & (np.abs(np.diff(sonar.t0_ns)) <= TIME_TOL_NS)
    keep = np.nonzero(~same_next)[0]
    over = np.nonzero(sonar.t0_ns[keep[1:]] < sonar.t1_ns[keep[:-1]] - TIME_TOL_NS)[0]
    if len(over):
        i, j = int(keep[over[0]]), int(keep[over[0] + 1])
        raise InputError(
            f"sonar estimates: row {j + 1}: pair starts at {sonar.t0[j]:.9f} before row {i + 1} "
            f"ends at {sonar.t1[i]:.9f}: only rows with keyframe = 1 that share their t0 may "
            "overlap, and each keyframe's last row must end by the next row's t0"
        )

    def cut(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else a[keep]

    return replace(
        sonar,
        t0=sonar.t0[keep],
        t1=sonar.t1[keep],
        t0_ns=sonar.t0_ns[keep],
        t1_ns=sonar.t1_ns[keep],
        dxy_m=sonar.dxy_m[keep],
        dyaw_rad=sonar.dyaw_rad[keep],
        inliers=sonar.inliers[keep],
        heave=cut(sonar.heave),
        keyframe=kf[keep],
    )


@dataclass(frozen=True)
class SonarSpans:
    """One sonar factor per keyframe pair: between nodes ``nodes[s, 0]`` and ``nodes[s, 1]``
    (S, 2), its motion ``delta`` (S, 3) [dx m, dy m, dyaw rad] in the body frame at the first
    node, variances ``var_t`` (S,) m² and ``var_r`` (S,) rad² (Table I at its inliers)."""

    nodes: np.ndarray
    delta: np.ndarray
    var_t: np.ndarray
    var_r: np.ndarray

    def covered(self, k: int, min_intervals: int = 1) -> np.ndarray:
        """(k,) bool: the node intervals inside a span of at least ``min_intervals``."""
        use = self.nodes[:, 1] - self.nodes[:, 0] >= min_intervals
        c = np.zeros(k + 1, dtype=np.int64)
        np.add.at(c, self.nodes[use, 0], 1)
        np.add.at(c, self.nodes[use, 1], -1)
        return np.cumsum(c)[:k] > 0


def _se2_V(th: np.ndarray) -> np.ndarray:
    """(M, 2, 2) the SE(2) exponential's left Jacobian at yaw ``th``: ``t = V(θ) v``."""
    small = np.abs(th) < 1e-9
    ts = np.where(small, 1.0, th)
    a = np.where(small, 1.0, np.sin(ts) / ts)
    b = np.where(small, 0.0, (1.0 - np.cos(ts)) / ts)
    return np.stack([np.stack([a, -b], -1), np.stack([b, a], -1)], -2)


def scale_motion(d: np.ndarray, k: np.ndarray) -> np.ndarray:
    """(M, 3) planar motions (dx, dy m, dyaw rad) at the same constant twist over ``k`` (M,)
    times their duration: the SE(2) log, scaled, and exponentiated."""
    th = d[:, 2]
    v = np.linalg.solve(_se2_V(th), d[:, :2, None])[..., 0]
    t = (_se2_V(k * th) @ (k[:, None] * v)[..., None])[..., 0]
    return np.column_stack([t, k * th])


def _nearest(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    i = np.clip(np.searchsorted(t, x), 1, max(len(t) - 1, 1))
    return np.where(np.abs(t[i - 1] - x) <= np.abs(t[i] - x), i - 1, i)


def sonar_spans(
    chain: SonarEstimates, t: np.ndarray, dz: np.ndarray, cfg: NoiseConfig
) -> SonarSpans:
    """The factors of a keyframe chain (:func:`keyframe_chain`) on the nodes ``t`` (N,) s.

    Each pair with a motion spans the nodes nearest its ping times, ``a`` and ``b``; its motion
    is carried to them at its own constant twist (:func:`scale_motion` by
    ``(t_b − t_a) / (t1 − t0)``), so the offsets
    come from the pair itself and no other pair's error enters it. ``dz`` (N−1,) m: the
    camera's heave per interval to take out with the pair's heave columns (0 = none). Pairs
    whose two ping times share the nearest node make no factor (their time is left to the
    per-interval factors)."""
    if len(t) < 2 or len(chain) == 0:
        e = np.zeros(0)
        return SonarSpans(np.zeros((0, 2), dtype=np.int64), np.zeros((0, 3)), e, e.copy())
    ok = np.isfinite(chain.dxy_m).all(axis=1) & np.isfinite(chain.dyaw_rad)
    ok &= chain.inliers > 0
    a, b = _nearest(t, chain.t0), _nearest(t, chain.t1)
    ok &= b > a
    a, b = a[ok], b[ok]
    k = (t[b] - t[a]) / (chain.t1[ok] - chain.t0[ok])
    d = scale_motion(np.column_stack([chain.dxy_m[ok], chain.dyaw_rad[ok]]), k)
    if chain.heave is not None:
        cz = np.concatenate([[0.0], np.cumsum(dz)])
        d = d - np.nan_to_num(chain.heave[ok]) * (cz[b] - cz[a])[:, None]
    n = chain.inliers[ok]
    return SonarSpans(
        np.column_stack([a, b]).astype(np.int64),
        d,
        noise.sonar_trans_var(n, cfg),
        noise.sonar_rot_var(n, cfg),
    )
