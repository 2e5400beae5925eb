"""``report.html``: one self-contained page per run (figures as base64 PNG data URIs, inline
CSS, no scripts, no external resources), built from a run folder."""

from __future__ import annotations

import base64
import datetime as _dt
import html
import json
import logging
from pathlib import Path

from uwfuse import __version__
from uwfuse.report.rundir import RunData, config_of, load_run

log = logging.getLogger("uwfuse")

SECTIONS = (
    ("summary", "Summary"),
    ("trajectory", "Trajectory"),
    ("uncertainty", "Uncertainty"),
    ("sensors", "Sensor health"),
    ("accuracy", "Accuracy"),
    ("details", "Run details"),
    ("config", "Configuration"),
)

CAPTIONS = {
    "top_view": "Top view, north up (east y horizontal, north x vertical). Fused trajectory with "
    "3σ horizontal position ellipses (3 standard deviations along the principal axes of the "
    "world-frame position covariance), single-sensor baselines and ground truth where present.",
    "depth": "Depth (z, NED, positive down) over time.",
    "std_dev": "Standard deviation per world axis and of yaw from the marginal covariances, "
    "log scale: fused vs sonar-only vs camera-only (the paper's Fig. 7/8 view). Fusion should "
    "stay below both single-sensor runs and not jump when one sensor drops out.",
    "inliers": "Inliers per frame pair for each sensor. Dashed: the robustness threshold; "
    "shaded: outage windows (runs of pairs below the threshold).",
    "disagreement": "Per-pair disagreement between each sensor's own estimate and the fused "
    "motion of the same interval (fused poses interpolated at the pair times). The camera "
    "gives only a translation direction, so its translation is compared as an angle.",
    "errors": "Position error against ground truth without alignment (the start pose is known), "
    "and the fused position NEES per node: 3 on average if the covariances are honest; nodes "
    "above the dashed line lie outside their 3σ ellipsoid.",
}

CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',Helvetica,Arial,sans-serif;margin:0;
color:#1b1f23;background:#fafbfc;line-height:1.45}
main{max-width:1100px;margin:0 auto;padding:1.2em 2em 3em}
h1{font-size:1.7em;margin:.3em 0 .1em}h2{border-bottom:2px solid #d0d7de;padding-bottom:.2em;
margin-top:1.8em}h3{margin-bottom:.3em}
.meta{color:#57606a;font-size:.9em}
nav a{margin-right:1em;color:#0969da;text-decoration:none;font-size:.95em}
figure{margin:1em 0;background:#fff;border:1px solid #d0d7de;border-radius:6px;padding:.6em}
figure img{max-width:100%;height:auto;display:block;margin:0 auto}
figcaption{color:#57606a;font-size:.88em;margin-top:.4em}
table{border-collapse:collapse;margin:.6em 0;background:#fff;font-size:.92em}
th,td{border:1px solid #d0d7de;padding:.3em .7em;text-align:right;vertical-align:top}
th{background:#f0f3f6}td.k,th.k{text-align:left}
td.best{font-weight:700;background:#e6f4ea}
.notes{background:#fff8c5;border:1px solid #d4a72c;border-radius:6px;padding:.5em 1.2em}
.cards{display:flex;flex-wrap:wrap;gap:.8em}
.card{background:#fff;border:1px solid #d0d7de;border-radius:6px;padding:.5em 1em;min-width:9em}
.card .v{font-size:1.35em;font-weight:600}.card .l{color:#57606a;font-size:.82em}
pre{background:#f6f8fa;border:1px solid #d0d7de;border-radius:6px;padding:.8em;overflow:auto;
font-size:.85em}
"""

E = html.escape

#: Column headers of the metrics table: ``uwfuse run`` keys the baselines ``sonar_only`` /
#: ``camera_only`` in metrics.json, a report recomputed from the run folder ``sonar`` / ``camera``.
RUN_LABELS = {
    "sonar": "sonar only",
    "camera": "camera only",
    "sonar_only": "sonar only",
    "camera_only": "camera only",
}


def _fmt(v, digits: int = 4) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return f"{v:,}"
    if isinstance(v, float):
        if v != v:
            return "–"
        if v == 0:
            return "0"
        if abs(v) >= 1e5 or abs(v) < 1e-3:
            return f"{v:.{digits - 1}e}"
        return f"{v:.{digits}g}"
    return E(str(v))


def _get(d, *path):
    for k in path:
        if isinstance(d, dict):
            d = d.get(k)
        elif isinstance(d, list) and isinstance(k, int) and -len(d) <= k < len(d):
            d = d[k]
        else:
            return None
    return d


def _img(path: Path, name: str) -> str:
    b64 = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return (
        f'<figure id="fig-{name}"><img alt="{E(name)}" src="data:image/png;base64,{b64}">'
        f"<figcaption>{E(CAPTIONS.get(name, name))}</figcaption></figure>"
    )


def _kv_table(d: dict) -> str:
    rows = []
    for k, v in d.items():
        if isinstance(v, dict):
            cell = _kv_table(v) if v else "–"
        elif isinstance(v, list):
            if v and all(isinstance(x, dict) for x in v):
                cell = "".join(_kv_table(x) for x in v)
            else:
                cell = E(", ".join(str(x) for x in v)) if v else "–"
        else:
            cell = _fmt(v)
        rows.append(f'<tr><th class="k">{E(str(k))}</th><td class="k">{cell}</td></tr>')
    return "<table>" + "".join(rows) + "</table>"


def _metric_rows(m: dict) -> tuple[list[str], list[tuple[str, list, bool]]]:
    """The run names and the table rows (label, value per run, lower-is-better)."""
    names = list(_get(m, "trajectories") or {})
    s = _get(m, "settings") or {}
    spec: list[tuple[str, tuple, bool]] = [
        ("nodes", ("n_nodes",), False),
        ("path length [m]", ("path_length_m",), False),
        ("final position σ [m]", ("final_position_sd_m",), True),
    ]
    if m.get("ground_truth"):
        ev = ("evaluation",)
        spec += [
            ("ATE RMSE, SE(3)-aligned [m]", ev + ("ate", "aligned", "translation_m", "rmse"), True),
            ("ATE RMSE, unaligned [m]", ev + ("ate", "unaligned", "translation_m", "rmse"), True),
            ("ATE mean, unaligned [m]", ev + ("ate", "unaligned", "translation_m", "mean"), True),
            ("ATE median, unaligned [m]", ev + ("ate", "unaligned", "translation_m", "median"),
             True),
            ("ATE max, unaligned [m]", ev + ("ate", "unaligned", "translation_m", "max"), True),
            ("ATE rotation RMSE, unaligned [deg]",
             ev + ("ate", "unaligned", "rotation_deg", "rmse"), True),
        ]  # fmt: skip
        for k, d in enumerate(s.get("rpe_distances_m") or []):
            spec += [
                (f"RPE translation RMSE, {d:g} m [m]",
                 ev + ("rpe", "distance", k, "translation_m", "rmse"), True),
                (f"RPE rotation RMSE, {d:g} m [deg]",
                 ev + ("rpe", "distance", k, "rotation_deg", "rmse"), True),
                (f"drift over {d:g} m [% of distance]", ev + ("rpe", "distance", k, "drift_pct"),
                 True),
            ]  # fmt: skip
        for k, d in enumerate(s.get("rpe_times_s") or []):
            spec.append(
                (f"RPE translation RMSE, {d:g} s [m]",
                 ev + ("rpe", "time", k, "translation_m", "rmse"), True)
            )  # fmt: skip
        spec += [
            ("final position error [m]", ev + ("drift", "final_error_m"), True),
            ("final drift [% of distance]", ev + ("drift", "final_pct"), True),
            ("position ANEES (ideal 3)", ev + ("consistency", "position", "anees"), False),
            ("pose ANEES (ideal 6)", ev + ("consistency", "pose", "anees"), False),
            ("inside 3σ ellipsoid, position [%] (ideal 99.73)",
             ev + ("consistency", "position", "inside_3sigma_share"), False),
        ]  # fmt: skip
    rows = []
    for label, path, lower in spec:
        vals = [_get(m, "trajectories", n, *path) for n in names]
        if "inside" in label:
            vals = [None if v is None else 100.0 * v for v in vals]
        rows.append((label, vals, lower))
    return names, rows


def metrics_table(m: dict) -> str:
    """The side-by-side metrics table (fused | sonar only | camera only)."""
    names, rows = _metric_rows(m)
    head = "".join(f"<th>{E(RUN_LABELS.get(n, n))}</th>" for n in names)
    out = [f'<table class="metrics"><tr><th class="k">metric</th>{head}</tr>']
    for label, vals, lower in rows:
        nums = [v for v in vals if isinstance(v, int | float) and v == v]
        best = min(nums) if (lower and len(nums) > 1) else None
        if best is not None and nums.count(best) > 1:  # a tie has no winner
            best = None
        cells = "".join(
            f'<td class="best">{_fmt(v)}</td>' if best is not None and v == best else
            f"<td>{_fmt(v)}</td>"
            for v in vals
        )  # fmt: skip
        out.append(f'<tr><td class="k">{E(label)}</td>{cells}</tr>')
    out.append("</table>")
    return "".join(out)


def _sensor_table(data: RunData) -> str:
    from uwfuse.evaluate.sensors import stream_summary

    thr = data.inlier_threshold
    cols = {}
    for name, e in (("sonar", data.sonar), ("camera", data.camera)):
        if e is not None:
            cols[name] = stream_summary(e.t0, e.t1, e.inliers, thr)
    if not cols:
        return "<p>No estimates in the run folder: no per-sensor summary.</p>"
    spec = (
        ("frames", "frames (pings / images)"),
        ("pairs", "frame pairs"),
        ("rate_hz", "rate [Hz]"),
        ("duration_s", "duration [s]"),
        ("max_interval_s", "longest interval [s]"),
        ("gaps", "gaps (interval > 1.5× median)"),
        ("failed_pairs", "failed pairs (0 inliers)"),
        ("weak_pairs", f"pairs below {thr} inliers"),
        ("median_inliers", "median inliers"),
        ("outage_windows", "outage windows"),
        ("outage_total_s", "time in outages [s]"),
        ("longest_outage_s", "longest outage [s]"),
    )
    head = "".join(f"<th>{E(n)}</th>" for n in cols)
    rows = "".join(
        f'<tr><td class="k">{E(lab)}</td>'
        + "".join(f"<td>{_fmt(c.get(k))}</td>" for c in cols.values())
        + "</tr>"
        for k, lab in spec
    )
    return f'<table><tr><th class="k">sensor</th>{head}</tr>{rows}</table>'


def _cards(data: RunData, m: dict) -> str:
    f = data.fused
    items = [
        (_fmt(len(f)), "fused nodes"),
        (_fmt(float(f.t[-1] - f.t[0]) if len(f) else 0.0) + " s", "duration"),
        (_fmt(_get(m, "trajectories", "fused", "path_length_m")) + " m", "path length"),
        (_fmt(_get(m, "trajectories", "fused", "final_position_sd_m")) + " m", "final σ (fused)"),
    ]
    ate = _get(
        m, "trajectories", "fused", "evaluation", "ate", "unaligned", "translation_m", "rmse"
    )
    if ate is not None:
        items.append((_fmt(ate) + " m", "ATE RMSE (fused, unaligned)"))
    d = _get(m, "trajectories", "fused", "evaluation", "drift", "final_pct")
    if d is not None:
        items.append((_fmt(d, 3) + " %", "final drift (fused)"))
    return '<div class="cards">' + "".join(
        f'<div class="card"><div class="v">{v}</div><div class="l">{E(lab)}</div></div>'
        for v, lab in items
    ) + "</div>"  # fmt: skip


def _details(data: RunData) -> str:
    man = data.manifest
    if not man:
        return "<p>No manifest.json in the run folder: no run details.</p>"
    parts = []
    known = ("inputs", "timings", "stage_timings", "counts", "warnings")
    top = {k: v for k, v in man.items() if k not in known + ("config", "effective_config")}
    if top:
        parts.append("<h3>Run</h3>" + _kv_table(top))
    inputs = man.get("inputs")
    if inputs:
        parts.append("<h3>Inputs</h3>")
        if isinstance(inputs, list) and all(isinstance(x, dict) for x in inputs):
            keys = list(dict.fromkeys(k for x in inputs for k in x))
            parts.append(
                "<table><tr>" + "".join(f'<th class="k">{E(k)}</th>' for k in keys) + "</tr>"
                + "".join("<tr>" + "".join(f'<td class="k">{_fmt(x.get(k))}</td>' for k in keys)
                          + "</tr>" for x in inputs) + "</table>"
            )  # fmt: skip
        elif isinstance(inputs, dict):
            parts.append(_kv_table(inputs))
        else:
            parts.append(f"<p>{E(str(inputs))}</p>")
    timings = man.get("stage_timings", man.get("timings"))
    if isinstance(timings, dict) and timings:
        parts.append("<h3>Stage timings</h3>" + _kv_table(timings))
    counts = man.get("counts")
    if isinstance(counts, dict) and counts:
        parts.append("<h3>Counts</h3>" + _kv_table(counts))
    warnings = man.get("warnings")
    parts.append("<h3>Warnings</h3>")
    if warnings:
        parts.append("<ul>" + "".join(f"<li>{E(str(w))}</li>" for w in warnings) + "</ul>")
    else:
        parts.append("<p>None.</p>")
    return "".join(parts)


def _config_text(data: RunData) -> str:
    cfg = config_of(data.manifest)
    if not cfg:
        return "<p>No effective config recorded in manifest.json.</p>"
    try:
        import tomli_w

        text = tomli_w.dumps(cfg)
    except (ImportError, TypeError, ValueError):
        text = json.dumps(cfg, indent=2, default=str)
    return f"<pre>{E(text)}</pre>"


def render_html(data: RunData, metrics: dict, figures: dict[str, Path], notes: list[str]) -> str:
    """The report page as a string (figures read from ``figures`` and embedded)."""
    run_name = data.run_dir.resolve().name
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")

    def figs(*names: str) -> str:
        return "".join(_img(figures[n], n) for n in names if n in figures)

    body = [
        f"<h1>uwfuse report: {E(run_name)}</h1>",
        f'<p class="meta">Run folder <code>{E(str(data.run_dir))}</code> · generated {now} by '
        f"uwfuse {E(__version__)} · world frame NED (x north, y east, z down), body FRD</p>",
        "<nav>" + "".join(f'<a href="#{i}">{E(t)}</a>' for i, t in SECTIONS) + "</nav>",
    ]
    if notes:
        body.append(
            '<div class="notes"><h3>Notes: what this run folder lacks</h3><ul>'
            + "".join(f"<li>{E(n)}</li>" for n in notes)
            + "</ul></div>"
        )
    body.append('<section id="summary"><h2>Summary</h2>' + _cards(data, metrics))
    body.append(_sensor_table(data) + "</section>")
    body.append('<section id="trajectory"><h2>Trajectory</h2>' + figs("top_view", "depth"))
    body.append("</section>")
    unc = figs("std_dev") or "<p>No covariances in the run folder: no uncertainty figure.</p>"
    body.append(f'<section id="uncertainty"><h2>Uncertainty</h2>{unc}</section>')
    sens = figs("inliers", "disagreement") or "<p>No estimates: no sensor health figures.</p>"
    body.append(f'<section id="sensors"><h2>Sensor health</h2>{sens}</section>')
    acc = ['<section id="accuracy"><h2>Accuracy</h2>']
    if not metrics.get("ground_truth"):
        acc.append(
            "<p><strong>No ground truth for this run</strong>: error metrics (ATE, RPE, drift, "
            "NEES) and error figures are omitted. The table gives what needs no ground truth."
            "</p>"
        )
    acc.append(metrics_table(metrics))
    acc.append(
        '<p class="meta">ATE: absolute trajectory error, with SE(3) Umeyama alignment and without '
        "(start pose known). RPE: relative pose error over consecutive path segments of the "
        "given length (pairs from the ground truth). Drift: translation error per distance "
        "travelled. NEES: normalised estimation error squared; inside 3σ means position NEES ≤ "
        "χ²₃(0.9973) = 14.16. Bold: best of the runs. Same definitions as evo.</p>"
    )
    for n in metrics.get("notes") or []:
        acc.append(f'<p class="meta">{E(str(n))}</p>')
    acc.append(figs("errors") + "</section>")
    body.append("".join(acc))
    body.append(f'<section id="details"><h2>Run details</h2>{_details(data)}</section>')
    body.append(f'<section id="config"><h2>Configuration</h2>{_config_text(data)}</section>')
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>uwfuse report: {E(run_name)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n"
        "<main>\n" + "\n".join(body) + "\n</main>\n</body>\n</html>\n"
    )


def write_report(run_dir: str | Path, out: str | Path | None = None) -> Path:
    """Build ``report.html`` (default ``RUN_DIR/report.html``) and ``RUN_DIR/figures/*.png``
    from a run folder. Uses ``metrics.json`` if present, else computes the metrics (and says
    so). Raises :class:`~uwfuse.errors.InputError` if ``run_dir`` is not a run folder."""
    from uwfuse.evaluate.summary import evaluate_run
    from uwfuse.io.atomic import write_text
    from uwfuse.report.figures import make_figures

    data = load_run(run_dir)
    notes = list(data.notes)
    metrics = data.metrics
    if metrics is None:
        metrics = evaluate_run(data.fused, data.baselines, data.ground_truth)
        notes.append("metrics.json missing: metrics computed from the run folder for this report")
    figures = make_figures(data)
    path = Path(out) if out is not None else data.run_dir / "report.html"
    write_text(path, render_html(data, metrics, figures, notes))
    log.debug("report: %s (%d figures)", path, len(figures))
    return path
