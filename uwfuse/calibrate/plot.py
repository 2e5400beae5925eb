"""The calibration figure: each factor's per-pair error against inliers, with the fitted and
the base (e.g. the paper's) 95 % bounds (matplotlib, Agg, PNG)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy import stats

from uwfuse.calibrate import FACTORS, Calibration, _metric_errors, model_variance
from uwfuse.fuse.config import NoiseConfig


def plot_calibration(cal: Calibration, base: NoiseConfig, path: str | Path) -> None:
    """Write a PNG: per factor type, each pair's error norm (its units) against its inliers
    (the camera's direction, robust pairs: against the true step length), and the 95 % radius
    of the fitted and the base model."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 8), layout="constrained")
    canvas = FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2).ravel()
    for ax, (f, (_, unit)) in zip(axes, FACTORS.items(), strict=True):
        e = cal.errors[f]
        if f == "camera_dir":  # robust pairs: the weak ones get Eq. 13's variance
            keep = e.inliers >= cal.noise.inlier_threshold
            e = e.subset(keep)
        err = np.linalg.norm(_metric_errors(f, e), axis=1)
        k = e.errors.shape[1]
        r = np.sqrt(stats.chi2.ppf(0.95, k))
        x = e.step_m if f == "camera_dir" else e.inliers
        ax.scatter(x, err, s=4, alpha=0.4, color="0.3", label="pairs")
        order = np.argsort(x)
        for cfg, name, color in ((cal.noise, "fitted", "C0"), (base, "base", "C3")):
            v = model_variance(f, e, cfg)[order]
            ax.plot(x[order], r * np.sqrt(v), color=color, label=f"{name} 95 %")
        ax.set_yscale("log")
        ax.set_xlabel("true step, m" if f == "camera_dir" else "inliers")
        ax.set_ylabel(f"|error|, {unit}")
        ax.set_title(f"{f}: inside 95 %: base {cal.before[f]:.1%}, fitted {cal.after[f]:.1%}")
        ax.legend(fontsize=8)
    canvas.print_png(str(path))
