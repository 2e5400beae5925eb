"""Sonar keyframes against consecutive pairs on simulated dives (issue 26's table).

For each scenario, seed and speckle model: ``uwfuse simulate`` a dive, ``uwfuse run`` it with
``[estimate.sonar] registration = "consecutive"`` and ``"keyframe"``, and print per run the
sonar's median per-pair translation error (% of the true step; for keyframes, of the pairs
the fusion uses, keyframe to keyframe, and of all rows), the median baseline (s), the final
drift (% of distance; start pose known) of the fused, sonar-only and camera-only runs, and
the estimate's wall time.

Usage: ``python benchmarks/sonar_keyframes.py [--duration 60] [--size 640x480] [--seeds 0 1 2]
[--speckle default scene] [--scenarios nominal turns dropouts] [--workers 2]`` (each dive
takes minutes at 640×480: start with ``--duration 20 --seeds 0 --scenarios nominal``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from uwfuse.calibrate.errors import sonar_errors  # noqa: E402
from uwfuse.fuse.keyframes import keyframe_chain  # noqa: E402
from uwfuse.io.estimates import read_sonar_estimates  # noqa: E402
from uwfuse.io.trajectory import read_ground_truth  # noqa: E402

RUNS = ("fused", "sonar_only", "camera_only")


def uwfuse(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "uwfuse", "-q", *args], check=True, cwd=ROOT,
                   env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})  # fmt: skip


def pair_error(est_csv: Path, gt_csv: Path, chain: bool) -> tuple[float, float, int]:
    """Median |Δ(dx, dy)| / true step (%), median baseline (s), pairs: the sonar table's
    pairs with a motion (``chain``: the keyframe chain the fusion uses)."""
    son = read_sonar_estimates(est_csv)
    if chain:
        son = keyframe_chain(son)
    e = sonar_errors(son, read_ground_truth(gt_csv))["sonar_trans"]
    ok = e.step_m > 1e-3
    rel = np.linalg.norm(e.errors[ok], axis=1) / e.step_m[ok]
    good = np.isfinite(son.dxy_m).all(axis=1)
    return 100 * float(np.median(rel)), float(np.median((son.t1 - son.t0)[good])), int(ok.sum())


def one_run(mission: Path, run: Path, reg: str, workers: str) -> dict:
    cfg = run.parent / f"{run.name}.toml"
    cfg.write_text(f'[estimate.sonar]\nregistration = "{reg}"\n')
    uwfuse("run", str(mission / "mission.mcap"), "-o", str(run), "--workers", workers,
           "--config", str(cfg))  # fmt: skip
    m = json.loads((run / "metrics.json").read_text())["trajectories"]
    est, gt = run / "estimates" / "sonar_estimates.csv", run / "ground_truth.csv"
    man = json.loads((run / "estimates" / "manifest.json").read_text())
    out = {r: m[r]["evaluation"]["drift"]["final_pct"] for r in RUNS}
    out["pair"], out["baseline"], out["n"] = pair_error(est, gt, chain=True)
    out["pair_all"] = pair_error(est, gt, chain=False)[0]
    out["wall"] = man["wall_time_s"]
    return out


def table_row(dive: str, seed: str, speckle: str, reg: str, r: dict) -> str:
    """One markdown row of the table (:func:`one_run`'s numbers)."""
    allr = f" / {r['pair_all']:.1f}" if reg == "keyframe" else ""
    cells = [dive, seed, speckle, reg, f"{r['pair']:.1f}{allr} %", f"{r['baseline']:.2f} s"]
    cells += [f"{r[k]:.2f} %" for k in RUNS] + [f"{r['wall']:.1f} s"]
    return "| " + " | ".join(cells) + " |"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenarios", nargs="*", default=["nominal", "turns", "dropouts"])
    ap.add_argument("--seeds", nargs="*", default=["0", "1", "2"])
    ap.add_argument("--speckle", nargs="*", default=["default", "scene"])
    ap.add_argument("--duration", default="60")
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--workers", default="2")
    ap.add_argument("--keep", help="folder to keep the dives and runs in (default: temporary)")
    a = ap.parse_args()
    print("| dive | seed | speckle | registration | per pair (chain / all rows) | baseline "
          "| fused | sonar only | camera only | estimate wall |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(a.keep or tmp)
        d.mkdir(parents=True, exist_ok=True)
        for sc in a.scenarios:
            for seed in a.seeds:
                for sp in a.speckle:
                    mission = d / f"{sc}_{seed}_{sp}"
                    sim = d / f"{sp}.toml"
                    sim.write_text(
                        "" if sp == "default" else f'[sim.sonar]\nspeckle_model = "{sp}"\n'
                    )
                    if not (mission / "mission.mcap").exists():
                        uwfuse("simulate", str(mission), "--scenario", sc, "--seed", seed,
                               "--duration", a.duration, "--camera-size", a.size, "--format",
                               "mcap", "--config", str(sim), "--workers", a.workers,
                               "--overwrite")  # fmt: skip
                    for reg in ("consecutive", "keyframe"):
                        r = one_run(mission, d / f"{mission.name}_{reg}", reg, a.workers)
                        print(table_row(f"{sc} {a.duration} s {a.size}", seed, sp, reg, r))


if __name__ == "__main__":
    main()
