"""Accuracy table of ``uwfuse run`` on simulated scenarios (for the README).

For each scenario: ``uwfuse simulate`` a mission (seed 0, the bundled sample's settings by
default: 20 s, 320×240 JPEG, sample_data/sim_nominal.toml), ``uwfuse run`` it, and print a
markdown table of the unaligned ATE (start pose known), final drift (% of distance travelled)
and the share of nodes inside their 3σ ellipsoid, for the fused run and both baselines.

Usage: ``python benchmarks/accuracy.py [--duration 20] [--size 320x240] [--run-config FILE]
[SCENARIO ...]`` (``--run-config``: a TOML for ``uwfuse run``, e.g. the camera-aided profile)
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUNS = ("fused", "sonar_only", "camera_only")


def uwfuse(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "uwfuse", "-q", *args], check=True, cwd=ROOT,
                   env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenarios", nargs="*", default=["nominal", "dropouts", "featureless", "turns"])
    ap.add_argument("--duration", default="20")
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--config", default=str(ROOT / "sample_data" / "sim_nominal.toml"))
    ap.add_argument("--run-config", help="config TOML for uwfuse run ([estimate], [fuse])")
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for sc in a.scenarios:
            mission, run = Path(d) / sc, Path(d) / f"{sc}_run"
            uwfuse("simulate", str(mission), "--scenario", sc, "--duration", a.duration,
                   "--camera-size", a.size, "--format", "mcap", "--config", a.config)  # fmt: skip
            extra = ["--config", a.run_config] if a.run_config else []
            uwfuse("run", str(mission / "mission.mcap"), "-o", str(run), "--workers", "2", *extra)
            m = json.loads((run / "metrics.json").read_text())["trajectories"]
            for r in RUNS:
                e = m[r]["evaluation"]
                pos = (e.get("consistency") or {}).get("position") or {}
                ate = e["ate"]["unaligned"]["translation_m"]["rmse"]
                rows.append((sc, r, ate, e["drift"]["final_pct"], pos.get("inside_3sigma_share")))
    print("| scenario | run | ATE RMSE (m) | final drift (% of path) | inside 3σ |")
    print("| --- | --- | --- | --- | --- |")
    for sc, r, ate, drift, inside in rows:
        ins = "–" if inside is None else f"{100 * inside:.0f} %"
        print(f"| {sc} | {r} | {ate:.2f} | {drift:.1f} | {ins} |")


if __name__ == "__main__":
    main()
