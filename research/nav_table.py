"""Issue 21's table: rendered simulated dives through ``uwfuse run``, every run's final drift
(% of the true path) and final heading error (deg), fused with every sensor against the INS
baseline and the camera/sonar runs with depth and attitude: the CLI of the table
``tests/test_nav_table.py`` asserts, with a tag, a config overlay and re-fusing.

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
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.helpers.nav_table import (  # noqa: E402
    SCENARIOS,
    checks,
    dive_name,
    markdown,
    row,
    run_dive,
    simulated_dive,
)


def refuse_dive(dive: Path, run: Path) -> dict:
    """The run's rows re-fused in this process from its ``estimates/`` (every set ``run``
    fuses, start pose known, and the INS baseline): after a change to ``fuse`` only."""
    from uwfuse.evaluate.ins_baseline import ins_trajectory
    from uwfuse.fuse import fuse_estimates
    from uwfuse.fuse.pipeline import read_estimates_dir, read_navigation
    from uwfuse.io.trajectory import read_trajectory
    from uwfuse.pipeline import fuse_config_of_run, run_sets

    t = time.perf_counter()
    every = ("sonar", "camera", "depth", "attitude", "dvl", "ins")
    sonar, camera = read_estimates_dir(run / "estimates", every)
    nav = read_navigation(run / "estimates", every)
    gt = read_trajectory(dive / "ground_truth.csv")
    cfg = fuse_config_of_run(run)  # the run's mount and start pose
    trajs = {}
    for name, sensors in run_sets(("sonar", "camera", *nav.sensors())).items():
        trajs[name] = fuse_estimates(sonar, camera, cfg, sensors=sensors, nav=nav).trajectory
    if nav.ins is not None:
        trajs["ins"] = ins_trajectory(nav.ins, trajs["fused"].t_ns)
    rows = {name: row(tr, gt) for name, tr in trajs.items()}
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
    ap.add_argument("--keep-runs", action="store_true", help="reuse finished runs")
    ap.add_argument("--refuse", action="store_true", help="re-fuse finished runs' estimates")
    a = ap.parse_args()
    table = {}
    for scen in a.scenarios:
        for seed in a.seeds:
            name = dive_name(scen, seed, a.duration, a.size)
            dive = simulated_dive(a.out, scen, seed, a.duration, a.size, a.workers)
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
    print("\n" + checks(table))


if __name__ == "__main__":
    main()
