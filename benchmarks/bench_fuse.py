"""Benchmark of ``uwfuse fuse`` at mission scale (issue 2).

For N camera nodes (default 10k, 50k, 200k; 200k ≈ a 2-hour dive at 30 fps) this writes a
synthetic noisy mission's estimate CSVs (sonar pinging at 67 ms–1 s, unsynchronised), then
measures in the same run:

- ``uwfuse fuse`` as a subprocess: wall seconds (reading, graph, LM, marginals of every node,
  writing) and its peak RSS;
- the baseline: the hand-written GTSAM script a user would otherwise run — a subprocess that
  imports GTSAM, reads the same CSVs, builds the same factor graph and solves it with a bare
  ``LevenbergMarquardtOptimizer`` (GTSAM's default parameters), without marginals and
  without writing anything. Its wall time is the baseline; its LM ``optimize()`` time alone
  is printed too.

It prints the ratio fuse wall / baseline wall per N. Targets: ratio ≤ 1.5, peak RSS ≤ 4 GiB at 200k,
cost linear in N. ``--nav``: the mission also has the vehicle's depth, roll/pitch, DVL (with
an outage of 60 s in every 300 s) and INS solution (:func:`~uwfuse.fuse.synthetic.
survey_navigation`), and both fuse every factor (issue 21). Usage: ``python
benchmarks/bench_fuse.py [--nav] [N ...]``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

BASELINE = r"""
import json, sys, time, threading
from functools import partial
import gtsam
from uwfuse.fuse.config import FuseConfig
from uwfuse.fuse.graph import build_graph
from uwfuse.fuse.measurements import compute_measurements
from uwfuse.fuse.nav_factors import dvl_displacement_xy, sonar_scaled_outside_lock
from uwfuse.fuse.pipeline import read_estimates_dir, read_navigation
cfg = FuseConfig()
sonar, camera = read_estimates_dir(sys.argv[1], cfg.sensors)
nav = read_navigation(sys.argv[1], cfg.sensors)
use = ("sonar", "camera", *nav.sensors())
out = {}
def solve():
    global sonar
    t0 = time.perf_counter()
    velocity = None
    if nav.dvl is not None:
        sonar = sonar_scaled_outside_lock(sonar, nav, cfg)
        velocity = partial(dvl_displacement_xy, nav=nav, cfg=cfg)
    meas = compute_measurements(sonar, camera, cfg, ("sonar", "camera"), velocity)
    built = build_graph(meas, cfg, use, nav)
    t1 = time.perf_counter()
    opt = gtsam.LevenbergMarquardtOptimizer(built.graph, built.initial,
                                            gtsam.LevenbergMarquardtParams())
    opt.optimize()
    t2 = time.perf_counter()
    out.update(build=t1 - t0, lm=t2 - t1, iterations=opt.iterations())
# GTSAM's recursion needs a large stack at this length, bare script or not
threading.stack_size(1024 * 1024 * 1024)
th = threading.Thread(target=solve); th.start(); th.join()
print(json.dumps(out))
"""


def run_with_rss(cmd: list[str]) -> tuple[float, float, str, str]:
    """Run ``cmd`` and read its own peak RSS from wait4 (MiB)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t0 = time.perf_counter()
    with tempfile.TemporaryFile() as fo, tempfile.TemporaryFile() as fe:
        p = subprocess.Popen(cmd, stdout=fo, stderr=fe, env=env)
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        fo.seek(0)
        fe.seek(0)
        out, err = fo.read().decode(), fe.read().decode()
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{cmd} failed: {err[-2000:]}")
    return wall, ru.ru_maxrss / 1024.0, out, err


def main(ns: list[int], nav: bool = False) -> None:
    from uwfuse.fuse.synthetic import survey_mission, survey_navigation
    from uwfuse.io.estimates import write_camera_estimates, write_sonar_estimates
    from uwfuse.io.nav_inputs import write_nav_dir

    rows = []
    head = ("N", "fuse s", "RSS MiB", "base s", "base MiB", "LM s", "build s", "LM it", "ratio")
    print("".join(f"{h:>10}" for h in head) + f"{'fuse s/10k':>12}")
    for n in ns:
        with tempfile.TemporaryDirectory() as d:
            d = Path(d)
            sonar, camera = survey_mission(n, seed=0)
            write_sonar_estimates(d / "est" / "sonar_estimates.csv", sonar)
            write_camera_estimates(d / "est" / "camera_estimates.csv", camera)
            if nav:
                write_nav_dir(d / "est", survey_navigation(n, seed=0))
            fuse_cmd = [sys.executable, "-m", "uwfuse", "-v", "fuse", str(d / "est"),
                        "-o", str(d / "trajectory.csv")]  # fmt: skip
            wall, rss, _, err = run_with_rss(fuse_cmd)
            base_wall, base_rss, out, _ = run_with_rss(
                [sys.executable, "-c", BASELINE, str(d / "est")]
            )
            base = json.loads(out.strip().splitlines()[-1])
        row = dict(n=n, fuse_s=wall, rss_mib=rss, baseline_s=base_wall, baseline_rss_mib=base_rss,
                   lm_s=base["lm"], build_s=base["build"], lm_iterations=base["iterations"],
                   ratio=wall / base_wall)  # fmt: skip
        rows.append(row)
        vals = (n, wall, rss, base_wall, base_rss, base["lm"], base["build"],
                base["iterations"], row["ratio"])  # fmt: skip
        print("".join(f"{v:>10}" if isinstance(v, int) else f"{v:>10.2f}" for v in vals)
              + f"{wall / n * 1e4:>12.3f}", flush=True)  # fmt: skip
        for line in err.strip().splitlines():
            print(f"          {line}")
    print(json.dumps(rows))


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--nav"]
    main([int(a) for a in args] or [10_000, 50_000, 200_000], nav="--nav" in sys.argv[1:])
