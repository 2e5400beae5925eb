"""Issue 21's table: simulated dives through ``uwfuse run``, each run's final drift (% of the
true path, unaligned: the start pose is known) and final heading error (deg), and the issue's
checks on them. Shared by ``tests/test_nav_table.py`` and ``research/nav_table.py``."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import numpy as np

SCENARIOS = ("nominal", "turns", "dropouts", "dvl_outages")
#: the table's columns: the fused run, the INS baseline, the paper's pair and the single
#: sensors with depth and attitude, and without them
COLUMNS = (
    "fused",
    "ins",
    "sonar+camera+depth+attitude",
    "camera+depth+attitude",
    "sonar+depth+attitude",
    "sonar+camera",
    "camera",
    "sonar",
)
#: metrics.json names of the columns that differ from them
ALIASES = {"camera": ("camera", "camera_only"), "sonar": ("sonar", "sonar_only")}
#: the pair with depth and attitude, and the single sensors with them it must beat
PAIR_NAV = "sonar+camera+depth+attitude"
SINGLES_NAV = ("camera+depth+attitude", "sonar+depth+attitude")


def dive_name(scenario: str, seed: int, duration_s: float, size: str) -> str:
    """``nominal_s0_60s_320x240``."""
    return f"{scenario}_s{seed}_{int(duration_s)}s_{size}"


def simulated_dive(
    root: Path, scenario: str, seed: int, duration_s: float, size: str = "320x240",
    workers: int = 1,
) -> Path:  # fmt: skip
    """The dive folder ``root/dives/<name>`` (simulated unless it is there already)."""
    from uwfuse.sim.config import SimConfig
    from uwfuse.sim.mission import simulate

    dive = root / "dives" / dive_name(scenario, seed, duration_s, size)
    if not (dive / "scenario.json").exists():
        w, h = (int(x) for x in size.split("x"))
        cfg = SimConfig(duration_s=duration_s, seed=seed, scenario=scenario)
        cfg = cfg.replace(camera={"width": w, "height": h})
        simulate(cfg, dive, formats=("folder",), workers=workers)
    return dive


def row(tr, gt) -> dict:
    """One run against the ground truth, associated as ``run`` evaluates it: final drift (%
    of the path, unaligned), |yaw error| at the last node (deg), max |z error| (m) and max
    world-z σ (m, None without covariances)."""
    from uwfuse.evaluate.metrics import drift
    from uwfuse.evaluate.summary import associate_for_evaluation

    e, g, _ = associate_for_evaluation(tr, gt)
    d = np.degrees(e.orientations_rpy[-1, 2] - g.orientations_rpy[-1, 2])
    P = e.position_cov_world
    return {
        "drift_pct": drift(e, g)["final_pct"],
        "heading_deg": float(abs((d + 180.0) % 360.0 - 180.0)),
        "dz_max_m": float(np.abs(e.positions_xyz[:, 2] - g.positions_xyz[:, 2]).max()),
        "sz_max_m": None if P is None else float(np.sqrt(P[:, 2, 2].max())),
    }


def run_dive(
    dive: Path, run: Path, workers: int = 1, config: Path | None = None, keep: bool = False
) -> dict:
    """``uwfuse run`` on ``dive`` into ``run`` (reused with ``keep`` where it has its
    metrics.json): ``{"rows": {run name: row}, "seconds": wall time}``."""
    from uwfuse.io.trajectory import cov_path_for, read_trajectory
    from uwfuse.pipeline import run_mission

    t = time.perf_counter()
    if not (keep and (run / "metrics.json").is_file()):
        if run.exists():
            shutil.rmtree(run)
        run_mission(dive, run, config_path=config, workers=workers)
    m = json.loads((run / "metrics.json").read_text())
    gt = read_trajectory(dive / "ground_truth.csv")
    rows = {}
    for name in m["trajectories"]:
        base = run if name == "fused" else run / "baselines" / name.removesuffix("_only")
        csv = base / "trajectory.csv"
        rows[name] = row(read_trajectory(csv, cov_path_for(csv)), gt)
    return {"rows": rows, "seconds": time.perf_counter() - t}


def cell(rows: dict, column: str) -> dict | None:
    """The row of ``column`` among a dive's ``rows`` (None where the run has none)."""
    return next((rows[k] for k in ALIASES.get(column, (column,)) if k in rows), None)


def markdown(table: dict) -> str:
    """Drift % (heading error °) per dive and run, and the fused run's max |dz|."""
    head = "| dive | " + " | ".join(COLUMNS) + " | fused max dz |"
    out = [head, "|" + " --- |" * (len(COLUMNS) + 2)]
    for dive, r in table.items():
        cells = []
        for c in COLUMNS:
            x = cell(r["rows"], c)
            cells.append("" if x is None else f"{x['drift_pct']:.3f} ({x['heading_deg']:.2f}°)")
        dz = r["rows"]["fused"]["dz_max_m"]
        out.append(f"| {dive} | " + " | ".join(cells) + f" | {dz:.3f} m |")
    return "\n".join(out)


def fused_over_ins(table: dict) -> dict[str, float]:
    """{dive: fused drift / INS drift} for the dives with an INS baseline."""
    out = {}
    for name, r in table.items():
        ins = cell(r["rows"], "ins")
        if ins is not None and ins["drift_pct"] > 0:
            out[name] = r["rows"]["fused"]["drift_pct"] / ins["drift_pct"]
    return out


def pair_below_singles(table: dict) -> dict[str, bool]:
    """{dive: the pair with depth and attitude drifts less than each single sensor with them}
    for the dives that have all three."""
    out = {}
    for name, r in table.items():
        pair = cell(r["rows"], PAIR_NAV)
        singles = [cell(r["rows"], c) for c in SINGLES_NAV]
        if pair is not None and all(s is not None for s in singles):
            out[name] = all(pair["drift_pct"] < s["drift_pct"] for s in singles if s)
    return out


def checks(table: dict) -> str:
    """The issue's checks, a line per dive."""
    lines = ["check                                   dive                         value"]
    for name, ratio in fused_over_ins(table).items():
        lines.append(f"fused / ins drift                       {name:28s} {ratio:6.2f}")
    for name, ok in pair_below_singles(table).items():
        pair = cell(table[name]["rows"], PAIR_NAV)
        assert pair is not None
        lines.append(
            f"pair+depth,attitude below the singles   {name:28s} {ok!s:6s}"
            f" ({pair['drift_pct']:.3f} %)"
        )
    return "\n".join(lines)
