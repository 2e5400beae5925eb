"""Maximum-likelihood fit of Eq. 11's inlier-to-variance curve to per-pair errors.

Model: each pair's error e (k components, one factor type) is a multivariate Student-t with
ν degrees of freedom and scale ``v(n)·I``, ``v(n) = v_max + (v_min − v_max)·clip(n/200, 0, 1)``
(Eq. 11 as :func:`uwfuse.fuse.noise.interpolate_variance` reads it), so a few bad pairs widen
the tails (small ν) instead of setting the variance. The Gaussian the graph takes keeps the
fitted curve's shape and is scaled by ``c`` so that its ellipsoid of probability p holds
that share of the pairs, p = :data:`FIT_COVERAGE`: ``c = quantile_p(eᵀe / v(n)) / χ²_p(k)``
(a quantile, which a few bad pairs do not move; under the t itself it is
``k·F_p(k, ν) / χ²_p(k)``). The check (:func:`coverage`) stays at
95 %. Matched at 97 %, a Gaussian factor's variance is the same as at 95 %, a heavy-tailed
one's wider and its 95 % ellipsoid holds 95–97 % of the pairs: a margin for errors that
consecutive pairs share (a slow bias), which a per-pair fit cannot see and a trajectory sums.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize, special, stats

from uwfuse.fuse.noise import interpolate_variance

#: Fewer pairs than this below the threshold: the 0-inlier variance is not fitted (the base
#: table's ratio v_max / v_min is kept).
MIN_WEAK_PAIRS = 20
#: the check's ellipsoid: a consistent model holds this share of the pairs inside it
COVERAGE = 0.95
#: the share of pairs the fitted Gaussian's ellipsoid of the same probability holds
FIT_COVERAGE = 0.97


@dataclass(frozen=True)
class CurveFit:
    """One factor type's fit: Gaussian-equivalent variances at 0 and ≥ threshold inliers
    (the factor's units squared), the t's ν, the pairs used and whether v_max was fitted."""

    var_max: float
    var_min: float
    nu: float
    pairs: int
    weak_pairs: int
    fitted_max: bool

    def variance(self, inliers: np.ndarray, threshold: int) -> np.ndarray:
        return interpolate_variance(inliers, self.var_max, self.var_min, threshold)


def _t_nll(q: np.ndarray, v: np.ndarray, nu: float, k: int) -> float:
    """−log-likelihood of errors with squared norms ``q`` under a k-variate t(ν, v·I)."""
    c = special.gammaln((nu + k) / 2) - special.gammaln(nu / 2) - 0.5 * k * np.log(nu * np.pi)
    return float(-np.sum(c - 0.5 * k * np.log(v) - 0.5 * (nu + k) * np.log1p(q / (nu * v))))


def fit_curve(
    errors: np.ndarray,
    inliers: np.ndarray,
    threshold: int,
    base: tuple[float, float],
    constant: bool = False,
) -> CurveFit:
    """Fit v_max, v_min (and ν) to ``errors`` (M, k) at ``inliers`` (M,) by maximum
    likelihood; ``constant``: one variance for all inlier counts. ``base``: the base table's
    (v_max, v_min); where too few pairs lie below ``threshold`` to fit v_max, the base's v_max
    is kept (at least the fitted v_min): the runs say nothing of weak pairs, so their variance
    stays the base table's."""
    base_max, base_min = base
    base_ratio = base_max / base_min
    e = np.asarray(errors, dtype=float)
    if e.ndim == 1:
        e = e[:, None]
    k = e.shape[1]
    q = np.einsum("ij,ij->i", e, e)
    f = np.clip(np.asarray(inliers, dtype=float) / threshold, 0.0, 1.0)
    weak = int((f < 1.0).sum())
    fit_max = not constant and weak >= MIN_WEAK_PAIRS
    v0 = max(float(np.median(q[f >= 1.0] if (f >= 1.0).any() else q)) / k, 1e-30)

    def v_max_for(v_min: float, x2: float) -> float:
        """v_max beside ``v_min``: fitted (x2 its log excess ratio), else the base's (not
        scaled with the fitted pairs), at least v_min; v_min itself for ``constant``."""
        if fit_max:
            return v_min * (1.0 + float(np.exp(x2)))
        return v_min if constant else max(base_max, v_min)

    def curve(x: np.ndarray) -> np.ndarray:
        v_min = float(np.exp(x[0]))
        v_max = v_max_for(v_min, x[2])
        return v_max + (v_min - v_max) * f

    def nll(x: np.ndarray) -> float:
        return _t_nll(q, curve(x), float(np.exp(x[1])), k)

    x0 = np.array([np.log(v0), np.log(5.0), np.log(max(base_ratio - 1.0, 1e-3))])
    bounds = [(np.log(v0) - 30, np.log(v0) + 30), (np.log(0.5), np.log(200.0)), (-20.0, 20.0)]
    res = optimize.minimize(nll, x0, method="L-BFGS-B", bounds=bounds)
    nu = float(np.exp(res.x[1]))
    v_min = float(np.exp(res.x[0]))
    c = coverage_scale(q, curve(res.x), k)
    return CurveFit(v_max_for(c * v_min, res.x[2]), c * v_min, nu, len(q), weak, fit_max)


def coverage_scale(q: np.ndarray, v: np.ndarray, k: int) -> float:
    """``c`` such that the :data:`FIT_COVERAGE` ellipsoid of N(0, c·v·I) holds that share of
    the errors with squared norms ``q``."""
    return float(np.quantile(q / v, FIT_COVERAGE) / stats.chi2.ppf(FIT_COVERAGE, k))


def coverage(errors: np.ndarray, variance: np.ndarray) -> float:
    """Share of pairs whose error (M, k) lies inside the 95 % ellipsoid of N(0, variance·I)
    (``variance`` (M,) per pair, or (M, k) per component)."""
    e = np.asarray(errors, dtype=float)
    if e.ndim == 1:
        e = e[:, None]
    v = np.asarray(variance, dtype=float)
    v = v[:, None] if v.ndim == 1 else v
    m = np.sum(e**2 / v, axis=1)
    return float(np.mean(m <= stats.chi2.ppf(COVERAGE, e.shape[1]))) if len(m) else float("nan")


@dataclass(frozen=True)
class DirectionFit:
    """The camera direction's across-track fit: variance ``max((|t|·tan σ)², floor) + (k·θ)²``
    m² of a step of |t| m over a pair turning θ rad (:func:`uwfuse.fuse.noise.camera_across_var`),
    Gaussian-equivalent; ``per_rad_m`` is k."""

    sd_deg: float
    floor_m2: float
    nu: float
    pairs: int
    per_rad_m: float = 0.0
    vertical_bias_deg: float = 0.0

    def variance(self, step_m: np.ndarray, turn_rad: np.ndarray | None = None) -> np.ndarray:
        s = np.asarray(step_m, dtype=float) * np.tan(np.radians(self.sd_deg))
        v = np.maximum(s**2, self.floor_m2)
        if turn_rad is not None:
            v = v + (self.per_rad_m * np.asarray(turn_rad, dtype=float)) ** 2
        return v


def fit_direction(
    errors_m: np.ndarray, step_m: np.ndarray, turn_rad: np.ndarray | None = None
) -> DirectionFit:
    """Fit σ, the floor (and, given each pair's rotation ``turn_rad``, the growth k per radian
    turned) of the across-track variance to the direction's errors across the true step, in
    metres (M, 2), by maximum likelihood under a t (as :func:`fit_curve`); a smooth
    ``(|t|·tan σ)² + floor`` stands in for the max while fitting."""
    e = np.asarray(errors_m, dtype=float)
    q = np.einsum("ij,ij->i", e, e)
    s2 = np.asarray(step_m, dtype=float) ** 2
    t2 = np.zeros_like(q) if turn_rad is None else np.asarray(turn_rad, dtype=float) ** 2
    turns = turn_rad is not None and bool(np.any(t2 > 0))
    a0 = max(float(np.median(q / np.maximum(s2, 1e-12))) / 2, 1e-12)
    b0 = max(float(np.median(q)) / 2, 1e-16)
    c0 = max(b0 / max(float(np.median(t2)), 1e-12), 1e-16)

    def var(x: np.ndarray, smooth: bool) -> np.ndarray:
        v = (
            np.exp(x[0]) * s2 + np.exp(x[1])
            if smooth
            else np.maximum(np.exp(x[0]) * s2, np.exp(x[1]))
        )
        return v + np.exp(x[3]) * t2 if turns else v

    def nll(x: np.ndarray) -> float:
        return _t_nll(q, var(x, True), float(np.exp(x[2])), 2)

    x0 = np.array([np.log(a0), np.log(b0) - 2.0, np.log(5.0), np.log(c0) - 2.0])
    bounds = [(np.log(a0) - 30, np.log(a0) + 10), (np.log(b0) - 30, np.log(b0) + 10),
              (np.log(0.5), np.log(200.0)), (np.log(c0) - 30, np.log(c0) + 10)]  # fmt: skip
    res = optimize.minimize(nll, x0, method="L-BFGS-B", bounds=bounds)
    nu = float(np.exp(res.x[2]))
    a, b = float(np.exp(res.x[0])), float(np.exp(res.x[1]))
    k2 = float(np.exp(res.x[3])) if turns else 0.0
    c = coverage_scale(q, var(res.x, False), 2)  # the fusion's max form
    sd = float(np.degrees(np.arctan(np.sqrt(c * a))))
    return DirectionFit(sd, c * b, nu, len(q), float(np.sqrt(c * k2)))


#: fewer runs than this: no shared bias fitted (one run's mean is one draw)
MIN_BIAS_RUNS = 3


def shared_bias(runs: list[tuple[np.ndarray, np.ndarray]]) -> float:
    """σ of a bias that a run's pairs share, in degrees of the values' radians: per run
    ``(values (M,), weights (M,))``, the weighted mean m of the values and its own sampling
    variance v (the pairs as independent). The camera direction's elevation: the vertical
    errors (rad) weighted by the step, σ in deg; a rotation rate: each pair's error over its
    duration (rad/s) weighted by the duration (m: the run's summed error over its time), σ
    in deg/s. A Gaussian bias of σ gives
    m² = (σ² + v) χ²₁, so σ² is the root of median over runs of m² / (σ² + v) = the median
    of χ²₁ (0.455; a median, so one run with a bad stretch does not set it), 0 where the
    runs' spread is no more than their pairs' own. 0 with fewer than :data:`MIN_BIAS_RUNS`
    runs."""
    if len(runs) < MIN_BIAS_RUNS:
        return 0.0
    m2, var = [], []
    for e, w in runs:
        e, w = np.asarray(e, dtype=float), np.asarray(w, dtype=float)
        if len(e) == 0 or w.sum() <= 0:
            continue
        m = float(np.sum(w * e) / np.sum(w))
        m2.append(m * m)
        var.append(float(np.sum((w * (e - m)) ** 2) / np.sum(w) ** 2))
    if len(m2) < MIN_BIAS_RUNS:
        return 0.0
    a, v, half = np.array(m2), np.array(var), stats.chi2.ppf(0.5, 1)

    def excess(s2: float) -> float:
        return float(np.median(a / np.maximum(s2 + v, 1e-300))) - half

    if excess(0.0) <= 0:
        return 0.0
    s2 = optimize.brentq(excess, 0.0, float(a.max()) / half, xtol=1e-30, rtol=1e-10)
    return float(np.degrees(np.sqrt(s2)))
