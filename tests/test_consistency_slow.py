"""Per-trajectory consistency over many dives: the final node's position NEES of the fused run
(sonar, camera, depth, attitude), camera-only and sonar-only with depth and attitude on 12
simulated dives not used for calibration (issue 22), run with the default configuration (the
noise table calibrated at 320×240, ``sample_data/calibrated_320x240.toml``); and that table's
per-factor check on the same dives' pairs.

One dive's NEES is one draw; over 12 independent dives the mean final-node NEES of a
consistent 3-DOF estimate lies in χ²₃₆/12's central 95 % (1.78–4.54), and a node lies inside
its 3σ ellipsoid (NEES ≤ χ²₃(0.9973) = 14.16) with probability 99.73 %, so ≥ 11 of 12 are
inside. The paper's pair without navigation sensors (``sonar+camera``) and camera-only with
depth and attitude are printed beside them for reference, not asserted. Per dive the table
also gives the final node's 2-DOF NEES and error in the world x–y plane and the x–y
covariance's two standard deviations, which say whether a miss is horizontal or vertical and
along which axis of the ellipse.

``UWFUSE_CONSISTENCY_DIVES=DIR`` keeps the dives in DIR and reuses a dive whose run folder
holds a ``metrics.json`` (to re-check without re-simulating); by default they are simulated
into a fresh temporary folder.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from tests.helpers.missions import kept_folder

#: 20 s 320×240 dives, seeds 100–111 (none used for calibration), nominal and turns mixed
DIVES = [("nominal" if s % 2 == 0 else "turns", s) for s in range(100, 112)]
#: runs the issue's criteria apply to: name → trajectory in the run folder
RUNS = {
    "fused": "trajectory.csv",
    "camera_only": "baselines/camera/trajectory.csv",
    "sonar+depth+attitude": "baselines/sonar+depth+attitude/trajectory.csv",
}
#: printed for reference, not asserted
REFERENCE_RUNS = {
    "sonar+camera": "baselines/sonar+camera/trajectory.csv",
    "camera+depth+attitude": "baselines/camera+depth+attitude/trajectory.csv",
}
ALL_RUNS = RUNS | REFERENCE_RUNS
MEAN_BAND = tuple(stats.chi2.ppf([0.025, 0.975], 3 * len(DIVES)) / len(DIVES))
NEES_3SIGMA = stats.chi2.ppf(0.9973002039367398, 3)
#: the fused run's sensors: the paper's pair with depth and attitude (the DVL and the INS
#: solution the simulator also writes are left out: their consistency is not measured yet)
FUSED_SENSORS = "sonar,camera,depth,attitude"
FUSED = tuple(FUSED_SENSORS.split(","))


def simulated_run(root: Path, scenario: str, seed: int) -> Path:
    """One 20 s 320×240 dive through ``uwfuse simulate`` and ``uwfuse run`` (default config,
    one worker): its run folder."""
    from click.testing import CliRunner

    from uwfuse.cli.main import cli

    dive, run = root / f"{scenario}_{seed}", root / f"{scenario}_{seed}_run"
    if (run / "metrics.json").exists():
        return run
    runner = CliRunner()
    sim = ["-q", "simulate", str(dive), "--duration", "20", "--camera-size", "320x240"]
    sim += ["--seed", str(seed), "--scenario", scenario, "--format", "mcap", "--workers", "1"]
    r = runner.invoke(cli, sim)
    assert r.exit_code == 0, r.output
    fused = ["--sensors", FUSED_SENSORS]
    r = runner.invoke(cli, ["-q", "run", str(dive / "mission.mcap"), "-o", str(run), *fused])
    assert r.exit_code == 0, r.output
    return run


def final_node(run_dir: Path) -> dict[str, dict]:
    """Per run of a run folder, its final node against the ground truth, unaligned (the start
    pose is known): ``nees`` (3-DOF position), ``nees_h`` (2-DOF, world x–y), ``err`` and
    ``err_h`` (3-D and horizontal error, m), ``sd_h`` (√ of the smaller and the larger
    eigenvalue of the world x–y covariance, m)."""
    from uwfuse.evaluate.summary import node_errors
    from uwfuse.io.trajectory import cov_path_for, read_ground_truth, read_trajectory

    gt = read_ground_truth(run_dir / "ground_truth.csv")
    out = {}
    for name, rel in ALL_RUNS.items():
        p = run_dir / rel
        traj = read_trajectory(p, cov_path_for(p))
        e = node_errors(traj, gt)
        i = np.nonzero(np.isfinite(e["position_nees"]))[0][-1]
        j = int(np.argmin(np.abs(traj.t - e["t"][i])))
        P_h = traj.position_cov_world[j, :2, :2]
        d_h = e["error_xyz"][i, :2]
        out[name] = {
            "nees": float(e["position_nees"][i]),
            "err": float(e["translation_m"][i]),
            "nees_h": float(d_h @ np.linalg.solve(P_h, d_h)),
            "err_h": float(np.hypot(*d_h)),
            "sd_h": tuple(np.sqrt(np.linalg.eigvalsh(P_h))),
        }
    return out


@pytest.fixture(scope="module")
def dive_runs(tmp_path_factory) -> dict[str, Path]:
    """{dive: run folder}, the dives simulated and run once per module."""
    root, _ = kept_folder(tmp_path_factory, "UWFUSE_CONSISTENCY_DIVES", "consistency_dives")
    t0 = time.perf_counter()
    runs = {f"{sc}_{seed}": simulated_run(root, sc, seed) for sc, seed in DIVES}
    print(f"\n12 dives simulated and run in {time.perf_counter() - t0:.0f} s ({root})")
    return runs


def meets_band(nees: np.ndarray) -> tuple[bool, int]:
    """Whether 12 final NEES meet both criteria (mean in the band, all but one inside 3σ),
    and how many lie inside 3σ."""
    inside = int(np.sum(nees <= NEES_3SIGMA))
    return bool(MEAN_BAND[0] <= nees.mean() <= MEAN_BAND[1] and inside >= len(nees) - 1), inside


def band_line(nees: np.ndarray) -> str:
    """The 12 final NEES as the tests print them: mean and how many inside 3σ."""
    return f"mean final NEES {nees.mean():.2f}, {meets_band(nees)[1]}/{len(nees)} inside 3σ"


@pytest.fixture(scope="module")
def dive_table(dive_runs):
    """{run: (12,) final NEES} of the runs ``uwfuse run`` wrote (printed per dive)."""
    rows = {dive: final_node(run) for dive, run in dive_runs.items()}
    for name in ALL_RUNS:
        print(f"{name}: final node     NEES  NEES_xy   err m  err_xy m  σ_xy m (min, max)")
        for dive, r in rows.items():
            d = r[name]
            nees = f"{d['nees']:7.2f}{d['nees_h']:9.2f}"
            err = f"{d['err']:8.3f}{d['err_h']:10.3f}"
            print(f"  {dive:<18}{nees}{err}{d['sd_h'][0]:7.3f}{d['sd_h'][1]:7.3f}")
    table = {n: np.array([r[n]["nees"] for r in rows.values()]) for n in ALL_RUNS}
    band = f"band {MEAN_BAND[0]:.2f}–{MEAN_BAND[1]:.2f}"
    print(f"{'run':<24}{'mean NEES':>10}{'inside 3σ':>11}  {band}")
    for n, v in table.items():
        ok, inside = meets_band(v)
        verdict = ("meets" if ok else "misses") if n in RUNS else "(reference)"
        print(f"{n:<24}{v.mean():10.2f}{inside:>8}/12  {verdict}")
    return table


def _params(xfails: dict[str, str]) -> list:
    """The asserted runs, those in ``xfails`` strict xfails (measured to miss)."""
    marks = {n: pytest.mark.xfail(strict=True, reason=r) for n, r in xfails.items()}
    return [pytest.param(n, marks=marks.get(n, ())) for n in RUNS]


@pytest.mark.slow
@pytest.mark.parametrize("run", _params({}))
def test_mean_final_nees_in_chi2_band(dive_table, run):
    """The mean of 12 final-node NEES lies in χ²₃₆/12's central 95 %: 1.78–4.54."""
    assert MEAN_BAND[0] == pytest.approx(1.78, abs=0.01)
    assert MEAN_BAND[1] == pytest.approx(4.54, abs=0.01)
    v = dive_table[run]
    assert MEAN_BAND[0] <= v.mean() <= MEAN_BAND[1], v


@pytest.mark.slow
@pytest.mark.parametrize("run", _params({}))
def test_final_nodes_inside_3sigma(dive_table, run):
    """At least 11 of the 12 final nodes lie inside their 3σ ellipsoid (NEES ≤ 14.16)."""
    assert NEES_3SIGMA == pytest.approx(14.16, abs=0.01)
    v = dive_table[run]
    assert np.sum(v <= NEES_3SIGMA) >= 11, v


#: the calibrated table (fitted on seeds 200–211, never on these dives)
CALIBRATED_TABLE = Path(__file__).parents[1] / "sample_data" / "calibrated_320x240.toml"


@pytest.mark.slow
def test_calibrated_table_per_factor_on_held_out_dives(dive_runs):
    """The runs used ``calibrated_320x240.toml`` (the default for 320×240 estimates), and on
    these 12 dives' pairs (none used for its fit) each factor type's share inside its 95 %
    ellipsoid lies between 90 and 98 % (the paper's Table I before it: 62.6, 98.3, 100,
    98.1 %; measured 96.6, 95.8, 91.1, 93.5 %), as its shipped check quotes."""
    import json

    from uwfuse.calibrate import evaluate, pool, read_run
    from uwfuse.calibrate.shipped import CALIBRATED_320X240, check_for
    from uwfuse.config import stage_config

    for run in dive_runs.values():
        used = json.loads((run / "manifest.json").read_text())["config"]["fuse"]
        assert check_for(used["noise"]) is CALIBRATED_320X240, run
    table = stage_config(CALIBRATED_TABLE, "fuse").noise
    paper = stage_config(CALIBRATED_TABLE.parent / "paper.toml", "fuse").noise
    errors = pool([read_run(run) for run in dive_runs.values()])
    before, after = evaluate(errors, paper), evaluate(errors, table)
    for f, share in after.items():
        print(f"{f}: {len(errors[f].inliers)} pairs, inside 95 %: {before[f]:.3f} → {share:.3f}")
    for f, share in after.items():
        assert 0.90 <= share <= 0.98, (f, share)
        assert share == pytest.approx(CALIBRATED_320X240.after[f], abs=5e-4), f
        assert before[f] == pytest.approx(CALIBRATED_320X240.before[f], abs=5e-4), f
        assert len(errors[f].inliers) == CALIBRATED_320X240.pairs[f], f
    assert max(table.camera_rot_bias_deg_per_s) > 0 and table.camera_vertical_bias_deg > 0
