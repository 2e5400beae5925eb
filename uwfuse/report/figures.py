"""Report figures (matplotlib, Agg, PNG). Each figure is a function of :class:`RunData`
returning a matplotlib Figure, or None where its data is missing.

Top view is north up: east (y) on the horizontal axis, north (x) vertical; depth (z) is
plotted increasing downwards.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from uwfuse.evaluate.metrics import path_lengths
from uwfuse.io.trajectory import Trajectory
from uwfuse.report.rundir import RunData, load_run

log = logging.getLogger("uwfuse")


class _Styles(dict):
    """Line style by run name; a run named by its sensors (``sonar+depth+attitude``, a run
    with navigation sensors) gets the next colour of :attr:`EXTRA` on first use."""

    EXTRA = ("#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")

    def __missing__(self, name: str) -> dict:
        n = len(self) - 4
        self[name] = {"color": self.EXTRA[n % len(self.EXTRA)], "lw": 0.9, "label": name}
        return self[name]


STYLE = _Styles(
    {
        "fused": {"color": "#1f77b4", "lw": 1.8, "label": "fused"},
        "sonar": {"color": "#ff7f0e", "lw": 1.1, "ls": "--", "label": "sonar only"},
        "camera": {"color": "#2ca02c", "lw": 1.1, "ls": "-.", "label": "camera only"},
        "ground_truth": {"color": "black", "lw": 1.1, "ls": ":", "label": "ground truth"},
    }
)
DPI = 110
#: the NEES panel's axis: a position NEES of 3 is ideal, 14.16 the 3σ bound; the prior's node
#: (NEES ≈ 0) and far-off values lie outside
NEES_BAND = (1e-2, 1e3)


def _figure(w: float, h: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _legend_outside(ax) -> None:
    """The legend to the right of the axes, where it cannot cover data."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)


def _all_trajs(data: RunData) -> dict[str, Trajectory]:
    d = {"fused": data.fused} | data.baselines
    if data.ground_truth is not None:
        d["ground_truth"] = data.ground_truth
    return d


def _nice(x: float) -> float:
    """Round up to 1, 2 or 5 × 10^k."""
    if not x > 0:
        return 1.0
    e = 10 ** np.floor(np.log10(x))
    for m in (1, 2, 5, 10):
        if m * e >= x:
            return float(m * e)
    return float(10 * e)


def ellipse_nodes(s: np.ndarray, spacing_m: float) -> np.ndarray:
    """Indices of nodes every ``spacing_m`` metres of path (first and last included), from the
    accumulated path length ``s`` (m) at every node (:func:`path_lengths`)."""
    if len(s) == 0:
        return np.zeros(0, dtype=int)
    marks = np.arange(0.0, s[-1] + 1e-9, spacing_m)
    idx = np.unique(np.minimum(np.searchsorted(s, marks), len(s) - 1))
    return np.unique(np.concatenate([idx, [len(s) - 1]]))


def ellipse_polygons(centers_en: np.ndarray, cov_en: np.ndarray, k: float = 3.0, n: int = 48):
    """(M, n, 2) outlines of the k-σ ellipses of (M, 2, 2) covariances (east, north order)."""
    w, V = np.linalg.eigh(0.5 * (cov_en + np.swapaxes(cov_en, 1, 2)))
    w = np.sqrt(np.maximum(w, 0.0))
    a = np.linspace(0, 2 * np.pi, n)
    circle = np.stack([np.cos(a), np.sin(a)], axis=0)  # (2, n)
    pts = np.einsum("mij,mj,jn->mni", V, k * w, circle)
    return centers_en[:, None, :] + pts


def fig_top_view(data: RunData):
    """Top view, north up, with 3σ horizontal position ellipses of the fused run."""
    from matplotlib.collections import PolyCollection

    fig = _figure(7.5, 6.5)
    ax = fig.add_subplot()
    for name, tr in _all_trajs(data).items():
        if len(tr) == 0:
            continue
        ax.plot(tr.positions_xyz[:, 1], tr.positions_xyz[:, 0], **STYLE[name])
    f = data.fused
    s = path_lengths(f.positions_xyz)
    L = float(s[-1]) if len(f) else 0.0
    spacing = _nice(max(L / 20.0, 0.5))
    P = f.position_cov_world
    title = "Top view (north up)"
    if P is not None and len(f):
        idx = ellipse_nodes(s, spacing)
        C = P[idx][:, :2, :2][:, ::-1, ::-1]  # (north, east) → (east, north)
        centers = f.positions_xyz[idx][:, [1, 0]]
        polys = ellipse_polygons(centers, C)
        ax.add_collection(
            PolyCollection(
                polys,
                facecolors=(0.12, 0.47, 0.71, 0.12),
                edgecolors=(0.12, 0.47, 0.71, 0.8),
                linewidths=0.8,
                label=f"fused 3σ, every {spacing:g} m",
            )
        )
        title += f": 3σ ellipses every {spacing:g} m of path"
    if len(f):
        ax.plot(f.positions_xyz[0, 1], f.positions_xyz[0, 0], "o", color="k", ms=6, label="start")
        ax.plot(f.positions_xyz[-1, 1], f.positions_xyz[-1, 0], "s", color="#1f77b4", ms=6,
                label="end (fused)")  # fmt: skip
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east y [m]")
    ax.set_ylabel("north x [m]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    _legend_outside(ax)
    return fig


def fig_depth(data: RunData):
    """Depth (z, NED down) over time."""
    from uwfuse.evaluate.observability import unobserved

    fig = _figure(8, 3.2)
    ax = fig.add_subplot()
    gone = []
    for name, tr in _all_trajs(data).items():
        m = unobserved(tr) if tr.cov6 is not None else None
        if m is not None and np.mean(m[1:, 2]) > 0.5:  # its depth is the prior's, not measured
            gone.append(STYLE[name]["label"])
            continue
        ax.plot(tr.t - data.fused.t[0], tr.positions_xyz[:, 2], **STYLE[name])
    for label in gone:  # in the legend, where it covers no track
        ax.plot([], [], " ", label=f"{label}: depth\nunobserved, not plotted")
    ax.invert_yaxis()
    ax.set_xlabel("time since start [s]")
    ax.set_ylabel("depth z [m]")
    ax.set_title("Depth over time")
    ax.grid(True, alpha=0.3)
    _legend_outside(ax)
    return fig


def fig_std_dev(data: RunData):
    """Per-axis standard deviation over time, log scale (the paper's Fig. 7/8 view). Where an
    axis is unobserved (:mod:`uwfuse.evaluate.observability`) it is not plotted; the panel
    says which run leaves it unobserved instead."""
    from uwfuse.evaluate.observability import AXES, standard_deviations, unobserved

    trajs = {
        k: v for k, v in ({"fused": data.fused} | data.baselines).items() if v.cov6 is not None
    }
    if not trajs:
        return None
    fig = _figure(8, 8.6)
    axes = fig.subplots(len(AXES), 1, sharex=True)
    units = ("north x [m]", "east y [m]", "depth z [m]", "roll [deg]", "pitch [deg]", "yaw [deg]")
    t_ref = data.fused.t[0]
    gone: list[list[str]] = [[] for _ in AXES]
    for name, tr in trajs.items():
        sd, mask = standard_deviations(tr), unobserved(tr)
        for k, ax in enumerate(axes):
            y = np.where((sd[:, k] > 0) & ~mask[:, k], sd[:, k], np.nan)
            if np.isfinite(y).any():
                ax.plot(tr.t - t_ref, y, **STYLE[name])
            if mask[1:, k].any():
                share = float(np.mean(mask[1:, k]))
                what = (
                    "unobserved" if share > 0.99 else f"unobserved at {100 * share:.0f} % of nodes"
                )
                gone[k].append(f"{STYLE[name]['label']}: {what}")
    for ax, lab, g in zip(axes, units, gone, strict=True):
        ax.set_yscale("log")
        ax.set_ylabel(f"σ {lab}", fontsize=8)
        ax.grid(True, which="both", alpha=0.25)
        if g:
            ax.text(0.99, 0.07, "; ".join(g) + " (not plotted)", transform=ax.transAxes,
                    ha="right", va="bottom", fontsize=8, color="#9a3412",
                    bbox={"fc": "#fff7ed", "ec": "#fdba74", "lw": 0.6})  # fmt: skip
    axes[0].set_title("Standard deviation per axis (world position, body rotation), log scale")
    handles = {h.get_label(): h for ax in axes for h in ax.get_lines()}
    fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncols=3,
               fontsize=8)  # fmt: skip
    axes[-1].set_xlabel("time since start [s]")
    return fig


def _shade_outages(ax, windows, t_ref, color):
    for k, (a, b) in enumerate(windows):
        ax.axvspan(a - t_ref, b - t_ref, color=color, alpha=0.15, lw=0,
                   label="outage (< threshold)" if k == 0 else None)  # fmt: skip


def fig_inliers(data: RunData):
    """Inlier counts per sensor with the threshold line and outage windows shaded."""
    from uwfuse.evaluate.sensors import outage_windows

    streams = [(n, e) for n, e in (("sonar", data.sonar), ("camera", data.camera)) if e is not None]
    if not streams:
        return None
    thr = data.inlier_threshold
    t_ref = data.fused.t[0]
    fig = _figure(8, 2.6 * len(streams) + 0.4)
    axes = np.atleast_1d(fig.subplots(len(streams), 1, sharex=True))
    for ax, (name, e) in zip(axes, streams, strict=True):
        tm = 0.5 * (e.t0 + e.t1) - t_ref
        ax.plot(tm, e.inliers, color=STYLE[name]["color"], lw=0.9, label=f"{name} inliers")
        ax.axhline(thr, color="red", lw=1.0, ls="--", label=f"threshold {thr}")
        _shade_outages(ax, outage_windows(e.t0, e.t1, e.inliers, thr), t_ref, "red")
        ax.set_ylabel("inliers per pair")
        ax.set_ylim(bottom=0)
        ax.set_title(f"{name}: inliers per frame pair", fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time since start [s]")
    return fig


def fig_disagreement(data: RunData):
    """Each sensor's per-pair estimate minus the fused motion of the same pair."""
    from uwfuse.evaluate.sensors import camera_disagreement, outage_windows, sonar_disagreement

    if data.sonar is None and data.camera is None:
        return None
    thr = data.inlier_threshold
    t_ref = data.fused.t[0]
    rows = []
    if data.sonar is not None:
        d = sonar_disagreement(data.fused, data.sonar)
        w = outage_windows(data.sonar.t0, data.sonar.t1, data.sonar.inliers, thr)
        rows.append(("sonar", d, w, "translation_m", "sonar |Δ(x, y)| [m]", "yaw_deg",
                     "sonar Δyaw [deg]"))  # fmt: skip
    if data.camera is not None:
        d = camera_disagreement(data.fused, data.camera, data.camera_lever_arm_m)
        w = outage_windows(data.camera.t0, data.camera.t1, data.camera.inliers, thr)
        rows.append(("camera", d, w, "direction_deg", "camera direction angle [deg]",
                     "rotation_deg", "camera rotation angle [deg]"))  # fmt: skip
    fig = _figure(9, 2.6 * len(rows) + 0.5)
    axes = np.atleast_2d(fig.subplots(len(rows), 2, sharex=True))
    for r, (name, d, w, k1, l1, k2, l2) in enumerate(rows):
        for c, (k, lab) in enumerate(((k1, l1), (k2, l2))):
            ax = axes[r, c]
            ax.plot(d["t"] - t_ref, d[k], ".", ms=2.0, color=STYLE[name]["color"])
            _shade_outages(ax, w, t_ref, "red")
            ax.set_ylabel(lab, fontsize=8)
            ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time since start [s]")
    fig.suptitle("Per-pair disagreement: sensor estimate vs fused motion (outages shaded)")
    return fig


def _position_unobserved(tr: Trajectory) -> bool:
    """Any world position axis unobserved at most nodes (its NEES says nothing)."""
    from uwfuse.evaluate.observability import unobserved

    m = unobserved(tr)
    return m is not None and bool(np.mean(m[:, :3].any(axis=1)) > 0.5)


def fig_errors(data: RunData, max_dt_s: float = 0.01):
    """Position error (unaligned) over time for every run, and each run's position NEES over
    time against χ²₃: its 95 % band (0.22–9.35), mean 3 and the 3σ line 14.16."""
    from uwfuse.errors import InputError
    from uwfuse.evaluate.consistency import chi2_threshold
    from uwfuse.evaluate.summary import node_errors

    def chi2_band(k: int) -> tuple[float, float]:
        return chi2_threshold(k, 0.025), chi2_threshold(k, 0.975)

    if data.ground_truth is None:
        return None
    errs = {}
    for name, tr in ({"fused": data.fused} | data.baselines).items():
        try:
            errs[name] = node_errors(tr, data.ground_truth, max_dt_s)
        except InputError as e:
            log.debug("errors figure: %s skipped: %s", name, e)
    if not errs:
        return None
    has_nees = any(np.isfinite(e["position_nees"]).any() for e in errs.values())
    unobs = {n for n in errs if _position_unobserved(({"fused": data.fused} | data.baselines)[n])}
    fig = _figure(8, 5.6 if has_nees else 3.2)
    axes = np.atleast_1d(fig.subplots(2 if has_nees else 1, 1, sharex=True))
    t_ref = data.fused.t[0]
    for name, e in errs.items():
        axes[0].plot(e["t"] - t_ref, e["translation_m"], **STYLE[name])
    axes[0].set_ylabel("position error [m]")
    axes[0].set_title("Position error vs ground truth (no alignment; start pose known)")
    axes[0].grid(True, alpha=0.3)
    _legend_outside(axes[0])
    if has_nees:
        ax = axes[1]
        left_out = []
        for name, e in errs.items():
            v = e["position_nees"]
            if not np.isfinite(v).any():
                continue
            if name in unobs:
                left_out.append(STYLE[name]["label"])
                continue
            ax.plot(e["t"] - t_ref, np.where(v > 0, v, np.nan), **STYLE[name])
        lo, hi = chi2_band(3)
        ax.axhspan(lo, hi, color="gray", alpha=0.22, lw=0,
                   label=f"χ²₃ 95 %: {lo:.2f}–{hi:.2f}")  # fmt: skip
        ax.axhline(3.0, color="gray", lw=0.8, label="χ²₃ mean 3")
        ax.axhline(chi2_threshold(3), color="red", ls="--", lw=1.0, label="3σ: χ²₃(0.9973) = 14.16")
        ax.set_yscale("log")
        ax.set_ylim(*NEES_BAND)
        ax.set_ylabel("position NEES")
        ax.grid(True, which="both", alpha=0.25)
        _legend_outside(ax)
        if left_out:
            ax.text(0.99, 0.04, ", ".join(left_out) + ": position unobserved, no NEES",
                    transform=ax.transAxes, ha="right", fontsize=8, color="#9a3412")  # fmt: skip
    axes[-1].set_xlabel("time since start [s]")
    return fig


FIGURES = {
    "top_view": fig_top_view,
    "depth": fig_depth,
    "std_dev": fig_std_dev,
    "inliers": fig_inliers,
    "disagreement": fig_disagreement,
    "errors": fig_errors,
}


def make_figures(run: str | Path | RunData, out_dir: str | Path | None = None) -> dict[str, Path]:
    """Render every figure whose data exists to ``out_dir`` (default ``RUN_DIR/figures``) as
    PNG. Returns {name: png path}, in report order. Old PNGs of figures that cannot be made
    now are removed so the folder matches the report."""
    import matplotlib

    matplotlib.use("Agg")
    from uwfuse.io.atomic import atomic_path

    data = run if isinstance(run, RunData) else load_run(run)
    out = Path(out_dir) if out_dir is not None else data.run_dir / "figures"
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    for name, fn in FIGURES.items():
        target = out / f"{name}.png"
        fig = fn(data)
        if fig is None:
            target.unlink(missing_ok=True)
            continue
        with atomic_path(target) as tmp:
            fig.savefig(tmp, format="png", dpi=DPI)
        paths[name] = target
        log.debug("figure %s → %s", name, target)
    return paths
