"""How consistent is each ``[fuse.noise]`` table on the held-out dives (issue 22)?

Re-fuses the consistency dives' estimates (``tests/test_consistency_slow.py``: 20 s, seeds
100–111, nominal and turns; or any folder of ``uwfuse run`` folders with ground truth) with
each table given, each run's own start pose and lever arm, and prints per table the
per-factor shares inside the model's 95 % ellipsoid and, per sensor set, the mean final-node
position NEES (band for 12 dives 1.78–4.54), how many final nodes lie inside 3σ and the mean
final error. ``--per-dive`` prints every dive's final NEES and error.

    UWFUSE_CONSISTENCY_DIVES=/tmp/cons python -m pytest -m slow tests/test_consistency_slow.py
    python research/heldout_tables.py /tmp/cons sample_data/calibrated_320x240.toml \\
        sample_data/paper.toml [--per-dive]

About 5 s a table. Findings: docs/notebook/2026-12-25-calibrated-default.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.test_consistency_slow import FUSED, band_line  # noqa: E402

SETS = {
    "fused": FUSED,
    "camera_only": ("camera",),
    "sonar+depth+attitude": ("sonar", "depth", "attitude"),
    "sonar+camera": ("sonar", "camera"),
}


def refused_final_nodes(
    runs: dict[str, Path], noise, sets: dict[str, tuple[str, ...]]
) -> dict[str, np.ndarray]:
    """Each run re-fused from its estimates with the ``[fuse.noise]`` table ``noise`` and the
    run's own start pose and lever arm: per sensor set, (N, 2) final-node NEES and error (m)."""
    from uwfuse.evaluate.summary import node_errors
    from uwfuse.fuse import fuse_estimates
    from uwfuse.fuse.config import FuseConfig
    from uwfuse.fuse.pipeline import read_estimates_dir, read_navigation
    from uwfuse.io.trajectory import read_ground_truth
    from uwfuse.pipeline import fuse_config_of_run

    out: dict[str, list[tuple[float, float]]] = {name: [] for name in sets}
    for run in runs.values():
        gt = read_ground_truth(run / "ground_truth.csv")
        cfg = fuse_config_of_run(run, FuseConfig(noise=noise))
        sonar, camera = read_estimates_dir(run / "estimates", FUSED)
        nav = read_navigation(run / "estimates", FUSED)
        for name, sensors in sets.items():
            traj = fuse_estimates(sonar, camera, cfg, sensors=sensors, nav=nav).trajectory
            e = node_errors(traj, gt)
            i = np.nonzero(np.isfinite(e["position_nees"]))[0][-1]
            out[name].append((float(e["position_nees"][i]), float(e["translation_m"][i])))
    return {name: np.array(v) for name, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("root", type=Path, help="folder of uwfuse run folders (*_run)")
    ap.add_argument("tables", type=Path, nargs="+", help="config files with a [fuse.noise]")
    ap.add_argument("--per-dive", action="store_true")
    args = ap.parse_args()

    from uwfuse.calibrate import evaluate, pool, read_run
    from uwfuse.config import stage_config

    runs = {p.name: p for p in sorted(args.root.glob("*_run"))}
    errors = pool([read_run(r) for r in runs.values()])
    for path in args.tables:
        noise = stage_config(path, "fuse").noise
        shares = evaluate(errors, noise)
        print(path, " ".join(f"{f} {100 * s:.1f}%" for f, s in shares.items()))
        got = refused_final_nodes(runs, noise, SETS)
        for name, x in got.items():
            print(f"  {name:<22}{band_line(x[:, 0])}, mean final error {x[:, 1].mean():.3f} m")
        if args.per_dive:
            for i, dive in enumerate(runs):
                row = "  ".join(f"{n} {got[n][i, 0]:6.2f} ({got[n][i, 1]:.2f} m)" for n in SETS)
                print(f"    {dive:<18}{row}")


if __name__ == "__main__":
    main()
