"""``uwfuse calibrate``: the maximum-likelihood fit of Eq. 11's curve against known noise, and
the per-factor 95 % coverage on simulated dives not used for the fit."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from uwfuse.calibrate.fit import FIT_COVERAGE, coverage, fit_curve, fit_direction
from uwfuse.fuse.noise import interpolate_variance

THR = 200


def _draw(rng, n_pairs, v_max, v_min, k, outliers=0.0):
    n = np.where(rng.random(n_pairs) < 0.2, rng.integers(0, THR, n_pairs), 400)
    v = interpolate_variance(n, v_max, v_min, THR)
    e = rng.normal(size=(n_pairs, k)) * np.sqrt(v)[:, None]
    bad = rng.random(n_pairs) < outliers
    e[bad] *= 30.0  # gross errors: a wrong match
    return e, n


@pytest.mark.parametrize("k", [1, 2, 3])
def test_fit_recovers_eq11_curve_despite_outliers(k):
    """Gaussian errors on Eq. 11's curve (1e-2 → 1e-4) with 2 % gross outliers (30σ): the
    fitted model holds 93–97 % of fresh draws (its 95 % ellipsoid), its 200-inlier variance
    within 25 % of the core's that holds 97 % of all pairs; a plain variance of the same
    pairs is set by the outliers (≥ 5×)."""
    rng = np.random.default_rng(k)
    e, n = _draw(rng, 4000, 1e-2, 1e-4, k, outliers=0.02)
    fit = fit_curve(e, n, THR, base=(1e-3, 1e-5))
    print(f"k={k}: {fit}")
    e2, n2 = _draw(rng, 4000, 1e-2, 1e-4, k, outliers=0.02)
    cov = coverage(e2, fit.variance(n2, THR))
    print(f"  coverage on fresh draws {cov:.3f}")
    assert 0.93 <= cov <= 0.97
    # FIT_COVERAGE (97 %) of all pairs inside its ellipsoid: 0.97 / 0.98 of the core's (the
    # outliers lie outside)
    core = stats.chi2.ppf(FIT_COVERAGE / 0.98, k) / stats.chi2.ppf(FIT_COVERAGE, k) * 1e-4
    assert fit.var_min == pytest.approx(core, rel=0.25)
    assert fit.var_max / fit.var_min == pytest.approx(100.0, rel=0.5)
    assert fit.fitted_max
    strong = n >= THR
    assert np.mean(e[strong] ** 2) > 5 * fit.var_min


def test_fit_keeps_base_maximum_without_weak_pairs_and_fits_direction():
    """No weak pairs: v_min fitted (1e-6), v_max the base's (1e-3), not scaled with v_min."""
    rng = np.random.default_rng(7)
    e = rng.normal(size=(2000, 3)) * 1e-3
    fit = fit_curve(e, np.full(2000, 300), THR, base=(1e-3, 1e-5))
    assert not fit.fitted_max and fit.var_max == 1e-3
    assert fit.var_min == pytest.approx(1e-6, rel=0.2)
    assert 0.93 <= coverage(e, np.full(2000, fit.var_min)) <= 0.97
    # the direction: across-track error (|t|·tan 0.5°)² with a 1 mm floor
    step = rng.uniform(0.01, 0.5, 3000)
    sd = np.sqrt(np.maximum((step * np.tan(np.radians(0.5))) ** 2, 1e-6))
    err = rng.normal(size=(3000, 2)) * sd[:, None]
    d = fit_direction(err, step)
    print(d)
    assert d.sd_deg == pytest.approx(0.5 * 1.02, rel=0.2)
    assert 0.93 <= coverage(err, d.variance(step)) <= 0.97


def test_direction_fit_finds_the_error_that_grows_with_the_turn():
    """Pairs in fast turns err more across the step (a 1 mm floor plus 5 cm per radian
    turned): the fit recovers the growth, and without it the model misses the turns' pairs
    (fewer than 90 % inside) and widens for the straight ones (more than 96 % inside)."""
    from uwfuse.fuse.config import NoiseConfig
    from uwfuse.fuse.noise import camera_across_var

    rng = np.random.default_rng(11)
    m = 6000
    step = rng.uniform(0.01, 0.05, m)
    turn = np.where(rng.random(m) < 0.2, rng.uniform(0.01, 0.03, m), rng.uniform(0, 1e-3, m))
    sd = np.sqrt(1e-6 + (0.05 * turn) ** 2)
    err = rng.normal(size=(m, 2)) * sd[:, None]
    d = fit_direction(err, step, turn)
    print(d)
    assert d.per_rad_m == pytest.approx(0.05 * 1.02, rel=0.15)
    assert d.floor_m2 == pytest.approx(1e-6 * 1.02, rel=0.2)
    fast = turn > 0.01
    assert 0.93 <= coverage(err[fast], d.variance(step, turn)[fast]) <= 0.97
    flat = fit_direction(err, step)
    flat_fast = coverage(err[fast], flat.variance(step)[fast])
    flat_slow = coverage(err[~fast], flat.variance(step)[~fast])
    print(f"without the turn term: turning pairs {flat_fast:.3f}, straight {flat_slow:.3f}")
    assert flat.per_rad_m == 0.0 and flat_fast < 0.9 and flat_slow > 0.96
    # the fusion's variance is the fit's (below the along-track cap)
    cfg = NoiseConfig(camera_direction_sd_deg=d.sd_deg, camera_across_var_min=d.floor_m2,
                      camera_across_sd_per_rad_m=d.per_rad_m)  # fmt: skip
    t = np.column_stack([step, np.zeros((m, 2))])
    v = camera_across_var(t, np.full(m, 1.0), cfg, turn)
    np.testing.assert_allclose(v, d.variance(step, turn), rtol=1e-12)
    np.testing.assert_array_equal(camera_across_var(t, np.full(m, 1e-7), cfg, turn), 1e-7)


CALIBRATION = [("nominal", 0), ("turns", 0), ("nominal", 1), ("turns", 1)]
HELD_OUT = [("nominal", 100), ("turns", 101), ("nominal", 102), ("turns", 103)]


def _simulated_run(root, scenario: str, seed: int, duration_s: float):
    """A 320×240 dive through ``uwfuse simulate`` and ``uwfuse run``: its run folder."""
    from click.testing import CliRunner

    from uwfuse.cli.main import cli

    dive, run = root / f"{scenario}_{seed}", root / f"{scenario}_{seed}_run"
    runner = CliRunner()
    sim = ["-q", "simulate", str(dive), "--duration", str(duration_s), "--camera-size", "320x240"]
    sim += ["--seed", str(seed), "--scenario", scenario, "--format", "mcap", "--workers", "1"]
    assert runner.invoke(cli, sim).exit_code == 0
    r = runner.invoke(cli, ["-q", "run", str(dive / "mission.mcap"), "-o", str(run)])
    assert r.exit_code == 0, r.output
    return run


@pytest.fixture(scope="module")
def held_out_calibration(tmp_path_factory):
    """Fitted on four simulated 20 s dives (nominal and turns, seeds 0–1) with the paper's
    table as the base, checked on four 10 s others (seeds 100–103)."""
    from uwfuse.calibrate import calibrate_runs
    from uwfuse.config import stage_config

    root = tmp_path_factory.mktemp("calibrate")
    cal_runs = [_simulated_run(root, s, k, 20.0) for s, k in CALIBRATION]
    held = [_simulated_run(root, s, k, 10.0) for s, k in HELD_OUT]
    paper = stage_config(Path(__file__).parents[1] / "sample_data" / "paper.toml", "fuse").noise
    cal = calibrate_runs(cal_runs, paper, held)
    for f in cal.before:
        print(f"{f}: {cal.pairs[f]} pairs, inside 95 %: {cal.before[f]:.3f} → {cal.after[f]:.3f}")
    return root, cal_runs, cal


@pytest.mark.slow
def test_calibrated_coverage_on_held_out_dives(held_out_calibration):
    """Each factor type's share of held-out pairs inside its 95 % ellipsoid, before (the
    paper's Table I) and after calibration, printed; after, between 90 and 98 %."""
    from uwfuse.config import stage_config

    root, cal_runs, cal = held_out_calibration
    for f, share in cal.after.items():
        assert 0.90 <= share <= 0.98, f
    # the command writes a table fuse / run --config take, and the figure
    from click.testing import CliRunner

    from uwfuse.cli.main import cli

    out, png = root / "noise.toml", root / "calibration.png"
    args = ["calibrate", *map(str, cal_runs), "-o", str(out), "--plot", str(png)]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0, r.output
    assert stage_config(out, "fuse").noise == dataclasses.replace(cal.noise)
    assert png.stat().st_size > 10_000


def test_noise_toml_carries_the_check_as_comments_the_loader_ignores(tmp_path):
    """The written table loads back as the fitted NoiseConfig; its head lists each factor's
    pairs and share inside 95 % (base → fitted), and says where the check was made."""
    from uwfuse.calibrate import Calibration, noise_toml
    from uwfuse.config import stage_config
    from uwfuse.fuse.config import NoiseConfig

    cfg = dataclasses.replace(NoiseConfig(), sonar_rot_var_min=2.5e-6)
    shares = {"sonar_trans": (0.707, 0.941), "sonar_rot": (0.963, 0.926)}
    cal = Calibration(
        noise=cfg,
        fits={},
        before={f: b for f, (b, _) in shares.items()},
        after={f: a for f, (_, a) in shares.items()},
        pairs={"sonar_trans": 1234, "sonar_rot": 1234},
        errors={},
        checked_on_holdout=True,
    )
    text = noise_toml(cfg, cal, runs=4)
    print(text)
    p = tmp_path / "noise.toml"
    p.write_text(text, encoding="utf-8")
    assert stage_config(p, "fuse").noise == cfg
    assert "on 4 run(s)" in text and "held-out runs" in text
    assert "#   sonar_trans    1234 pairs   70.7% ->  94.1%" in text
    assert "#   sonar_rot      1234 pairs   96.3% ->  92.6%" in text
    assert not any(line and not line.startswith("#") for line in text.split("[fuse")[0].split("\n"))


def test_fit_widens_only_heavy_tails():
    """Matched at 97 % instead of 95 %: Gaussian errors get the same variance either way (within
    the sampling error); heavy-tailed ones (t, ν = 3) a wider one, 1.22× the 95 % match, whose
    95 % ellipsoid then holds 95–97.5 % of fresh draws (inside issue 22's 90–98 % band)."""
    rng = np.random.default_rng(11)
    n = np.full(20_000, 400)
    g = fit_curve(rng.normal(size=(20_000, 2)) * 1e-2, n, THR, base=(1e-3, 1e-5))
    assert g.var_min == pytest.approx(1e-4, rel=0.05)
    h = fit_curve(rng.standard_t(3, size=(20_000, 2)) * 1e-2, n, THR, base=(1e-3, 1e-5))
    # a 95 % match of t(3) pairs: 3.19e-4 (from 200 000 draws); this one 3.90e-4
    assert h.var_min == pytest.approx(3.90e-4, rel=0.05)
    fresh = rng.standard_t(3, size=(20_000, 2)) * 1e-2
    assert 0.95 <= coverage(fresh, np.full(20_000, h.var_min)) <= 0.975


def test_shared_bias_is_the_runs_not_the_pairs():
    """40 runs of 600 pairs: each run's elevation errors share a bias drawn with σ 0.4° plus
    independent 1° per pair. The fit recovers 0.4° within 25 % (40 draws of it: 5–95 % of
    such fits lie in 0.27–0.52°; the pairs' own 1° / √600 = 0.04° taken out); the same pairs
    without a shared bias give < 0.1°, and fewer than 3 runs give 0 (nothing to tell a bias
    from one draw)."""
    from uwfuse.calibrate.fit import shared_bias

    rng = np.random.default_rng(5)
    step = rng.uniform(0.01, 0.05, (40, 600))
    bias = np.radians(0.4) * rng.normal(size=(40, 1))
    noise = np.radians(1.0) * rng.normal(size=(40, 600))
    got = shared_bias(list(zip(bias + noise, step, strict=True)))
    print(f"shared bias fitted {got:.3f}°")
    assert got == pytest.approx(0.4, rel=0.25)
    assert shared_bias(list(zip(noise, step, strict=True))) < 0.1
    assert shared_bias(list(zip(bias[:2] + noise[:2], step[:2], strict=True))) == 0.0
    # a bias no larger than the pairs' own spread of a run's mean (1° / √600 = 0.041°): 0.05°
    # is read 0.055° here (the old clipped median of max(m² − v, 0) read such biases 0–0.04°)
    small = np.radians(0.05) * np.random.default_rng(3).normal(size=(40, 1))
    got = shared_bias(list(zip(small + noise, np.full((40, 600), 0.03), strict=True)))
    assert got == pytest.approx(0.05, rel=0.3)


def test_rate_bias_is_the_runs_rate_per_axis():
    """40 runs of 600 camera pairs (1/30 s each, 300 inliers): each run's rotation errors
    share a rate bias drawn with σ 0.02 / 0.08 / 0.05 °/s on x / y / z plus independent 0.03°
    per pair. ``rate_bias`` recovers each within 30 % (the pairs' own 0.03° · √600 / 20 s =
    0.037 °/s of a run's mean rate taken out); the same pairs without a bias give < 0.02 °/s,
    and weak pairs (under the threshold) are left out of the fit."""
    from uwfuse.calibrate import rate_bias
    from uwfuse.calibrate.errors import PairErrors

    rng = np.random.default_rng(8)
    dt = np.full(600, 1 / 30)
    sd = np.array([0.02, 0.08, 0.05])

    def runs(sd_rate: np.ndarray, inliers: int = 300) -> list[PairErrors]:
        out = []
        for _ in range(40):
            rate = np.radians(sd_rate) * rng.normal(size=3)
            e = rate * dt[:, None] + np.radians(0.03) * rng.normal(size=(600, 3))
            n = np.full(600, inliers)
            out.append(PairErrors(e, n, np.full(600, 0.03), np.zeros(600), dt))
        return out

    got = np.array(rate_bias(runs(sd), THR))
    print(f"rate bias fitted {np.round(got, 4)} °/s")
    np.testing.assert_allclose(got, sd, rtol=0.3)
    assert max(rate_bias(runs(np.zeros(3)), THR)) < 0.02
    assert rate_bias(runs(sd, inliers=50), THR) == (0.0, 0.0, 0.0)


def test_calibrate_command_writes_the_table_and_its_figure(tmp_path):
    """``uwfuse calibrate RUN -o noise.toml --plot fig.png`` on a 6 s 320×240 dive's run: the
    table loads back with the fitted rate bias, and the figure is written. A tiny dive whose
    camera has no robust pair is an input error (exit 1), not a crash."""
    from click.testing import CliRunner

    from tests.helpers.missions import tiny_mission
    from uwfuse.cli.main import cli
    from uwfuse.config import stage_config

    tiny = tiny_mission(tmp_path / "tiny", duration_s=1.0)
    r = CliRunner().invoke(
        cli, ["-q", "run", str(tiny / "mission.mcap"), "-o", str(tmp_path / "t")]
    )
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(cli, ["calibrate", str(tmp_path / "t"), "-o", str(tmp_path / "x.toml")])
    assert r.exit_code == 1 and "pairs with at least 200 inliers" in r.output, r.output
    dive, run = tmp_path / "dive", tmp_path / "run"
    sim = ["-q", "simulate", str(dive), "--duration", "6", "--camera-size", "320x240"]
    r = CliRunner().invoke(cli, [*sim, "--format", "mcap", "--workers", "1"])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(cli, ["-q", "run", str(dive / "mission.mcap"), "-o", str(run)])
    assert r.exit_code == 0, r.output
    out, png = tmp_path / "noise.toml", tmp_path / "fig.png"
    r = CliRunner().invoke(cli, ["calibrate", str(run), "-o", str(out), "--plot", str(png)])
    assert r.exit_code == 0, r.output
    noise = stage_config(out, "fuse").noise
    assert len(noise.camera_rot_bias_deg_per_s) == 3 and noise.camera_vertical_bias_deg >= 0
    assert png.stat().st_size > 10_000
