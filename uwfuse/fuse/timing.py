"""Time alignment of the two sensors: nodes per camera frame, sonar motion per camera interval
(paper Eq. 6–7) and the robust sonar velocity that scales the camera (Eq. 8).

The sonar velocity (Eq. 6) is piecewise constant over each sonar interval; we integrate it
exactly over each camera interval (Eq. 7 inside one sonar interval, the time-weighted mix where
a camera interval straddles a sonar frame). Time not covered by any sonar interval — before the
first ping, after the last, and in gaps between pairs — gets the latest robust sonar velocity
(zero before the first robust one, the paper's rule) with zero inliers, i.e. the maximum
variance: those nodes exist, move with the last trusted velocity, and their uncertainty grows
at the maximal rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uwfuse.errors import InputError
from uwfuse.fuse.noise import inlier_fraction
from uwfuse.io.estimates import CameraEstimates, SonarEstimates
from uwfuse.io.stamps import ns_to_seconds, ns_to_seconds_text

#: Two timestamps closer than this (ns) are the same camera frame.
TIME_TOL_NS = 1000


def forward_fill(valid: np.ndarray) -> np.ndarray:
    """Index of the latest True at or before each position, -1 before the first."""
    idx = np.where(valid, np.arange(len(valid)), -1)
    return np.maximum.accumulate(idx) if len(idx) else idx


def node_times_ns(camera: CameraEstimates) -> np.ndarray:
    """One node per camera frame: the sorted union of all pair stamps t0 and t1, int64 ns
    (stamps within :data:`TIME_TOL_NS` of the one before are the same frame)."""
    t = np.concatenate([camera.t0_ns, camera.t1_ns]).astype(np.int64)
    if len(t) == 0:
        return t
    t = np.sort(t)
    keep = np.concatenate([[True], np.diff(t) > TIME_TOL_NS])
    return t[keep]


def node_times(camera: CameraEstimates) -> np.ndarray:
    """:func:`node_times_ns` in seconds (for arithmetic)."""
    return ns_to_seconds(node_times_ns(camera))


def camera_index(camera: CameraEstimates, nodes_ns: np.ndarray) -> np.ndarray:
    """For each node interval k (nodes_ns[k] → nodes_ns[k+1], int ns), the row of the camera
    pair that spans exactly it, or -1 where no camera pair does (a gap in the camera stream).

    Raises InputError if a camera pair spans more than one node interval (pairs overlap).
    """
    n_int = max(len(nodes_ns) - 1, 0)
    idx = np.full(n_int, -1, dtype=np.int64)
    k0 = np.searchsorted(nodes_ns, camera.t0_ns - TIME_TOL_NS)
    k1 = np.searchsorted(nodes_ns, camera.t1_ns - TIME_TOL_NS)
    bad = np.nonzero(k1 - k0 != 1)[0]
    if len(bad):
        i = int(bad[0])
        a, b = ns_to_seconds_text(camera.t0_ns[i]), ns_to_seconds_text(camera.t1_ns[i])
        raise InputError(
            f"camera estimates: row {i + 1}: pair {a}→{b} spans "
            f"{int(k1[i] - k0[i])} camera intervals (pairs overlap)"
        )
    idx[k0] = np.arange(len(camera.t0))
    return idx


@dataclass(frozen=True)
class SonarTimeline:
    """Piecewise-constant sonar signals over breakpoints ``edges`` (M+1,), s.

    Per segment m: ``velocity`` (M, 3) [vx m/s, vy m/s, vyaw rad/s] used for the sonar factor,
    ``robust_velocity`` (M, 3) the latest robust velocity (Eq. 8's input), ``fraction`` (M,)
    inlier fraction in [0, 1] (Eq. 11), ``covered`` (M,) 1 inside a sonar interval, 0 in gaps,
    ``robust_known`` (M,) 1 where some robust sonar velocity is known, 0 before the first;
    ``heave`` / ``robust_heave`` (M, 3): the apparent (dx, dy m, dyaw rad) per metre of body
    heave of the pair behind ``velocity`` / ``robust_velocity`` (zeros where not given).
    """

    edges: np.ndarray
    velocity: np.ndarray
    robust_velocity: np.ndarray
    fraction: np.ndarray
    covered: np.ndarray
    robust_known: np.ndarray
    heave: np.ndarray
    robust_heave: np.ndarray


def sonar_velocity(sonar: SonarEstimates) -> np.ndarray:
    """Eq. 6: ``[x, y, ψ] / timeDiffSon`` per sonar pair, (N, 3) in m/s and rad/s
    (NaN where the pair failed)."""
    dt = sonar.t1 - sonar.t0
    d = np.column_stack([sonar.dxy_m, sonar.dyaw_rad]) if len(sonar) else np.zeros((0, 3))
    return d / dt[:, None]


def sonar_timeline(
    sonar: SonarEstimates, t_min: float, t_max: float, threshold: int
) -> SonarTimeline:
    """Build the piecewise-constant sonar signals on [t_min, t_max] (plus margins).

    The robust velocity is that of the latest sonar pair with ≥ ``threshold`` inliers whose
    interval has begun (the paper updates it before using the current frame). A pair with no
    motion (failed) moves with the robust velocity. Raises InputError if sonar pairs overlap.
    """
    n = len(sonar)
    lo = min(t_min, sonar.t0[0] if n else t_min) - 1.0
    hi = max(t_max, sonar.t1[-1] if n else t_max) + 1.0
    if n == 0:
        z = np.zeros((1, 3))
        return SonarTimeline(
            np.array([lo, hi]), z, z.copy(), np.zeros(1), np.zeros(1), np.zeros(1), z.copy(),
            z.copy(),
        )  # fmt: skip
    overlap = np.nonzero(sonar.t0_ns[1:] < sonar.t1_ns[:-1] - TIME_TOL_NS)[0]
    if len(overlap):
        j = int(overlap[0]) + 1
        a, b = ns_to_seconds_text(sonar.t0_ns[j]), ns_to_seconds_text(sonar.t1_ns[j - 1])
        raise InputError(
            f"sonar estimates: row {j + 1}: pair starts at {a} before the previous "
            f"one ends at {b} (pairs overlap)"
        )
    v = sonar_velocity(sonar)
    finite = np.isfinite(v).all(axis=1)
    robust = finite & (sonar.inliers >= threshold)
    ridx = forward_fill(robust)  # latest robust pair at each pair, -1 before the first
    frac = inlier_fraction(sonar.inliers, threshold)

    # segments: [lo, t0_0), then for each pair [t0_j, t1_j) and the gap [t1_j, t0_{j+1}), then
    # [t1_last, hi). Zero-length gaps are harmless (they integrate to 0).
    edges = np.empty(2 * n + 2)
    edges[0] = lo
    edges[1 : 2 * n + 1 : 2] = sonar.t0
    edges[2 : 2 * n + 2 : 2] = sonar.t1
    edges[2 * n + 1] = hi
    m = 2 * n + 1
    vel, vrob = _factor_and_robust(v, finite, ridx)
    J = np.zeros((n, 3)) if sonar.heave is None else np.nan_to_num(sonar.heave)
    jh, jr = _factor_and_robust(J, finite, ridx)
    fr = np.zeros(m)
    cov = np.zeros(m)
    known = np.zeros(m)
    known[1::2] = ridx >= 0
    known[2::2] = ridx >= 0
    fr[1::2] = frac
    cov[1::2] = 1.0
    return SonarTimeline(edges, vel, vrob, fr, cov, known, jh, jr)


def _factor_and_robust(
    x: np.ndarray, finite: np.ndarray, ridx: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A per-pair sonar signal ``x`` (n, d) on the timeline's 2n + 1 segments: the factor's
    (the pair's own where it has a motion, else the latest robust pair's) and the robust one
    (the latest robust pair's, index ``ridx``; 0 before the first). The gap after pair j holds
    the robust value known at the end of pair j; before the first pair nothing is known."""
    held = np.where((ridx >= 0)[:, None], x[np.maximum(ridx, 0)], 0.0)
    fac = np.zeros((2 * len(x) + 1,) + x.shape[1:])
    rob = np.zeros_like(fac)
    fac[1::2] = np.where(finite[:, None], x, held)
    rob[1::2] = held
    fac[2::2] = rob[2::2] = held
    return fac, rob


def integrate(tl: SonarTimeline, values: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact integral over [a_k, b_k] of a piecewise-constant signal with per-segment ``values``
    ((M,) or (M, d)) on the timeline's edges."""
    vals = values if values.ndim == 2 else values[:, None]
    widths = np.diff(tl.edges)
    cum = np.vstack([np.zeros((1, vals.shape[1])), np.cumsum(vals * widths[:, None], axis=0)])

    def F(t: np.ndarray) -> np.ndarray:
        i = np.clip(np.searchsorted(tl.edges, t, side="right") - 1, 0, len(widths) - 1)
        return cum[i] + vals[i] * (t - tl.edges[i])[:, None]

    out = F(np.asarray(b, dtype=float)) - F(np.asarray(a, dtype=float))
    return out if values.ndim == 2 else out[:, 0]


@dataclass(frozen=True)
class SonarPerInterval:
    """Sonar quantities per camera interval k (nodes[k] → nodes[k+1]).

    ``delta`` (K, 3) [dx m, dy m, dyaw rad] (Eq. 7), ``robust_delta`` (K, 3) the robust
    velocity integrated over the interval (input to Eq. 8), ``fraction`` (K,) time-averaged
    inlier fraction, ``coverage`` (K,) fraction of the interval inside sonar pairs,
    ``robust_known`` (K,) share of the interval after the first robust sonar velocity;
    ``heave`` / ``robust_heave`` (K, 3) the time-weighted heave sensitivity behind ``delta`` /
    ``robust_delta`` (per metre of body heave).
    """

    delta: np.ndarray
    robust_delta: np.ndarray
    fraction: np.ndarray
    coverage: np.ndarray
    robust_known: np.ndarray
    heave: np.ndarray
    robust_heave: np.ndarray


def sonar_per_interval(
    sonar: SonarEstimates, nodes: np.ndarray, threshold: int
) -> SonarPerInterval:
    """Eq. 6–7 over every camera interval: exact integral of the sonar velocity."""
    if len(nodes) < 2:
        z = np.zeros((0, 3))
        return SonarPerInterval(
            z, z.copy(), np.zeros(0), np.zeros(0), np.zeros(0), z.copy(), z.copy()
        )
    tl = sonar_timeline(sonar, float(nodes[0]), float(nodes[-1]), threshold)
    a, b = nodes[:-1], nodes[1:]
    dt = b - a
    return SonarPerInterval(
        delta=integrate(tl, tl.velocity, a, b),
        robust_delta=integrate(tl, tl.robust_velocity, a, b),
        fraction=integrate(tl, tl.fraction, a, b) / dt,
        coverage=integrate(tl, tl.covered, a, b) / dt,
        robust_known=integrate(tl, tl.robust_known, a, b) / dt,
        heave=integrate(tl, tl.heave, a, b) / dt[:, None],
        robust_heave=integrate(tl, tl.robust_heave, a, b) / dt[:, None],
    )
