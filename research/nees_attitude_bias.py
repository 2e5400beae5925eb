"""How much of the fused run's overconfidence is the AHRS's roll/pitch bias?

Re-fuses the 12 consistency dives' estimates (``tests/test_consistency_slow.py`` run with
``UWFUSE_CONSISTENCY_DIVES=DIR``) twice: with the attitude.csv the simulator wrote (0.2°
Gauss–Markov bias, 300 s) and with it replaced by the truth plus white 0.1° noise; prints the
final node's position NEES (fused: sonar, camera, depth, attitude; and sonar, camera,
attitude). Findings: docs/notebook/2026-12-24-camera-redetect.md.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from uwfuse.evaluate.summary import node_errors  # noqa: E402
from uwfuse.fuse import fuse_estimates  # noqa: E402
from uwfuse.fuse.pipeline import read_estimates_dir, read_navigation  # noqa: E402
from uwfuse.io.trajectory import read_trajectory  # noqa: E402
from uwfuse.pipeline import fuse_config_of_run  # noqa: E402

EVERY = ("sonar", "camera", "depth", "attitude")
SETS = {"fused": EVERY, "sonar+camera+attitude": ("sonar", "camera", "attitude")}


def white_attitude(run: Path, gt, out: Path, seed: int) -> Path:
    """A copy of the run's estimates/ whose attitude.csv is the truth + white 0.1° noise."""
    est = out / run.name / "estimates"
    if not est.exists():
        shutil.copytree(run / "estimates", est)
    a = pd.read_csv(run / "estimates" / "attitude.csv", dtype={"t": str})
    t = a.t.astype(float).to_numpy()
    rng = np.random.default_rng(seed)
    for col, k in (("roll_deg", 0), ("pitch_deg", 1)):
        truth = np.degrees(np.interp(t, gt.t, gt.orientations_rpy[:, k]))
        a[col] = np.round(truth + 0.1 * rng.standard_normal(len(t)), 6)
    a.to_csv(est / "attitude.csv", index=False)
    return est


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dives", type=Path, help="UWFUSE_CONSISTENCY_DIVES folder")
    ap.add_argument("--out", type=Path, default=Path("/tmp/nees_attitude_bias"))
    a = ap.parse_args()
    res: dict[tuple[str, str], list[tuple[float, float]]] = {}
    for s in range(100, 112):
        run = a.dives / f"{'nominal' if s % 2 == 0 else 'turns'}_{s}_run"
        gt = read_trajectory(run / "ground_truth.csv")
        cfg = fuse_config_of_run(run)
        for tag, est in (("biased AHRS", run / "estimates"),
                         ("white AHRS", white_attitude(run, gt, a.out, s))):  # fmt: skip
            sonar, camera = read_estimates_dir(est, EVERY)
            nav = read_navigation(est, EVERY)
            for name, sensors in SETS.items():
                tr = fuse_estimates(sonar, camera, cfg, sensors=sensors, nav=nav).trajectory
                e = node_errors(tr, gt)
                i = np.nonzero(np.isfinite(e["position_nees"]))[0][-1]
                res.setdefault((tag, name), []).append(
                    (float(e["position_nees"][i]), float(e["translation_m"][i]))
                )
        print(run.name, flush=True)
    for (tag, name), v in res.items():
        x = np.array(v)
        inside = int((x[:, 0] <= 14.16).sum())
        print(f"{tag:12s} {name:22s} mean final NEES {x[:, 0].mean():6.2f}  inside 3σ "
              f"{inside}/12  final error {x[:, 1].mean():.3f} m")  # fmt: skip


if __name__ == "__main__":
    main()
