"""The vehicle's own navigation sensors (issue 21, first slice): depth and attitude from the
simulator, through the readers (folder CSV and ROS 2 MCAP, frames converted at the boundary)
into the factor graph, against ground truth.

The fusion tests print their table (``pytest -s``). The fast one fuses estimate tables made
from the simulator's path; the slow one runs the whole pipeline on rendered dives."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

from tests.helpers.nav_dive import DEPTH_SD, path_dive
from uwfuse.fuse import fuse_estimates
from uwfuse.fuse.config import FuseConfig
from uwfuse.geometry import rpy_to_matrix_batch
from uwfuse.io.nav_inputs import (
    AttitudeSamples,
    DepthSamples,
    read_attitude,
    read_depth,
    write_attitude,
    write_depth,
)
from uwfuse.pipeline import run_sets, with_start_pose
from uwfuse.sim.config import SimConfig
from uwfuse.sim.navsensors import nav_samples
from uwfuse.sim.vehicle import VehiclePath

# ----------------------------------------------------------------------------- files, frames


def test_nav_csv_round_trip_and_bad_rows(tmp_path: Path) -> None:
    t = 1_700_000_000_000_000_000 + np.arange(3) * 100_000_001
    d = DepthSamples(t, np.array([5.0, 5.1, 5.25]), np.full(3, 0.03))
    write_depth(tmp_path / "depth.csv", d)
    back = read_depth(tmp_path / "depth.csv")
    assert (back.t_ns == t).all()  # exact ns through %.9f text
    assert np.allclose(back.depth_m, d.depth_m) and np.allclose(back.sigma_m, 0.03)
    a = AttitudeSamples(t, np.radians([1.0, 2.0, 3.0]), np.radians([-1.0, 0.5, 0.0]))
    write_attitude(tmp_path / "attitude.csv", a)
    assert (tmp_path / "attitude.csv").read_text().splitlines()[0] == "t,roll_deg,pitch_deg"
    back_a = read_attitude(tmp_path / "attitude.csv")
    assert np.allclose(np.degrees(back_a.roll_rad), [1, 2, 3]) and back_a.yaw_rad is None
    from uwfuse.errors import InputError

    (tmp_path / "bad.csv").write_text("t,depth_m\n1.0,2.0\n0.5,2.1\n")
    with pytest.raises(InputError, match="line 3: time does not increase"):
        read_depth(tmp_path / "bad.csv")
    (tmp_path / "bad.csv").write_text("t,roll_deg,pitch_deg\n1.0,nan,0\n")
    with pytest.raises(InputError, match="line 2"):
        read_attitude(tmp_path / "bad.csv")


def test_imu_frames_enu_flu_to_ned_frd() -> None:
    """REP 103 → uwfuse: heading east, 10° starboard down, 5° nose up in NED/FRD is, in
    ENU/FLU, heading 0 (x east), roll +10° (left side up), pitch −5° (FLU's y points left)."""
    from uwfuse.io.nav_messages import enu_flu_from_ned_frd, ned_frd_from_enu_flu

    ned = rpy_to_matrix_batch(np.radians([[10.0, 5.0, 90.0]]))
    enu = rpy_to_matrix_batch(np.radians([[10.0, -5.0, 0.0]]))
    assert np.allclose(enu_flu_from_ned_frd(ned), enu, atol=1e-12)
    assert np.allclose(ned_frd_from_enu_flu(enu), ned, atol=1e-12)


def test_mcap_nav_topics_read_back_as_written(tmp_path: Path) -> None:
    """FluidPressure → depth with the reader's density and surface pressure; Imu (ENU/FLU)
    → roll/pitch in NED/FRD; a heading variance of 1e6 reads as no heading; inspect marks
    both topics used."""
    from uwfuse.io.config import InputConfig
    from uwfuse.io.mcap_reader import McapSource
    from uwfuse.io.mcap_writer import McapMissionWriter
    from uwfuse.sim.navsensors import NavMcapStream

    cfg = SimConfig(duration_s=3.0, seed=1)
    nav = nav_samples(cfg, VehiclePath(cfg))
    p = tmp_path / "nav.mcap"
    with open(p, "wb") as fh:
        w = McapMissionWriter(fh)
        NavMcapStream(cfg, nav, w).flush()
        w.close()
    src = McapSource(p, InputConfig())
    back = src.navigation()
    assert back.depth is not None and back.attitude is not None
    assert (back.depth.t_ns == nav.depth.t_ns).all()
    assert np.abs(back.depth.depth_m - nav.depth.depth_m).max() < 1e-9
    assert np.allclose(back.depth.sigma_m, DEPTH_SD)
    assert np.abs(back.attitude.roll_rad - nav.attitude.roll_rad).max() < 1e-9
    assert np.abs(back.attitude.pitch_rad - nav.attitude.pitch_rad).max() < 1e-9
    assert back.attitude.yaw_rad is None
    used = {s.kind: s.name for s in src.streams() if s.used}
    assert used == {"depth": "/depth/pressure", "attitude": "/imu/data",
                    "dvl": "/dvl/twist", "ins": "/ins/odometry"}  # fmt: skip


def test_sim_nav_sensors_have_their_stated_noise() -> None:
    """Depth: white σ = 0.01 % of 300 m; AHRS: white 0.1° (from differences) over a bias of
    σ 0.2°; heading off; the same seed, the same samples."""
    cfg = SimConfig(duration_s=600.0, seed=0)
    path = VehiclePath(cfg)
    nav = nav_samples(cfg, path)
    d, a = nav.depth, nav.attitude
    t = (d.t_ns - d.t_ns[0]) * 1e-9
    err = d.depth_m - path.pose(t)[0][:, 2]
    assert len(d) == 6000 and abs(np.std(err) / DEPTH_SD - 1) < 0.05
    assert abs(np.mean(err)) < 3 * DEPTH_SD / np.sqrt(len(d))
    ta = (a.t_ns - a.t_ns[0]) * 1e-9
    e_roll = a.roll_rad - path.pose(ta)[1][:, 0]
    white = np.degrees(np.std(np.diff(e_roll)) / np.sqrt(2))
    assert len(a) == 12000 and abs(white / 0.1 - 1) < 0.05 and a.yaw_rad is None
    total = np.degrees(np.std(e_roll))
    assert 0.1 < total < 0.4  # white 0.1° and a 0.2° bias over a 600 s dive (τ 300 s)
    again = nav_samples(cfg, path)
    assert (again.depth.depth_m == d.depth_m).all()


# ----------------------------------------------------------------------------- fusion


def _errors(traj, t, pos, rpy) -> dict[str, float]:
    from uwfuse.evaluate.metrics import path_lengths

    p = traj.positions_xyz
    assert np.allclose(traj.t, t)
    dz = p[:, 2] - pos[:, 2]
    L = float(path_lengths(pos)[-1])
    rp = np.degrees(traj.orientations_rpy[:, :2] - rpy[:, :2])
    return {
        "drift_pct": 100 * float(np.linalg.norm(p[-1] - pos[-1])) / L,
        "depth_err_max_m": float(np.abs(dz).max()),
        "depth_sd_max_m": float(np.sqrt(traj.position_cov_world[:, 2, 2]).max()),
        "roll_pitch_err_max_deg": float(np.abs(rp).max()),
    }


def _table(rows: dict[str, dict[str, float]], title: str) -> str:
    out = io.StringIO()
    out.write(f"\n{title}\n{'run':28s} {'drift %':>8s} {'|dz| max':>9s} {'σz max':>9s}")
    out.write(f" {'|droll,dpitch| max °':>20s}\n")
    for name, r in rows.items():
        out.write(
            f"{name:28s} {r['drift_pct']:8.2f} {r['depth_err_max_m']:9.4f} "
            f"{r['depth_sd_max_m']:9.4g} {r['roll_pitch_err_max_deg']:20.3f}\n"
        )
    return out.getvalue()


@pytest.mark.parametrize("scenario", ["nominal", "turns"])
@pytest.mark.parametrize("seed", [0, 1])
def test_depth_and_attitude_in_the_graph(scenario: str, seed: int) -> None:
    """20 s dive from the simulator's path, start pose known: every run with depth has its
    depth within 3 σ of the sensor; sonar-only with depth and attitude has its depth σ at
    most the sensor's; the paper's pair drifts less with them than without, and less than the
    sonar with them. (Here the camera's scale is the sonar's, 5 % short, in the pair and in
    camera-only alike, so the two drift alike: the ordering of fused and camera-only with
    depth and attitude is the rendered dives' test below.)"""
    cfg = SimConfig(duration_s=20.0, seed=seed, scenario=scenario)
    sonar, camera, nav, t, pos, rpy = path_dive(cfg)
    fcfg = with_start_pose(FuseConfig(), (*pos[0], *np.degrees(rpy[0])))
    sets = run_sets(("sonar", "camera", "depth", "attitude"))
    assert set(sets) == {"fused", "sonar", "camera", "sonar+camera",
                         "sonar+depth+attitude", "camera+depth+attitude"}  # fmt: skip
    rows = {}
    for name, sensors in sets.items():
        res = fuse_estimates(sonar, camera, fcfg, sensors=sensors, nav=nav)
        assert res.sensors == sensors
        rows[name] = _errors(res.trajectory, t, pos, rpy)
    print(_table(rows, f"{scenario}, seed {seed}, 20 s, from the path (depth σ {DEPTH_SD} m)"))
    for name in ("fused", "sonar+depth+attitude", "camera+depth+attitude"):
        assert rows[name]["depth_err_max_m"] <= 3 * DEPTH_SD, name
        assert rows[name]["roll_pitch_err_max_deg"] < 1.0, name
    assert rows["sonar+depth+attitude"]["depth_sd_max_m"] <= DEPTH_SD * (1 + 1e-6)
    assert rows["sonar"]["depth_sd_max_m"] > 100  # without it: unobserved
    fused = rows["fused"]["drift_pct"]
    assert fused < rows["sonar+camera"]["drift_pct"]
    assert fused < rows["sonar+depth+attitude"]["drift_pct"]


@pytest.mark.parametrize("scenario", ["nominal", "turns"])
def test_sonar_with_depth_and_attitude_horizontal_covariance_is_its_noise_models(
    scenario: str,
) -> None:
    """Sonar-only with depth and attitude (nodes at the sonar pings): the final node's
    horizontal covariance is what the sonar's noise model (Table I at its 300 inliers: x, y
    and yaw per pair) propagates along the dive, computed here independently as a planar
    dead-reckoning to first order: x_{k+1} = x_k + R_k (Δx, Δy, 0) with R_k the node's
    attitude (the AHRS's tilt) and the heading turned by Δψ about the body's z."""
    from uwfuse.io.estimates import CameraEstimates

    cfg = SimConfig(duration_s=20.0, seed=0, scenario=scenario)
    sonar, _, nav, t, pos, rpy = path_dive(cfg)
    none = CameraEstimates(np.zeros(0), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)),
                           np.zeros(0, dtype=int))  # fmt: skip
    fcfg = with_start_pose(FuseConfig(), (*pos[0], *np.degrees(rpy[0])))
    sensors = ("sonar", "depth", "attitude")
    traj = fuse_estimates(sonar, none, fcfg, sensors=sensors, nav=nav).trajectory
    assert len(traj.t) == len(sonar) + 1
    nz = fcfg.noise
    Q = np.diag([nz.sonar_trans_var_min, nz.sonar_trans_var_min, nz.sonar_rot_var_min])
    P = np.diag([fcfg.prior.trans_var, fcfg.prior.trans_var, fcfg.prior.rot_var])
    R = rpy_to_matrix_batch(traj.orientations_rpy)  # world ← body at each node
    for k, (dx, dy) in enumerate(sonar.dxy_m):
        step = R[k, :, :2] @ (dx, dy)  # the step in the world, the body tilted by the AHRS
        F = np.array([[1.0, 0.0, -step[1]], [0.0, 1.0, step[0]], [0.0, 0.0, 1.0]])
        G = np.zeros((3, 3))
        G[:2, :2] = R[k, :2, :2]  # the body's x, y noise onto the world's
        G[2, 2] = R[k, 2, 2]  # a yaw about the tilted body z turns the heading by cos(tilt)
        P = F @ P @ F.T + G @ Q @ G.T
    got = traj.position_cov_world[-1, :2, :2]
    want = P[:2, :2]
    print(f"{scenario}: final σ_xy graph {np.sqrt(np.linalg.eigvalsh(got))} m, "
          f"propagated {np.sqrt(np.linalg.eigvalsh(want))} m")  # fmt: skip
    sd_got, sd_want = np.sqrt(np.linalg.eigvalsh(got)), np.sqrt(np.linalg.eigvalsh(want))
    assert sd_want.max() > 0.2  # grown far past one pair's 1 cm
    # within 5 % in σ: first order, and the tilt's coupling of a yaw into roll and pitch
    # (which the AHRS then holds) left out (nominal 0.7 %, turns 3.5 %)
    assert np.allclose(sd_got, sd_want, rtol=0.05)
    assert np.allclose(got, want, atol=0.1 * np.abs(want).max())
    # and it grows with the dive: at half the dive the larger σ is below the final one's half
    half = traj.position_cov_world[len(traj.t) // 2, :2, :2]
    assert np.sqrt(np.linalg.eigvalsh(half)).max() < 0.6 * np.sqrt(np.linalg.eigvalsh(got)).max()


def test_fuse_cli_sensors_and_missing_nav(tmp_path: Path) -> None:
    """``fuse --sensors`` takes the navigation sensors; one named but absent is an error, the
    config's default leaves it out; a table the folder has enters the graph."""
    from click.testing import CliRunner

    from uwfuse.cli.main import cli
    from uwfuse.io.estimates import write_camera_estimates, write_sonar_estimates
    from uwfuse.io.nav_inputs import write_nav_dir

    cfg = SimConfig(duration_s=4.0, seed=0)
    sonar, camera, nav, *_ = path_dive(cfg)
    est = tmp_path / "est"
    est.mkdir()
    write_sonar_estimates(est / "sonar_estimates.csv", sonar)
    write_camera_estimates(est / "camera_estimates.csv", camera)
    run = CliRunner().invoke
    r = run(cli, ["fuse", str(est), "-o", str(tmp_path / "a.csv"), "--sensors", "sonar,depth"])
    assert r.exit_code == 1 and "depth.csv" in r.output, r.output
    r = run(cli, ["fuse", str(est), "-o", str(tmp_path / "b.csv"), "--sensors", "depth"])
    assert r.exit_code == 2
    r = run(cli, ["fuse", str(est), "-o", str(tmp_path / "c.csv")])
    assert r.exit_code == 0, r.output
    write_nav_dir(est, nav)
    r = run(cli, ["fuse", str(est), "-o", str(tmp_path / "d.csv"), "--sensors", "sonar,depth"])
    assert r.exit_code == 0, r.output
    from uwfuse.io.trajectory import read_trajectory

    no_nav = read_trajectory(tmp_path / "c.csv", tmp_path / "c_cov.npy")
    with_depth = read_trajectory(tmp_path / "d.csv", tmp_path / "d_cov.npy")
    sd_z = np.sqrt(with_depth.position_cov_world[:, 2, 2])
    assert sd_z.max() <= DEPTH_SD * (1 + 1e-6)  # sonar and depth: each node its depth's σ
    assert sd_z[-1] < np.sqrt(no_nav.position_cov_world[-1, 2, 2])  # the pair's z grows
    assert not np.allclose(no_nav.positions_xyz[:, 2], with_depth.positions_xyz[:, 2])


# ----------------------------------------------------------------------------- whole pipeline


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["nominal", "turns"])
@pytest.mark.parametrize("seed", [0, 1])
def test_run_with_depth_and_attitude(tmp_path: Path, scenario: str, seed: int) -> None:
    """Rendered 20 s dive at 320×240 through ``uwfuse run``: the table of every run in
    metrics.json; depth within 3 σ of the sensor in every run with depth; sonar-only with
    depth and attitude has its depth σ at most the sensor's; fused drifts least of the runs
    with depth and attitude."""
    from uwfuse.io.trajectory import read_ground_truth, read_trajectory
    from uwfuse.pipeline import run_mission
    from uwfuse.sim.mission import simulate

    # depth and attitude only: the DVL and the INS are tests/test_dvl.py's
    cfg = SimConfig(duration_s=20.0, seed=seed, scenario=scenario).replace(
        camera={"width": 320, "height": 240}, dvl={"enabled": False}, ins={"enabled": False}
    )
    dive = tmp_path / "dive"
    simulate(cfg, dive, formats=("folder",), workers=2)
    run = tmp_path / "run"
    run_mission(dive, run, workers=2)
    m = json.loads((run / "metrics.json").read_text())
    gt = read_ground_truth(run / "ground_truth.csv")
    folders = {"fused": run, "sonar_only": run / "baselines/sonar",
               "camera_only": run / "baselines/camera"}  # fmt: skip
    folders |= {k: run / "baselines" / k for k in m["trajectories"] if "+" in k}
    rows = {}
    for name, folder in folders.items():
        tr = read_trajectory(folder / "trajectory.csv", folder / "trajectory_cov.npy")
        i = np.clip(np.searchsorted(gt.t, tr.t - 1e-6), 0, len(gt.t) - 1)  # same frame times
        assert np.abs(gt.t[i] - tr.t).max() < 1e-6
        e = _errors(tr, gt.t[i], gt.positions_xyz[i], gt.orientations_rpy[i])
        e["drift_pct"] = m["trajectories"][name]["evaluation"]["drift"]["final_pct"]
        rows[name] = e
    print(_table(rows, f"uwfuse run: {scenario}, seed {seed}, 20 s, 320×240"))
    assert m["sensors"]["fused"] == ["sonar", "camera", "depth", "attitude"]
    for name in ("fused", "sonar+depth+attitude", "camera+depth+attitude"):
        assert rows[name]["depth_err_max_m"] <= 3 * DEPTH_SD, name
    assert rows["sonar+depth+attitude"]["depth_sd_max_m"] <= DEPTH_SD * (1 + 1e-6)
    fused = rows["fused"]["drift_pct"]
    assert fused < rows["camera+depth+attitude"]["drift_pct"]
    assert fused < rows["sonar+depth+attitude"]["drift_pct"]


def test_estimate_copies_the_nav_samples(tmp_path: Path) -> None:
    """``estimate`` writes the input's depth and attitude into the estimates folder (from the
    MCAP's FluidPressure / Imu as from the folder's CSVs), and removes a stale table when the
    input has none."""
    import shutil

    from click.testing import CliRunner

    from tests.helpers.missions import tiny_mission
    from uwfuse.cli.main import cli

    dive = tiny_mission(tmp_path / "dive", duration_s=1.0)
    ref_d, ref_a = read_depth(dive / "depth.csv"), read_attitude(dive / "attitude.csv")
    for name, inp in (("mcap", dive / "mission.mcap"), ("folder", dive)):
        out = tmp_path / name
        r = CliRunner().invoke(cli, ["estimate", str(inp), "-o", str(out), "-q"])
        assert r.exit_code == 0, r.output
        d, a = read_depth(out / "depth.csv"), read_attitude(out / "attitude.csv")
        assert (d.t_ns == ref_d.t_ns).all() and np.abs(d.depth_m - ref_d.depth_m).max() < 2e-6
        assert np.allclose(d.sigma_m, DEPTH_SD)
        assert (a.t_ns == ref_a.t_ns).all()
        assert np.degrees(np.abs(a.pitch_rad - ref_a.pitch_rad)).max() < 2e-6
    bare = tmp_path / "bare"
    shutil.copytree(dive, bare, ignore=shutil.ignore_patterns("*.mcap", "depth.csv", "attitude*"))
    out = tmp_path / "folder"
    r = CliRunner().invoke(cli, ["estimate", str(bare), "-o", str(out), "-q", "--overwrite"])
    assert r.exit_code == 0, r.output
    assert not (out / "depth.csv").exists() and not (out / "attitude.csv").exists()


def test_attitude_bias_is_counted_once_per_correlation_time() -> None:
    """``[fuse.attitude] bias_sigma_deg``: the samples share the AHRS's slow bias, so the 600
    attitude factors of a 20 s dive, tied together by the calibrated table's camera rotations
    (0.03° a pair, with their own rate bias), leave the final roll σ at least the bias
    (measured 0.56°), not below it as when each sample is independent (0.124°)."""
    import dataclasses

    from uwfuse.config import stage_config
    from uwfuse.fuse.noise import factors_sharing_a_bias

    assert factors_sharing_a_bias(np.arange(0, 20, 0.1), 300.0) == 200  # all of them
    assert factors_sharing_a_bias(np.arange(0, 2000, 0.1), 300.0) == pytest.approx(3000)
    cfg = SimConfig(duration_s=20.0, seed=0, scenario="nominal")
    sonar, camera, nav, t, pos, rpy = path_dive(cfg)
    table = Path(__file__).parents[1] / "sample_data" / "calibrated_320x240.toml"
    fcfg = dataclasses.replace(FuseConfig(), noise=stage_config(table, "fuse").noise)
    fcfg = with_start_pose(fcfg, (*pos[0], *np.degrees(rpy[0])))
    sensors = ("sonar", "camera", "depth", "attitude")
    sd, err = {}, {}
    for bias in (0.0, 0.2):
        att = dataclasses.replace(fcfg.attitude, bias_sigma_deg=bias)
        traj = fuse_estimates(sonar, camera, dataclasses.replace(fcfg, attitude=att),
                              sensors=sensors, nav=nav).trajectory  # fmt: skip
        sd[bias] = float(np.degrees(np.sqrt(traj.cov6[-1, 0, 0])))  # roll (Pose3 tangent x)
        err[bias] = float(np.degrees(abs(traj.orientations_rpy[-1, 0] - rpy[-1, 0])))
    print(f"final roll σ {sd[0.0]:.4f}° → {sd[0.2]:.4f}°, error {err[0.0]:.4f}° → {err[0.2]:.4f}°")
    assert sd[0.0] < 0.2
    assert 0.2 <= sd[0.2] < 1.0
    assert err[0.2] <= 3 * sd[0.2]
