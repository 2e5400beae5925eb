"""``uwfuse fuse`` through the CLI: outputs, config, errors and exit codes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from uwfuse.cli.main import cli
from uwfuse.fuse.synthetic import constant_motion, fig8_inliers
from uwfuse.io.estimates import write_camera_estimates, write_sonar_estimates
from uwfuse.io.trajectory import TRAJECTORY_COLUMNS


@pytest.fixture()
def fig8_dir(tmp_path):
    son_in, cam_in = fig8_inliers(30, good=300)
    s, c = constant_motion(son_in, cam_in, dt=0.5, sonar_failed=son_in == 0)
    d = tmp_path / "est"
    write_sonar_estimates(d / "sonar_estimates.csv", s)
    write_camera_estimates(d / "camera_estimates.csv", c)
    return d


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def test_fuse_writes_trajectory_cov_and_tum(fig8_dir, tmp_path):
    out = tmp_path / "out" / "trajectory.csv"
    r = run("fuse", fig8_dir, "-o", out, "--tum", tmp_path / "out" / "traj.tum")
    assert r.exit_code == 0, r.output
    df = pd.read_csv(out)
    assert list(df.columns) == list(TRAJECTORY_COLUMNS)
    assert len(df) == 31
    np.testing.assert_allclose(df["x_m"].iloc[-1], 3.0, atol=1e-6)  # 30 steps of 0.1 m
    cov = np.load(tmp_path / "out" / "trajectory_cov.npy")
    assert cov.shape == (31, 6, 6) and np.isfinite(cov).all()
    np.testing.assert_allclose(df["cov_xx"], cov[:, 3, 3], rtol=1e-6)  # yaw 0: world = body
    from evo.tools import file_interface

    tum = file_interface.read_tum_trajectory_file(str(tmp_path / "out" / "traj.tum"))
    np.testing.assert_allclose(tum.positions_xyz, df[["x_m", "y_m", "z_m"]], atol=1e-8)
    # the summary on stderr
    assert "31 nodes" in r.stderr and "LM iterations" in r.stderr


def test_quiet_prints_nothing_and_verbose_more(fig8_dir, tmp_path):
    r = run("-q", "fuse", fig8_dir, "-o", tmp_path / "t.csv")
    assert r.exit_code == 0 and r.stderr == "" and r.stdout == ""
    r = run("fuse", "-v", fig8_dir, "-o", tmp_path / "t2.csv")
    assert "stage seconds" in r.stderr


def test_single_sensor_baselines(fig8_dir, tmp_path):
    """Fig. 8 with the paper's factor (the camera's scale as an independent measurement): the
    fused along-track variance below both baselines; with the default (the scale counted
    once) it is the sonar's, at most the camera-only one."""
    paper = Path(__file__).parents[1] / "sample_data" / "paper.toml"
    for config in (paper, None):
        covs = {}
        for sensors in ("sonar", "camera", "sonar,camera"):
            out = tmp_path / f"{sensors}.csv"
            opts = ["--config", paper] if config else []
            r = run("fuse", fig8_dir, "-o", out, "--sensors", sensors, "--overwrite", *opts)
            assert r.exit_code == 0
            covs[sensors] = pd.read_csv(out)["cov_xx"].to_numpy()
        fused = covs["sonar,camera"][1:]
        if config:
            assert np.all(fused < covs["sonar"][1:]) and np.all(fused < covs["camera"][1:])
        else:  # the camera-only run's variance is the sonar's while both are robust
            np.testing.assert_allclose(fused, covs["sonar"][1:], rtol=1e-3)
            assert np.all(fused <= covs["camera"][1:] * (1 + 1e-6))
            assert fused[-1] < 0.95 * covs["camera"][-1]


def test_show_config_round_trips_as_config(tmp_path):
    r = run("fuse", "--show-config")
    assert r.exit_code == 0 and "[fuse]" in r.stdout and "inlier_threshold = 200" in r.stdout
    cfg = tmp_path / "c.toml"
    cfg.write_text(r.stdout.replace("inlier_threshold = 200", "inlier_threshold = 150"))
    r2 = run("fuse", "--config", cfg, "--show-config")
    assert r2.exit_code == 0 and "inlier_threshold = 150" in r2.stdout


@pytest.mark.parametrize(
    "toml, message",
    [
        ("[fuse]\nscale_gaurd = 0.2\n", "unknown config key 'fuse.scale_gaurd'"),
        ("[fuse.noise]\ninlier_threshold = 'many'\n",
         "'fuse.noise.inlier_threshold' must be an integer"),
        ("[fuse.noise]\nsonar_trans_var_min = -1.0\n",
         "'fuse.noise.sonar_trans_var_min' = -1.0 is out of range"),
        ("[fusion]\n", "unknown config table 'fusion'"),
        ("[fuse\n", "not valid TOML"),
    ],
)  # fmt: skip
def test_bad_config_is_rejected_naming_the_key(tmp_path, fig8_dir, toml, message):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(toml)
    r = run("fuse", fig8_dir, "-o", tmp_path / "t.csv", "--config", cfg)
    assert r.exit_code == 1
    assert message in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "t.csv").exists()


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: (d / "sonar_estimates.csv").unlink(), "sonar_estimates.csv: file not found"),
        (lambda d: (d / "camera_estimates.csv").write_text("t0,t1,ux\n"), "missing column"),
        (lambda d: (d / "sonar_estimates.csv").write_text(
            "t0,t1,dx_m,dy_m,dyaw_deg,inliers\n0,1,nan,0,0,300\n"), "line 2: column dx_m"),
        (lambda d: (d / "sonar_estimates.csv").write_text(
            "t0,t1,dx_m,dy_m,dyaw_deg,inliers\n1,0.5,0.1,0,0,300\n"), "line 2: t1 ≤ t0"),
    ],
)  # fmt: skip
def test_bad_estimates_one_line_error_exit_1(fig8_dir, tmp_path, mutate, message):
    mutate(fig8_dir)
    out = tmp_path / "t.csv"
    r = run("fuse", fig8_dir, "-o", out)
    assert r.exit_code == 1
    assert message in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert not out.exists()


def test_debug_shows_the_traceback(tmp_path):
    r = CliRunner().invoke(cli, ["--debug", "fuse", str(tmp_path / "nope"), "-o", "t.csv"])
    assert r.exit_code != 0 and r.exception is not None
    assert "estimates folder not found" in str(r.exception)


def test_missing_folder_and_bad_sensors(tmp_path):
    r = run("fuse", tmp_path / "nope", "-o", tmp_path / "t.csv")
    assert r.exit_code == 1 and "estimates folder not found" in r.stderr
    r = CliRunner().invoke(cli, ["fuse", str(tmp_path), "--sensors", "lidar"])
    assert r.exit_code == 2 and "--sensors" in r.stderr


def test_existing_output_needs_overwrite(fig8_dir, tmp_path):
    out = tmp_path / "t.csv"
    assert run("fuse", fig8_dir, "-o", out).exit_code == 0
    before = out.read_bytes()
    r = run("fuse", fig8_dir, "-o", out)
    assert r.exit_code == 1 and "--overwrite" in r.stderr
    assert out.read_bytes() == before
    assert run("fuse", fig8_dir, "-o", out, "--overwrite").exit_code == 0


def test_help_is_instant_without_heavy_imports():
    import subprocess
    import sys

    code = (
        "import sys; from uwfuse.cli.main import cli\n"
        "try:\n    cli(['fuse', '--help'])\nexcept SystemExit:\n    pass\n"
        "heavy = [m for m in ('gtsam', 'cv2', 'pandas', 'matplotlib') if m in sys.modules]\n"
        "print('HEAVY', heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "HEAVY []" in out.stdout
