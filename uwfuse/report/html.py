"""``report.html``: one self-contained page per run (figures as base64 PNG data URIs, inline
CSS, no scripts, no external resources), built from a run folder."""

from __future__ import annotations

import base64
import datetime as _dt
import html
import logging
from pathlib import Path

from uwfuse import __version__
from uwfuse.report.consistency import consistency_section
from uwfuse.report.rundir import RunData, load_run
from uwfuse.report.tables import (
    config_section,
    metrics_table,
    run_details,
    sensor_table,
    summary_cards,
)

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
    "depth": "Depth (z, NED, positive down) over time. A run whose sensors do not measure "
    "depth (the sonar alone: its depth is only the start pose's) is left out.",
    "std_dev": "Standard deviation per world position axis and per body rotation axis from the "
    "marginal covariances, log scale: fused vs sonar-only vs camera-only (the paper's Fig. 7/8 "
    "view). An axis a run's sensors do not observe (a position σ larger than both 10 m and the "
    "distance travelled, a rotation σ above 90°: the graph's unobserved variance, not a "
    "measurement; the sonar alone measures neither depth, roll nor pitch, and its world "
    "position follows that unknown attitude) is not plotted; the panel names the run instead. "
    "Fusion should stay below both single-sensor runs and not jump when one sensor drops out.",
    "inliers": "Inliers per frame pair for each sensor. Dashed: the robustness threshold; "
    "shaded: outage windows (runs of pairs below the threshold).",
    "disagreement": "Per-pair disagreement between each sensor's own estimate and the fused "
    "motion of the same interval (fused poses interpolated at the pair times). The camera "
    "gives only its lens's translation direction, so it is compared, as an angle, with the "
    "direction of the lens's fused motion (the body's motion with the camera lever arm's swing "
    "in turns, as fuse applies it).",
    "errors": "Top: position error against ground truth without alignment (the start pose is "
    "known) of the fused, sonar-only and camera-only runs. Bottom: the position NEES per node "
    "of each run whose position is observed, against χ²₃ (what a consistent 3-DOF error "
    "follows): shaded, its central 95 %; solid, its mean 3; nodes above the dashed line lie "
    "outside their 3σ ellipsoid. The nodes of one dive are correlated: the curve is one draw, "
    "not a test of the covariances (see the noise model's check below). The axis shows 0.01–1000; "
    "values outside it (NEES ≈ 0 at the prior's node) are off the axis.",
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
.card .v{font-size:1.35em;font-weight:600}.card .l{color:#57606a;font-size:.82em;max-width:14em}
.unobs{color:#9a3412;font-style:italic}
pre{background:#f6f8fa;border:1px solid #d0d7de;border-radius:6px;padding:.8em;overflow:auto;
font-size:.85em}
"""

E = html.escape


def _img(path: Path, name: str) -> str:
    b64 = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return (
        f'<figure id="fig-{name}"><img alt="{E(name)}" src="data:image/png;base64,{b64}">'
        f"<figcaption>{E(CAPTIONS.get(name, name))}</figcaption></figure>"
    )


def _unobserved(data: RunData) -> dict[str, list[str]]:
    """Unobserved axes per run, keyed as metrics.json keys runs (for an older metrics.json)."""
    from uwfuse.evaluate.observability import unobserved_axes

    runs = {"fused": data.fused} | data.baselines
    out = {k: unobserved_axes(v) for k, v in runs.items()}
    return out | {f"{k}_only": v for k, v in out.items() if k != "fused"}


def render_html(
    data: RunData,
    metrics: dict,
    figures: dict[str, Path],
    notes: list[str],
    shown_as: Path | None = None,
) -> str:
    """The report page as a string (figures read from ``figures`` and embedded); the run
    folder is named ``shown_as`` (default ``data.run_dir``)."""
    folder = data.run_dir if shown_as is None else shown_as
    run_name = folder.resolve().name
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")

    def figs(*names: str) -> str:
        return "".join(_img(figures[n], n) for n in names if n in figures)

    body = [
        f"<h1>uwfuse report: {E(run_name)}</h1>",
        f'<p class="meta">Run folder <code>{E(str(folder))}</code> · generated {now} by '
        f"uwfuse {E(__version__)} · world frame NED (x north, y east, z down), body FRD</p>",
        "<nav>" + "".join(f'<a href="#{i}">{E(t)}</a>' for i, t in SECTIONS) + "</nav>",
    ]
    if notes:
        body.append(
            '<div class="notes"><h3>Notes: what this run folder lacks</h3><ul>'
            + "".join(f"<li>{E(n)}</li>" for n in notes)
            + "</ul></div>"
        )
    body.append('<section id="summary"><h2>Summary</h2>' + summary_cards(data, metrics))
    body.append(sensor_table(data) + "</section>")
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
    acc.append(metrics_table(metrics, _unobserved(data)))
    acc.append(
        '<p class="meta">ATE: absolute trajectory error, with SE(3) Umeyama alignment and without '
        "(start pose known). RPE: relative pose error over consecutive path segments of the "
        "given length, pairs chosen on the ground truth's path (as evo_rpe with "
        "--pairs_from_reference; evo's default chooses them on the estimate's). Drift: "
        "translation error per distance travelled; final drift divides the last node's error by "
        "the true path length. NEES: normalised estimation error squared; inside 3σ means "
        "position NEES ≤ χ²₃(0.9973) = 14.16. <em>unobserved</em>: the run's sensors do not "
        "observe an axis the value needs (see the uncertainty figure), so its σ, NEES and share "
        "inside 3σ say nothing. Bold: best of the runs. ATE as evo_ape.</p>"
    )
    for n in metrics.get("notes") or []:
        acc.append(f'<p class="meta">{E(str(n))}</p>')
    acc.append(figs("errors"))
    acc.append(consistency_section(data) + "</section>")
    body.append("".join(acc))
    body.append(f'<section id="details"><h2>Run details</h2>{run_details(data)}</section>')
    body.append(f'<section id="config"><h2>Configuration</h2>{config_section(data)}</section>')
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>uwfuse report: {E(run_name)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n"
        "<main>\n" + "\n".join(body) + "\n</main>\n</body>\n</html>\n"
    )


def write_report(
    run_dir: str | Path, out: str | Path | None = None, shown_as: str | Path | None = None
) -> Path:
    """Build ``report.html`` (default ``RUN_DIR/report.html``) and ``RUN_DIR/figures/*.png``
    from a run folder. Uses ``metrics.json`` if present, else computes the metrics (and says
    so). ``shown_as``: the folder the page names (``run`` builds in a staging folder renamed
    after). Raises :class:`~uwfuse.errors.InputError` if ``run_dir`` is not a run folder."""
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
    named = None if shown_as is None else Path(shown_as)
    write_text(path, render_html(data, metrics, figures, notes, named))
    log.debug("report: %s (%d figures)", path, len(figures))
    return path
