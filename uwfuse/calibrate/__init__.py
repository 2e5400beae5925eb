"""``uwfuse calibrate``: the noise model (Eq. 11's curves, ``[fuse.noise]``) fitted to runs
with ground truth.

:mod:`~uwfuse.calibrate.errors` gives each pair's error against the truth,
:mod:`~uwfuse.calibrate.fit` the maximum-likelihood fit; :func:`calibrate_runs` pools runs,
fits every factor type and checks each model's 95 % coverage before and after.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uwfuse.calibrate.errors import PairErrors, camera_errors, sonar_errors
from uwfuse.calibrate.fit import (
    CurveFit,
    DirectionFit,
    coverage,
    fit_curve,
    fit_direction,
    shared_bias,
)
from uwfuse.errors import InputError
from uwfuse.fuse import noise
from uwfuse.fuse.config import NoiseConfig

#: factor type → (NoiseConfig prefix of its variances, unit of its errors)
FACTORS = {
    "sonar_trans": ("sonar_trans_var", "m"),
    "sonar_rot": ("sonar_rot_var", "rad"),
    "camera_rot": ("camera_rot_var", "rad"),
    "camera_dir": ("camera_direction_sd_deg", "m"),
}


@dataclass(frozen=True)
class Calibration:
    """The fitted ``[fuse.noise]`` table, each factor's fit, and each factor's share of pairs
    inside the model's 95 % ellipsoid under the base table (``before``) and the fitted one
    (``after``)."""

    noise: NoiseConfig
    fits: dict[str, CurveFit | DirectionFit]
    before: dict[str, float]
    after: dict[str, float]
    pairs: dict[str, int]
    errors: dict[str, PairErrors]
    checked_on_holdout: bool = False


def read_run(run_dir: str | Path) -> dict[str, PairErrors]:
    """Per-pair errors of one ``uwfuse run`` folder (``estimates/*.csv``, ``ground_truth.csv``)."""
    from uwfuse.io.estimates import read_camera_estimates, read_sonar_estimates
    from uwfuse.io.trajectory import read_ground_truth

    d = Path(run_dir)
    est, gt_path = d / "estimates", d / "ground_truth.csv"
    for p in (est / "sonar_estimates.csv", est / "camera_estimates.csv", gt_path):
        if not p.exists():
            raise InputError(f"{p}: not found (calibrate needs a run folder with ground truth)")
    gt = read_ground_truth(gt_path)
    arm = None
    try:
        T = json.loads((est / "manifest.json").read_text(encoding="utf-8"))["T_body_sensor"]
        arm = np.asarray(T["camera"], dtype=float)[:3, 3]
    except (OSError, ValueError, KeyError, TypeError, IndexError):
        pass
    out = sonar_errors(read_sonar_estimates(est / "sonar_estimates.csv"), gt)
    out.update(camera_errors(read_camera_estimates(est / "camera_estimates.csv"), gt, arm))
    return out


def pool(runs: list[dict[str, PairErrors]]) -> dict[str, PairErrors]:
    """Several runs' per-pair errors, pooled per factor type."""
    return {f: PairErrors.concat([r[f] for r in runs]) for f in FACTORS}


def model_variance(factor: str, e: PairErrors, cfg: NoiseConfig) -> np.ndarray:
    """Per-pair variance (M,) of ``factor``'s error components under the table ``cfg`` (the
    fusion's: Table I curves; the camera's direction across its step by
    :func:`~uwfuse.fuse.noise.camera_across_var` on robust pairs, Eq. 13 elsewhere, with the
    robust sonar's variance). The direction's shared elevation bias is a run's, not a pair's
    (``camera_vertical_bias_deg``), so it is not in a pair's variance here."""
    n = e.inliers
    if factor == "sonar_trans":
        return noise.sonar_trans_var(n, cfg)
    if factor == "sonar_rot":
        return noise.sonar_rot_var(n, cfg)
    if factor == "camera_rot":
        return noise.camera_rot_var(n, cfg)
    along = noise.camera_trans_var(n, cfg.sonar_trans_var_min, cfg)
    step = np.column_stack([e.step_m, np.zeros((len(n), 2))])
    across = noise.camera_across_var(step, along, cfg, e.turn_rad)
    return np.where(n >= cfg.inlier_threshold, across, along)


def _metric_errors(factor: str, e: PairErrors) -> np.ndarray:
    """Errors in the units the model's variance is in (the direction's angle times the step)."""
    return e.errors * e.step_m[:, None] if factor == "camera_dir" else e.errors


def evaluate(errors: dict[str, PairErrors], cfg: NoiseConfig) -> dict[str, float]:
    """Each factor type's share of pairs inside its 95 % ellipsoid under ``cfg``."""
    return {f: coverage(_metric_errors(f, e), model_variance(f, e, cfg)) for f, e in errors.items()}


def rate_bias(runs: list[PairErrors], threshold: int) -> tuple[float, ...]:
    """σ (deg/s) per axis of the rotation rate bias that a run's robust pairs (≥
    ``threshold`` inliers) share, one factor type's errors per run
    (:func:`~uwfuse.calibrate.fit.shared_bias` of each pair's error over its duration)."""
    axes = []
    for k in range(runs[0].errors.shape[1] if runs else 0):
        per_run = []
        for e in runs:
            ok = (e.dt_s > 0) & (e.inliers >= threshold)
            per_run.append((e.errors[ok, k] / e.dt_s[ok], e.dt_s[ok]))
        axes.append(shared_bias(per_run))
    return tuple(axes)


#: robust pairs (at or above the inlier threshold) each factor type needs for a fit
MIN_ROBUST_PAIRS = 20


def fit_noise(
    errors: dict[str, PairErrors],
    base: NoiseConfig,
    runs: list[dict[str, PairErrors]] | None = None,
) -> tuple[NoiseConfig, dict]:
    """The ``[fuse.noise]`` table fitted to pooled errors; other keys stay ``base``'s. With
    each run's own errors (``runs``), also the biases a run's pairs share
    (:func:`~uwfuse.calibrate.fit.shared_bias`): the camera direction's elevation and the
    camera's rotation rate per axis (:func:`rate_bias`)."""
    thr = base.inlier_threshold
    for f, e in errors.items():
        n_robust = int(np.sum(e.inliers >= thr))
        if n_robust < MIN_ROBUST_PAIRS:
            raise InputError(
                f"{f}: {n_robust} pairs with at least {thr} inliers in the runs, "
                f"{MIN_ROBUST_PAIRS} needed to fit its curve; calibrate on longer or clearer dives"
            )
    fits: dict[str, CurveFit | DirectionFit] = {}
    new: dict[str, Any] = {}
    for f in ("sonar_trans", "sonar_rot", "camera_rot"):
        prefix = FACTORS[f][0]
        e = errors[f]
        ends = (getattr(base, f"{prefix}_max"), getattr(base, f"{prefix}_min"))
        fit = fit_curve(e.errors, e.inliers, thr, ends)
        fits[f] = fit
        new[f"{prefix}_max"], new[f"{prefix}_min"] = fit.var_max, fit.var_min
    e = errors["camera_dir"]
    robust = e.inliers >= thr
    d = fit_direction(_metric_errors("camera_dir", e)[robust], e.step_m[robust], e.turn_rad[robust])
    if runs:
        vertical = []
        for r in runs:
            c = r["camera_dir"]
            ok = c.inliers >= thr
            vertical.append((c.errors[ok, 0], c.step_m[ok]))
        d = dataclasses.replace(d, vertical_bias_deg=shared_bias(vertical))
        new["camera_vertical_bias_deg"] = d.vertical_bias_deg
        new["camera_rot_bias_deg_per_s"] = rate_bias([r["camera_rot"] for r in runs], thr)
    fits["camera_dir"] = d
    new["camera_direction_sd_deg"] = d.sd_deg
    new["camera_across_var_min"] = d.floor_m2
    new["camera_across_sd_per_rad_m"] = d.per_rad_m
    # Eq. 13-14: a robust camera pair's translation is the robust sonar's scale times its
    # direction, so its variance along the step is the robust sonar's (the paper's 1e-4 both)
    new["camera_trans_mult_min"] = min(new["sonar_trans_var_min"], base.camera_trans_mult_max)
    cfg = dataclasses.replace(base, **new)
    cfg.validate()
    return cfg, fits


def calibrate_runs(
    run_dirs: list[str | Path],
    base: NoiseConfig | None = None,
    holdout: list[str | Path] | None = None,
) -> Calibration:
    """Fit the noise table on the pooled ``run_dirs``; coverage is checked on ``holdout``
    runs where given (else on the calibration runs themselves)."""
    if not run_dirs:
        raise InputError("no run folders given")
    base = base or NoiseConfig()
    runs = [read_run(d) for d in run_dirs]
    errors = pool(runs)
    cfg, fits = fit_noise(errors, base, runs)
    check = pool([read_run(d) for d in holdout]) if holdout else errors
    return Calibration(
        noise=cfg,
        fits=fits,
        before=evaluate(check, base),
        after=evaluate(check, cfg),
        pairs={f: len(e.inliers) for f, e in check.items()},
        errors=errors,
        checked_on_holdout=bool(holdout),
    )


def noise_toml(cfg: NoiseConfig, cal: Calibration | None = None, runs: int = 0) -> str:
    """The ``[fuse.noise]`` table as TOML text (``--config`` of fuse / run); with ``cal``,
    headed by comment lines holding its per-factor check (the loader ignores them)."""
    import tomli_w

    from uwfuse.config import to_mapping

    head = []
    if cal is not None:
        where = "held-out runs" if cal.checked_on_holdout else "the fitted runs themselves"
        head = [
            f"# [fuse.noise] fitted by uwfuse calibrate on {runs} run(s) with ground truth.",
            f"# Per-factor check on {where}: share of pairs inside the model's 95 % ellipsoid",
            "# (about 95 % if the model is consistent), base table -> this table:",
        ]
        head += [
            f"#   {f:<12} {cal.pairs[f]:>6} pairs  {cal.before[f]:6.1%} -> {cal.after[f]:6.1%}"
            for f in cal.before
        ]
        head.append("")
    return "\n".join(head) + tomli_w.dumps({"fuse": {"noise": to_mapping(cfg)}})
