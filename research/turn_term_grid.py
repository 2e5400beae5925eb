"""Which ``[fuse.noise] camera_across_sd_per_rad_m`` makes the fused trajectory consistent?

Simulates (or reuses) 20 s 320×240 dives with ``tests/test_consistency_slow.py``'s recipe
(nominal on even seeds, turns on odd; ``run --sensors sonar,camera,depth,attitude``) and
re-fuses each run's estimates with every k given, printing per sensor set the mean
final-node position NEES (ideal 3; band for 12 dives 1.78–4.54), the share inside 3σ, the
final error and the ATE (unaligned, start pose known). Its k = 1 m/rad profile
(sample_data/consistent_320x240.toml, chosen on seeds 200–211) was removed when the
calibrated table became the default. Findings:
docs/notebook/2026-12-24-camera-redetect.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from test_consistency_slow import simulated_run  # noqa: E402

from uwfuse.evaluate.summary import node_errors  # noqa: E402
from uwfuse.fuse import fuse_estimates  # noqa: E402
from uwfuse.fuse.pipeline import read_estimates_dir, read_navigation  # noqa: E402
from uwfuse.io.trajectory import read_trajectory  # noqa: E402
from uwfuse.pipeline import fuse_config_of_run  # noqa: E402

EVERY = ("sonar", "camera", "depth", "attitude")
SETS = {
    "fused": EVERY,
    "camera": ("camera",),
    "camera+depth+attitude": ("camera", "depth", "attitude"),
    "sonar+camera": ("sonar", "camera"),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dives", type=Path, default=Path("/tmp/turn_term_dives"))
    ap.add_argument("--seeds", type=int, nargs=2, default=[200, 212], help="first, end")
    ap.add_argument("--k", type=float, nargs="+", default=[0.0, 0.5, 1.0, 2.0])
    a = ap.parse_args()
    a.dives.mkdir(parents=True, exist_ok=True)
    res: dict[tuple[float, str], list[tuple[float, float, float]]] = {}
    for seed in range(*a.seeds):
        run = simulated_run(a.dives, "nominal" if seed % 2 == 0 else "turns", seed)
        gt = read_trajectory(run / "ground_truth.csv")
        cfg = fuse_config_of_run(run)
        sonar, camera = read_estimates_dir(run / "estimates", EVERY)
        nav = read_navigation(run / "estimates", EVERY)
        for k in a.k:
            c = dataclasses.replace(
                cfg, noise=dataclasses.replace(cfg.noise, camera_across_sd_per_rad_m=k)
            )
            for name, sensors in SETS.items():
                e = node_errors(fuse_estimates(sonar, camera, c, sensors=sensors, nav=nav)
                                .trajectory, gt)  # fmt: skip
                i = np.nonzero(np.isfinite(e["position_nees"]))[0][-1]
                ate = float(np.sqrt(np.nanmean(e["translation_m"] ** 2)))
                row = (float(e["position_nees"][i]), float(e["translation_m"][i]), ate)
                res.setdefault((k, name), []).append(row)
        print(run.name, flush=True)
    for (k, name), v in res.items():
        x = np.array(v)
        inside = int((x[:, 0] <= 14.16).sum())
        err, ate = x[:, 1].mean(), x[:, 2].mean()
        print(f"k {k:5.2f} m/rad  {name:22s} mean final NEES {x[:, 0].mean():6.2f}  inside 3σ "
              f"{inside}/{len(x)}  final error {err:.3f} m  ATE {ate:.3f} m")  # fmt: skip


if __name__ == "__main__":
    main()
