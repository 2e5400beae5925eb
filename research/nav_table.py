"""Issue 21's table: rendered simulated dives through ``uwfuse run``, every run's final drift
(% of the true path) and final heading error (deg), fused with every sensor against the INS
baseline and the camera/sonar runs with depth and attitude (research, not a test).

    PYTHONPATH=. python research/nav_table.py [--duration 60] [--seeds 0 1 2]
        [--scenarios nominal turns dropouts dvl_outages] [--size 320x240]
        [--out /tmp/nav_table] [--workers 2] [--config extra.toml]

Dives are kept in ``--out`` and reused; runs are redone unless ``--keep-runs``. Prints one
block per dive and a summary of the issue's checks, and writes ``table.json`` in ``--out``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np

from uwfuse.io.trajectory import read_trajectory
from uwfuse.pipeline import run_mission
from uwfuse.sim.config import SimConfig
from uwfuse.sim.mission import simulate

SCENARIOS = ("nominal", "turns", "dropouts", "dvl_outages")


def heading_error_deg(traj_csv: Path, gt_csv: Path) -> float:
    """|yaw error| at the trajectory's last node against the ground truth there, deg."""
    tr, gt = read_trajectory(traj_csv), read_trajectory(gt_csv)
    i = int(np.clip(np.searchsorted(gt.t_ns, tr.t_ns[-1]), 0, len(gt.t_ns) - 1))
    d = np.degrees(tr.rpy_rad[-1, 2] - gt.rpy_rad[i, 2])
    return float(abs((d + 180.0) % 360.0 - 180.0))


def run_dive(dive: Path, run: Path, workers: int, config: Path | None) -> dict:
    if run.exists():
        shutil.rmtree(run)
    t = time.perf_counter()
    run_mission(dive, run, config_path=config, workers=workers)
    m = json.loads((run / "metrics.json").read_text())
    rows = {}
    for name, v in m["trajectories"].items():
        base = run if name == "fused" else run / "baselines" / name
        csv = base / "trajectory.csv"
        rows[name] = {
            "drift_pct": v["evaluation"]["drift"]["final_pct"],
            "heading_deg": heading_error_deg(csv, dive / "ground_truth.csv"),
            "depth_rmse_m": v["evaluation"].get("depth_rmse_m"),
        }
    return {"rows": rows, "seconds": time.perf_counter() - t}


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
            r = run_dive(dive, a.out / "runs" / (name + a.tag), a.workers, a.config)
            table[name] = r
            print(f"\n{name} ({r['seconds']:.0f} s)")
            for k, v in r["rows"].items():
                print(f"  {k:38s} {v['drift_pct']:8.3f} %  {v['heading_deg']:7.3f}°")
    (a.out / f"table{a.tag}.json").write_text(json.dumps(table, indent=1))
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
