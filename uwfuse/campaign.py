"""``uwfuse run DIVE… -o CAMPAIGN_DIR``: many dives, one run folder each.

:func:`run_campaign` runs :func:`uwfuse.pipeline.run_mission` for every dive on one executor
(:mod:`uwfuse.cluster`), several dives at a time so the workers stay busy between a dive's
windows, and returns a :class:`CampaignResult`; :func:`write_campaign` writes
``CAMPAIGN_DIR/campaign.csv`` (one row a dive) and ``index.html`` (links to the reports).
Layout::

    CAMPAIGN_DIR/
      <dive name>/          a run folder (see uwfuse.pipeline), one per dive
      campaign.csv          name, input, duration, sensors, ATE/drift, final σ, warnings, status
      index.html

A dive's name is its input's path relative to the inputs' common parent, ``/`` → ``__``, a
file's suffix dropped (``a/mission.mcap`` → ``a__mission``). A dive that fails is recorded
with its error and the others go on. Re-running resumes: a dive whose run folder is complete
(``manifest.json`` and ``report.html``) is kept, an unfinished one resumes from its estimate
checkpoints.
"""

from __future__ import annotations

import csv
import html
import io
import json
import logging
import os
from collections.abc import Callable
from concurrent.futures import Executor, ThreadPoolExecutor
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from uwfuse.io.atomic import write_text

log = logging.getLogger("uwfuse.campaign")

CAMPAIGN_FILE = "campaign.csv"
INDEX_FILE = "index.html"


@dataclass(frozen=True)
class DiveResult:
    """One dive of a campaign (a row of campaign.csv); metrics None where there are none."""

    name: str
    input: str
    status: str  # "ok" | "failed"
    duration_s: float | None = None
    sensors: str = ""  # the fused run's sensors, "+"-joined
    ate_rmse_m: float | None = None  # fused, unaligned (start pose known)
    drift_pct: float | None = None  # fused, final position error / true path length
    final_sd_m: float | None = None  # fused, final position σ
    warnings: int | None = None  # input faults counted (all kinds)
    kept: bool = False  # found complete from an earlier run, not run again
    error: str = ""


@dataclass(frozen=True)
class CampaignResult:
    dives: list[DiveResult]

    @property
    def failed(self) -> list[DiveResult]:
        return [d for d in self.dives if d.status != "ok"]


def dive_names(inputs: list[Path]) -> list[str]:
    """Run folder names of the inputs (module doc); a repeated name gets ``-2``, ``-3``…"""
    paths = [Path(os.path.abspath(p)) for p in inputs]
    parent = Path(os.path.commonpath([p.parent for p in paths]))
    names: list[str] = []
    for p in paths:
        rel = p.relative_to(parent)
        if not p.is_dir():
            rel = rel.with_suffix("")
        base = "__".join(rel.parts) or p.name
        name, k = base, 1
        while name in names:
            k += 1
            name = f"{base}-{k}"
        names.append(name)
    return names


def is_complete(run_dir: Path) -> bool:
    """A finished run folder: ``manifest.json`` of ``uwfuse run`` and ``report.html``."""
    try:
        m = json.loads((run_dir / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return m.get("tool") == "uwfuse run" and (run_dir / "report.html").is_file()


def dive_row(name: str, input_path: Path, run_dir: Path, kept: bool = False) -> DiveResult:
    """A finished dive's row, from its ``manifest.json`` and ``metrics.json``."""
    m = json.loads((run_dir / "manifest.json").read_text(encoding="utf-8"))
    metrics = json.loads((run_dir / "metrics.json").read_text(encoding="utf-8"))
    fused = (metrics.get("trajectories") or {}).get("fused") or {}
    ev = fused.get("evaluation") or {}
    ate = (((ev.get("ate") or {}).get("unaligned") or {}).get("translation_m") or {}).get("rmse")
    return DiveResult(
        name=name,
        input=str(input_path),
        status="ok",
        duration_s=fused.get("duration_s"),
        sensors="+".join(((m.get("fuse") or {}).get("fused") or {}).get("sensors") or []),
        ate_rmse_m=ate,
        drift_pct=(ev.get("drift") or {}).get("final_pct"),
        final_sd_m=fused.get("final_position_sd_m"),
        warnings=sum(int(w.get("count", 0)) for w in (m.get("warnings") or {}).values()),
        kept=kept,
    )


def run_campaign(
    inputs: list[str | Path],
    out_dir: str | Path,
    pool: Executor | None,
    slots: int = 1,
    config_path: str | Path | None = None,
    camera_topic: str | None = None,
    sonar_topic: str | None = None,
    run: Callable[..., Any] | None = None,
    keep_complete: bool = True,
) -> CampaignResult:
    """Every dive of ``inputs`` into ``out_dir/<name>`` on ``pool`` (None: each dive on this
    process alone), ``slots`` dives at a time (:attr:`~uwfuse.cluster.Backend.slots`; dives
    wait on their jobs most of the time). Complete run folders are kept; the others are run, with
    their estimate checkpoints resumed (``keep_complete`` False: every dive is run again).
    ``run``: the per-dive function (default :func:`uwfuse.pipeline.run_mission`). Dives come
    back in input order."""
    if run is None:
        from uwfuse.pipeline import run_mission as run
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [Path(p) for p in inputs]
    names = dive_names(paths)

    def one(name: str, path: Path) -> DiveResult:
        run_dir = out / name
        if keep_complete and is_complete(run_dir):
            log.info("campaign: %s: complete, kept", name)
            return dive_row(name, path, run_dir, kept=True)
        try:
            run(path, run_dir, config_path=config_path, overwrite=True, resume=True,
                camera_topic=camera_topic, sonar_topic=sonar_topic, pool=pool)  # fmt: skip
            row = dive_row(name, path, run_dir)
        except Exception as e:  # noqa: BLE001 - a failed dive is a row; the others go on
            log.error("campaign: %s failed: %s", name, e)
            error = " ".join(f"{type(e).__name__}: {e}".split())  # one line
            return DiveResult(name, str(path), "failed", error=error)
        log.info("campaign: %s done", name)
        return row

    with ThreadPoolExecutor(max(1, min(slots, len(paths)))) as threads:
        rows = list(threads.map(one, names, paths))
    return CampaignResult(rows)


def campaign_csv(result: CampaignResult) -> str:
    """campaign.csv's text: a header of :class:`DiveResult`'s fields, one row a dive
    (numbers with 6 significant digits, empty where None)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    cols = [f.name for f in fields(DiveResult)]
    w.writerow(cols)
    for d in result.dives:
        row = asdict(d)
        w.writerow(["" if row[c] is None else _fmt(row[c]) for c in cols])
    return buf.getvalue()


def _fmt(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def index_html(result: CampaignResult) -> str:
    """index.html: a table of the dives, each name linking to its report."""
    rows = []
    for d in result.dives:
        e = html.escape
        link = (
            f'<a href="{e(d.name)}/report.html">{e(d.name)}</a>' if d.status == "ok" else e(d.name)
        )
        cells = [link, e(d.status), *(_cell(v) for v in (d.duration_s, d.ate_rmse_m,
                 d.drift_pct, d.final_sd_m, d.warnings)), e(d.sensors), e(d.error)]  # fmt: skip
        rows.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    head = ("dive", "status", "duration (s)", "ATE RMSE (m)", "final drift (%)",
            "final σ (m)", "warnings", "sensors", "error")  # fmt: skip
    failed = len(result.failed)
    return (
        '<!DOCTYPE html>\n<html><head><meta charset="utf-8"><title>uwfuse campaign</title>'
        "<style>td,th{padding:2px 8px;text-align:left}</style></head><body>\n"
        f"<h1>Campaign: {len(result.dives)} dives, {failed} failed</h1>\n<table>\n<tr>"
        + "".join(f"<th>{h}</th>" for h in head)
        + "</tr>\n"
        + "\n".join(rows)
        + "\n</table>\n</body></html>\n"
    )


def _cell(v: Any) -> str:
    return "–" if v is None else _fmt(v)


def write_campaign(out_dir: str | Path, result: CampaignResult) -> None:
    """``out_dir/campaign.csv`` and ``out_dir/index.html`` (each written atomically)."""
    out = Path(out_dir)
    write_text(out / CAMPAIGN_FILE, campaign_csv(result))
    write_text(out / INDEX_FILE, index_html(result))
