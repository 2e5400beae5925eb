"""Issue 21's table: rendered simulated dives through ``uwfuse run``, every run's final drift
(% of the true path) and final heading error (deg), fused with every sensor against the INS
baseline and the camera/sonar runs with depth and attitude (research, not a test).

    PYTHONPATH=. python research/nav_table.py [--duration 60] [--seeds 0 1 2]
        [--scenarios nominal turns dropouts dvl_outages] [--size 320x240]
        [--out /tmp/nav_table] [--workers 2] [--config extra.toml]

Dives are kept in ``--out`` and reused; runs are redone unless ``--keep-runs``; ``--refuse``
re-fuses a finished run's estimates in this process (after a change to ``fuse`` only). Prints one
block per dive and a summary of the issue's checks, and writes ``table.json`` in ``--out``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np

from uwfuse.io.trajectory import cov_path_for, read_trajectory
from uwfuse.pipeline import run_mission
from uwfuse.sim.config import SimConfig
from uwfuse.sim.mission import simulate

SCENARIOS = ("nominal", "turns", "dropouts", "dvl_outages")
PRIOR_KEYS = ("x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg")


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


def run_dive(dive: Path, run: Path, workers: int, config: Path | None, keep: bool) -> dict:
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


def refuse_dive(dive: Path, run: Path) -> dict:
    """The run's rows re-fused in this process from its ``estimates/`` (every set ``run``
    fuses, start pose known, and the INS baseline): after a change to ``fuse`` only."""
    from uwfuse.evaluate.ins_baseline import ins_trajectory
    from uwfuse.fuse import fuse_estimates
    from uwfuse.fuse.config import FuseConfig
    from uwfuse.fuse.pipeline import read_estimates_dir, read_navigation
    from uwfuse.pipeline import run_sets, with_start_pose

    t = time.perf_counter()
    every = ("sonar", "camera", "depth", "attitude", "dvl", "ins")
    sonar, camera = read_estimates_dir(run / "estimates", every)
    nav = read_navigation(run / "estimates", every)
    gt = read_trajectory(dive / "ground_truth.csv")
    used = json.loads((run / "manifest.json").read_text())["config"]["fuse"]
    cfg = FuseConfig(camera_lever_arm_m=tuple(used["camera_lever_arm_m"]))  # the mount's
    cfg = with_start_pose(cfg, tuple(used["prior"][k] for k in PRIOR_KEYS))
    trajs = {}
    for name, sensors in run_sets(("sonar", "camera", *nav.sensors())).items():
        trajs[name] = fuse_estimates(sonar, camera, cfg, sensors=sensors, nav=nav).trajectory
    if nav.ins is not None:
        trajs["ins"] = ins_trajectory(nav.ins, trajs["fused"].t_ns)
    rows = {name: row(tr, gt) for name, tr in trajs.items()}
    return {"rows": rows, "seconds": time.perf_counter() - t}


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


def markdown(table: dict) -> str:
    """Drift % (heading error °) per dive and run, the fused run's max |dz|."""
    names = {"camera": ("camera", "camera_only"), "sonar": ("sonar", "sonar_only")}
    head = "| dive | " + " | ".join(COLUMNS) + " | fused max dz |"
    out = [head, "|" + " --- |" * (len(COLUMNS) + 2)]
    for dive, r in table.items():
        cells = []
        for c in COLUMNS:
            row = next((r["rows"][k] for k in names.get(c, (c,)) if k in r["rows"]), None)
            txt = "" if row is None else f"{row['drift_pct']:.3f} ({row['heading_deg']:.2f}°)"
            cells.append(txt)
        dz = r["rows"]["fused"].get("dz_max_m")
        out.append(f"| {dive} | " + " | ".join(cells) + f" | {dz:.3f} m |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--out", type=Path, default=Path("/tmp/nav_table"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--config", type=Path, default=None)
    ap.add_argument("--tag", default="", help="name of this configuration's runs")
    ap.add_argument("--keep-runs", action="store_true", help="reuse finished runs")
    ap.add_argument("--refuse", action="store_true", help="re-fuse finished runs' estimates")
    a = ap.parse_args()
    w, h = (int(x) for x in a.size.split("x"))
    table = {}
    for scen in a.scenarios:
        for seed in a.seeds:
            name = f"{scen}_s{seed}_{int(a.duration)}s_{a.size}"
            dive = a.out / "dives" / name
            if not (dive / "scenario.json").exists():
                cfg = SimConfig(duration_s=a.duration, seed=seed, scenario=scen).replace(
                    camera={"width": w, "height": h}
                )
                simulate(cfg, dive, formats=("folder",), workers=a.workers)
            run = a.out / "runs" / (name + a.tag)
            if a.refuse and (run / "estimates").is_dir():
                r = refuse_dive(dive, run)
            else:
                r = run_dive(dive, run, a.workers, a.config, a.keep_runs)
            table[name] = r
            print(f"\n{name} ({r['seconds']:.0f} s)")
            for k, v in r["rows"].items():
                sz = "" if v.get("sz_max_m") is None else f"{v['sz_max_m']:9.4f}"
                print(
                    f"  {k:30s} {v['drift_pct']:8.3f} %  {v['heading_deg']:7.3f}°"
                    f"  |dz| {v.get('dz_max_m', float('nan')):7.4f} m  σz {sz}"
                )
    kind = "_refused" if a.refuse else ""
    (a.out / f"table{a.tag}{kind}.json").write_text(json.dumps(table, indent=1))
    print("\n" + markdown(table))
    print("\ncheck                                        dive        value")
    for name, r in table.items():
        rows = r["rows"]
        f, ins = rows["fused"]["drift_pct"], rows.get("ins", {}).get("drift_pct")
        if ins:
            print(f"fused / ins                                  {name:24s} {f / ins:6.2f}")
        pair = rows.get("sonar+camera+depth+attitude")
        if pair:
            singles = ("camera+depth+attitude", "sonar+depth+attitude")
            others = [rows[k]["drift_pct"] for k in singles if k in rows]
            ok = all(pair["drift_pct"] < o for o in others)
            print(f"pair+depth,att {pair['drift_pct']:.3f} % below single+depth,att: {ok}   {name}")


if __name__ == "__main__":
    main()
