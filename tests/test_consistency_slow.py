"""Per-trajectory consistency over many dives: the final node's position NEES of the fused and
the camera-only run on 12 simulated dives not used for calibration (issue 22).

One dive's NEES is one draw; over 12 independent dives the mean final-node NEES of a
consistent 3-DOF estimate lies in χ²₃₆/12's central 95 % (1.78–4.54), and a node lies inside
its 3σ ellipsoid (NEES ≤ χ²₃(0.9973) = 14.16) with probability 99.73 %, so ≥ 11 of 12 are
inside. The sonar-only run needs depth and attitude from navigation sensors (not built yet)
and is left out.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

#: 20 s 320×240 dives, seeds 100–111 (none used for calibration), nominal and turns mixed
DIVES = [("nominal" if s % 2 == 0 else "turns", s) for s in range(100, 112)]
RUNS = {"fused": "trajectory.csv", "camera_only": "baselines/camera/trajectory.csv"}
MEAN_BAND = tuple(stats.chi2.ppf([0.025, 0.975], 3 * len(DIVES)) / len(DIVES))
NEES_3SIGMA = stats.chi2.ppf(0.9973002039367398, 3)


def simulated_run(root: Path, scenario: str, seed: int) -> Path:
    """One 20 s 320×240 dive through ``uwfuse simulate`` and ``uwfuse run`` (default config,
    one worker): its run folder."""
    from click.testing import CliRunner

    from uwfuse.cli.main import cli

    dive, run = root / f"{scenario}_{seed}", root / f"{scenario}_{seed}_run"
    runner = CliRunner()
    sim = ["-q", "simulate", str(dive), "--duration", "20", "--camera-size", "320x240"]
    sim += ["--seed", str(seed), "--scenario", scenario, "--format", "mcap", "--workers", "1"]
    r = runner.invoke(cli, sim)
    assert r.exit_code == 0, r.output
    r = runner.invoke(cli, ["-q", "run", str(dive / "mission.mcap"), "-o", str(run)])
    assert r.exit_code == 0, r.output
    return run


def final_nees(run_dir: Path) -> dict[str, tuple[float, float]]:
    """Per run of a run folder: (final-node position NEES, final position error m) against its
    ground truth, unaligned (the start pose is known)."""
    from uwfuse.evaluate.summary import node_errors
    from uwfuse.io.trajectory import cov_path_for, read_ground_truth, read_trajectory

    gt = read_ground_truth(run_dir / "ground_truth.csv")
    out = {}
    for name, rel in RUNS.items():
        p = run_dir / rel
        e = node_errors(read_trajectory(p, cov_path_for(p)), gt)
        ok = np.isfinite(e["position_nees"])
        out[name] = (float(e["position_nees"][ok][-1]), float(e["translation_m"][ok][-1]))
    return out


@pytest.fixture(scope="session")
def dive_table(tmp_path_factory):
    """{run: (12,) final NEES}, the dives simulated once per session and cached there."""
    root = tmp_path_factory.mktemp("consistency_dives")
    t0 = time.perf_counter()
    rows = {f"{sc}_{seed}": final_nees(simulated_run(root, sc, seed)) for sc, seed in DIVES}
    print(f"\n12 dives simulated and run in {time.perf_counter() - t0:.0f} s")
    print(f"{'dive':<12}" + "".join(f"{n:>28}" for n in RUNS))
    for dive, r in rows.items():
        print(f"{dive:<12}" + "".join(f"  NEES {v:7.2f}  err {e:6.3f} m" for v, e in r.values()))
    table = {n: np.array([r[n][0] for r in rows.values()]) for n in RUNS}
    for n, v in table.items():
        print(
            f"{n}: mean final NEES {v.mean():.2f} (band {MEAN_BAND[0]:.2f}–{MEAN_BAND[1]:.2f}), "
            f"{int(np.sum(v <= NEES_3SIGMA))}/12 inside 3σ"
        )
    return table


@pytest.mark.slow
@pytest.mark.parametrize("run", list(RUNS))
def test_mean_final_nees_in_chi2_band(dive_table, run):
    """The mean of 12 final-node NEES lies in χ²₃₆/12's central 95 %: 1.78–4.54."""
    assert MEAN_BAND[0] == pytest.approx(1.78, abs=0.01)
    assert MEAN_BAND[1] == pytest.approx(4.54, abs=0.01)
    v = dive_table[run]
    assert MEAN_BAND[0] <= v.mean() <= MEAN_BAND[1], v


@pytest.mark.slow
@pytest.mark.parametrize("run", list(RUNS))
def test_final_nodes_inside_3sigma(dive_table, run):
    """At least 11 of the 12 final nodes lie inside their 3σ ellipsoid (NEES ≤ 14.16)."""
    assert NEES_3SIGMA == pytest.approx(14.16, abs=0.01)
    v = dive_table[run]
    assert np.sum(v <= NEES_3SIGMA) >= 11, v
