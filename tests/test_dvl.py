"""The vehicle's DVL and INS solution (issue 21, second slice): the simulator's DVL and the
INS dead-reckoned from it, through the readers (folder CSV and ROS 2 MCAP, FLU/ENU converted
at the boundary) into the factor graph and the ``ins`` baseline, against ground truth.

The fusion tests print their table (``pytest -s``). The fast one fuses estimate tables made
from the simulator's path; the slow one runs ``uwfuse run`` on rendered dives."""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path

import numpy as np
import pytest

from tests.helpers.nav_dive import path_dive
from uwfuse.errors import InputError
from uwfuse.evaluate.ins_baseline import ins_trajectory
from uwfuse.fuse import fuse_estimates
from uwfuse.fuse.config import FuseConfig
from uwfuse.io.nav_inputs import (
    DvlSamples,
    InsSamples,
    read_dvl,
    read_ins,
    write_dvl,
    write_ins,
)
from uwfuse.pipeline import run_sets, with_start_pose
from uwfuse.sim.config import SimConfig
from uwfuse.sim.navsensors import body_velocity, nav_samples
from uwfuse.sim.scenarios import outage_windows
from uwfuse.sim.vehicle import VehiclePath

ALL = ("sonar", "camera", "depth", "attitude", "dvl", "ins")


# ----------------------------------------------------------------------------- files, frames


def test_dvl_and_nav_csv_round_trip_and_bad_rows(tmp_path: Path) -> None:
    t = 1_700_000_000_000_000_000 + np.arange(4) * 200_000_000
    v = np.array([[0.5, -0.01, 0.02], [0.51, 0.0, 0.0], [np.nan] * 3, [0.49, 0.01, -0.02]])
    d = DvlSamples(t, v, np.array([True, True, False, True]))
    write_dvl(tmp_path / "dvl.csv", d)
    lines = (tmp_path / "dvl.csv").read_text().splitlines()
    assert lines[0] == "t,vx_mps,vy_mps,vz_mps,valid" and lines[3].endswith(",,,0")
    back = read_dvl(tmp_path / "dvl.csv")
    assert (back.t_ns == t).all() and (back.valid == d.valid).all()
    assert np.allclose(back.v_mps[d.valid], v[d.valid], atol=1e-6)
    s = InsSamples(t, np.arange(12.0).reshape(4, 3), np.radians(np.full((4, 3), 10.0)))
    write_ins(tmp_path / "nav.csv", s)
    assert (
        (tmp_path / "nav.csv").read_text().startswith("t,x_m,y_m,z_m,roll_deg,pitch_deg,yaw_deg\n")
    )
    back_s = read_ins(tmp_path / "nav.csv")
    assert np.allclose(back_s.positions_xyz, s.positions_xyz)
    assert np.allclose(back_s.rpy_rad, s.rpy_rad, atol=1e-8)
    bad = tmp_path / "bad.csv"
    bad.write_text("t,vx_mps,vy_mps,vz_mps,valid\n1.0,0.1,0.2,0.3,1\n1.2,,,,1\n")
    with pytest.raises(InputError, match="line 3"):
        read_dvl(bad)
    bad.write_text("t,vx_mps,vy_mps,vz_mps,valid\n1.0,0.1,0.2,0.3,2\n")
    with pytest.raises(InputError, match="valid"):
        read_dvl(bad)


def test_mcap_dvl_and_ins_read_back_as_written(tmp_path: Path) -> None:
    """TwistWithCovarianceStamped (body FLU) → FRD velocity with its lock; Odometry (FLU in
    ENU) → the INS pose in NED/FRD."""
    from uwfuse.io.config import InputConfig
    from uwfuse.io.mcap_reader import McapSource
    from uwfuse.io.mcap_writer import McapMissionWriter
    from uwfuse.sim.navsensors import NavMcapStream

    cfg = SimConfig(duration_s=10.0, seed=1, scenario="dvl_outages")
    nav = nav_samples(cfg, VehiclePath(cfg), windows=outage_windows(cfg))
    p = tmp_path / "nav.mcap"
    with open(p, "wb") as fh:
        w = McapMissionWriter(fh)
        NavMcapStream(cfg, nav, w).flush()
        w.close()
    back = McapSource(p, InputConfig()).navigation()
    assert back.dvl is not None and back.ins is not None
    assert (back.dvl.t_ns == nav.dvl.t_ns).all() and (back.dvl.valid == nav.dvl.valid).all()
    ok = nav.dvl.valid
    assert 0 < ok.sum() < len(ok)
    assert np.abs(back.dvl.v_mps[ok] - nav.dvl.v_mps[ok]).max() < 1e-12
    assert np.isnan(back.dvl.v_mps[~ok]).all()
    assert (back.ins.t_ns == nav.ins.t_ns).all()
    assert np.abs(back.ins.positions_xyz - nav.ins.positions_xyz).max() < 1e-9
    d = np.angle(np.exp(1j * (back.ins.rpy_rad - nav.ins.rpy_rad)))
    assert np.abs(d).max() < 1e-9


def _rot(axis: str, deg: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler(axis, deg, degrees=True).as_matrix()
    return T


@pytest.mark.parametrize("form", ["mcap", "db3"])
def test_dvl_messages_read_back_in_body_frd(tmp_path: Path, form: str) -> None:
    """``marine_acoustic_msgs/msg/Dvl`` from an independent writer, in four frames:
    ``dvl_up`` looking up at the ice and yawed 45° and ``dvl_link`` looking down and yawed
    −30° (both only from /tf_static), ``dvl_frd`` and ``sensor_dvl`` with no transform (by
    name: FRD, else FLU, warned) → body FRD velocities; lock only for a bottom track with
    ≥ 3 good beams and a finite velocity. ``db3``: a rosbag2 recording whose message
    definitions are deleted (Dvl from uwfuse's msgdefs)."""
    import sqlite3

    from tests.helpers.bags import write_rosbag2
    from tests.helpers.ros2_writer import write_dvl_mcap
    from uwfuse.io.sources import open_source

    up = _rot("z", 45.0)
    up[:3, 3] = [0.3, 0.0, 0.2]
    down = _rot("x", 180.0) @ _rot("z", -30.0)
    mounts = [("base_link", "dvl_up", up), ("base_link", "dvl_link", down)]
    F = np.diag([1.0, -1.0, -1.0])  # FLU ↔ FRD
    axes = {"dvl_up": F @ up[:3, :3], "dvl_link": F @ down[:3, :3], "dvl_frd": np.eye(3)}
    axes["sensor_dvl"] = F
    v = [(0.5, 0.12, -0.04), (0.31, -0.2, 0.07)]
    nan = (float("nan"),) * 3
    rows = [  # frame, velocity_mode, num_good_beams, velocity, valid
        ("dvl_up", 1, 4, v[0], True),
        ("dvl_up", 2, 4, v[0], False),  # water track
        ("dvl_up", 1, 2, v[1], False),
        ("dvl_up", 1, 3, v[1], True),
        ("dvl_up", 1, 4, nan, False),
        ("dvl_link", 1, 4, v[0], True),
        ("dvl_frd", 1, 4, v[1], True),
        ("dvl_frd", 2, 4, v[1], False),
        ("dvl_frd", 1, 2, v[0], False),
        ("dvl_frd", 1, 4, nan, False),
        ("sensor_dvl", 1, 3, v[0], True),
    ]
    t = 1_700_000_000_000_000_000 + np.arange(len(rows)) * 200_000_000
    reports = [(int(ti), f, m, g, vel) for ti, (f, m, g, vel, _) in zip(t, rows, strict=True)]
    path = write_dvl_mcap(tmp_path / "dvl.mcap", reports, mounts)
    if form == "db3":
        path = write_rosbag2(path, tmp_path / "dvl_db3")
        with sqlite3.connect(path / "dvl_db3.db3") as con:
            con.execute("DELETE FROM message_definitions")
    src = open_source(path)
    back = src.navigation().dvl
    assert back is not None and (back.t_ns == t).all()
    want_ok = np.array([r[4] for r in rows])
    assert (back.valid == want_ok).all() and want_ok.sum() == 5
    want = np.array([axes[f] @ np.array(vel) for f, _m, _g, vel, _ok in rows])
    assert np.abs(back.v_mps[want_ok] - want[want_ok]).max() < 1e-9
    assert np.isnan(back.v_mps[~want_ok]).all()
    assert np.abs(back.v_mps[0] - [0.26870058, -0.43840620, 0.04]).max() < 1e-8  # up, 45°
    assert list(src.warnings.items.get("dvl_frame_by_name", {})) == ["dvl_frd", "sensor_dvl"]
    (dvl,) = [s for s in src.streams() if s.kind == "dvl"]
    assert dvl.name == "/dvl/data" and dvl.message_type == "marine_acoustic_msgs/msg/Dvl"
    assert dvl.used and dvl.count == len(rows)


def test_twist_dvl_velocities_are_rotated_by_their_frames_mount(tmp_path: Path) -> None:
    """``geometry_msgs/msg/TwistWithCovarianceStamped`` from an independent writer: in
    ``dvl_link`` (yawed 30° and rolled 180° on its mount, /tf_static only) rotated into the
    body FRD; in ``base_link`` and in a frame with no transform (``dvl_bare``) the body's own
    FLU velocity, ``*_frd`` FRD; covariance[0] −1: no lock."""
    from tests.helpers.ros2_writer import write_twist_dvl_mcap
    from uwfuse.io.sources import open_source

    mount = _rot("x", 180.0) @ _rot("z", 30.0)
    mount[:3, 3] = [0.4, 0.0, -0.3]
    F = np.diag([1.0, -1.0, -1.0])  # FLU ↔ FRD
    axes = {"dvl_link": F @ mount[:3, :3], "base_link": F, "dvl_bare": F, "dvl_frd": np.eye(3)}
    v = (0.5, 0.12, -0.04)
    rows = [("dvl_link", v, True), ("dvl_link", v, False), ("base_link", v, True)]
    rows += [("dvl_bare", v, True), ("dvl_frd", v, True)]
    t = 1_700_000_000_000_000_000 + np.arange(len(rows)) * 200_000_000
    reports = [(int(ti), f, vel, ok) for ti, (f, vel, ok) in zip(t, rows, strict=True)]
    path = write_twist_dvl_mcap(
        tmp_path / "twist.mcap", reports, [("base_link", "dvl_link", mount)]
    )
    back = open_source(path).navigation().dvl
    assert back is not None and (back.t_ns == t).all()
    assert back.valid.tolist() == [True, False, True, True, True]
    want = np.array([axes[f] @ np.array(vel) for f, vel, _ok in rows])
    ok = back.valid
    assert np.abs(back.v_mps[ok] - want[ok]).max() < 1e-9
    # the mount's 30° yaw turns the forward 0.5 m/s: body x = 0.5 cos 30° − 0.12 sin 30°
    assert back.v_mps[0][0] == pytest.approx(0.5 * np.cos(np.pi / 6) - 0.12 * 0.5, abs=1e-9)
    assert np.isnan(back.v_mps[1]).all()


# ----------------------------------------------------------------------------- simulator


def test_sim_dvl_noise_scale_lock_and_streams() -> None:
    """DVL: body velocity × (1 + 0.5 %) + 3 mm/s white noise at 5 Hz; ``dvl_outages`` loses
    lock for ≥ 30 % of the dive in windows, and a range shorter than the vehicle's distance
    to the ice loses it everywhere; its stream leaves depth and AHRS samples unchanged."""
    cfg = SimConfig(duration_s=300.0, seed=0)
    path = VehiclePath(cfg)
    nav = nav_samples(cfg, path)
    d = nav.dvl
    t = (d.t_ns - d.t_ns[0]) * 1e-9
    v = body_velocity(path, t)
    assert len(d) == 1500 and d.valid.all()
    err = d.v_mps - v * 1.005
    assert abs(np.std(err) / 0.003 - 1) < 0.05
    fit = np.sum(d.v_mps[:, 0] * v[:, 0]) / np.sum(v[:, 0] ** 2)  # the scale, from surge
    assert abs(fit - 1.005) < 3e-4
    off = SimConfig(duration_s=300.0, seed=0).replace(dvl={"enabled": False})
    nav_off = nav_samples(off, path)
    assert nav_off.dvl is None and nav_off.ins is None
    assert (nav_off.depth.depth_m == nav.depth.depth_m).all()
    assert (nav_off.attitude.roll_rad == nav.attitude.roll_rad).all()
    out = SimConfig(duration_s=60.0, seed=0, scenario="dvl_outages")
    d_out = nav_samples(out, VehiclePath(out), windows=outage_windows(out)).dvl
    lost = 1 - d_out.valid.mean()
    assert 0.3 <= lost <= 0.45 and np.count_nonzero(np.diff(d_out.valid.astype(int)) == -1) == 2
    short = out.replace(dvl={"range_m": 0.5})
    assert not nav_samples(short, VehiclePath(short), lambda x, y: 0.0 * x).dvl.valid.any()


def test_sim_ins_holds_the_last_velocity_through_an_outage() -> None:
    """Through an outage the INS keeps moving on the last locked velocity, rotated by its
    attitude, and drifts more than in lock."""
    cfg = SimConfig(duration_s=20.0, seed=0, scenario="dvl_outages")
    path = VehiclePath(cfg)
    nav = nav_samples(cfg, path, windows=outage_windows(cfg))
    ins = nav.ins
    t = (ins.t_ns - ins.t_ns[0]) * 1e-9
    p_true = path.pose(t)[0]
    w = outage_windows(cfg)[0]
    inside = np.nonzero((t > w.start_s + 0.3) & (t < w.end_s - 0.3))[0]
    from uwfuse.geometry import rpy_to_matrix_batch

    lk = nav.dvl.locked()
    held = lk.v_mps[np.searchsorted(lk.t_ns, ins.t_ns[inside[0]]) - 1]  # the last locked
    R = rpy_to_matrix_batch(ins.rpy_rad[inside[:-1]])
    step = np.diff(ins.positions_xyz, axis=0)[inside[:-1], :2]
    assert np.abs(step - (R @ held)[:, :2] * 0.1).max() < 1e-12  # x, y on the held velocity
    e = np.linalg.norm(ins.positions_xyz[:, :2] - p_true[:, :2], axis=1)
    k0 = int(w.start_s * 10)
    assert e[k0] < 0.15 and e[-1] > 2 * e[k0]  # 0.09 m at the first outage, 0.23 m at the end


# ----------------------------------------------------------------------------- fusion


def _drift(traj, t_ns, pos) -> float:
    from uwfuse.evaluate.metrics import path_lengths

    i = np.searchsorted(t_ns, traj.t_ns[-1])
    return 100 * float(np.linalg.norm(traj.positions_xyz[-1] - pos[i])) / path_lengths(pos)[-1]


def _table(rows: dict[str, float], title: str) -> str:
    out = io.StringIO()
    out.write(f"\n{title}\n{'run':40s} {'drift %':>8s}\n")
    for name, r in rows.items():
        out.write(f"{name:40s} {r:8.3f}\n")
    return out.getvalue()


@pytest.mark.parametrize("scenario", ["nominal", "dvl_outages", "turns"])
def test_dvl_and_ins_in_the_graph(scenario: str) -> None:
    """20 s dive from the simulator's path (sonar 5 % short), start pose known: fused with
    every sensor drifts less than the INS and than the graph without the DVL; in
    ``dvl_outages`` the measured ratio to the INS is printed and bounded."""
    cfg = SimConfig(duration_s=20.0, seed=0, scenario=scenario)
    sonar, camera, nav, t, pos, rpy = path_dive(cfg)
    t_ns = np.round(t * 1e9).astype(np.int64)
    fcfg = with_start_pose(FuseConfig(), (*pos[0], *np.degrees(rpy[0])))
    rows = {}
    sets = run_sets(ALL)
    with_abs = {"sonar+depth+attitude", "camera+depth+attitude", "sonar+camera+depth+attitude"}
    assert with_abs <= set(sets)
    sets |= {"fused without dvl, ins": ("sonar", "camera", "depth", "attitude")}
    sets |= {"fused without ins": ("sonar", "camera", "depth", "attitude", "dvl")}
    for name, sensors in sets.items():
        res = fuse_estimates(sonar, camera, fcfg, sensors=sensors, nav=nav)
        assert res.sensors == sensors
        rows[name] = _drift(res.trajectory, t_ns, pos)
    ins = ins_trajectory(nav.ins, np.round(camera.t0 * 1e9).astype(np.int64))
    rows["ins"] = _drift(ins, t_ns, pos)
    ratio = rows["fused"] / rows["ins"]
    print(_table(rows, f"{scenario}, seed 0, 20 s, from the path; fused / ins = {ratio:.2f}"))
    assert rows["fused"] < rows["ins"]
    assert rows["fused"] < rows["fused without dvl, ins"]
    if scenario == "dvl_outages":
        assert ratio < 0.75  # the 0.5 not met here (measured 0.61)


# ----------------------------------------------------------------------------- whole pipeline


def _run_table(m: dict) -> tuple[dict[str, float], str]:
    rows = {k: v["evaluation"]["drift"]["final_pct"] for k, v in m["trajectories"].items()}
    return rows, _table(rows, "uwfuse run")


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["nominal", "dvl_outages"])
def test_run_with_dvl_and_ins(tmp_path: Path, scenario: str) -> None:
    """Rendered 20 s dive at 320×240, seed 0, through ``uwfuse run``: metrics.json names the
    ``ins`` baseline and the fused run's sensors; in ``dvl_outages`` fused drifts about half
    the INS; in lock (nominal) both are bounded by the DVL's scale error, and fused stays
    within half of it of the INS."""
    from uwfuse.pipeline import run_mission
    from uwfuse.sim.mission import simulate

    cfg = SimConfig(duration_s=20.0, seed=0, scenario=scenario).replace(
        camera={"width": 320, "height": 240}
    )
    dive = tmp_path / "dive"
    simulate(cfg, dive, formats=("folder",), workers=2)
    assert (dive / "dvl.csv").is_file() and (dive / "nav.csv").is_file()
    run = tmp_path / "run"
    run_mission(dive, run, workers=2)
    m = json.loads((run / "metrics.json").read_text())
    assert m["sensors"]["fused"] == list(ALL) and m["sensors"]["ins"] == ["ins"]
    assert (run / "baselines/ins/trajectory.csv").is_file()
    rows, table = _run_table(m)
    ratio = rows["fused"] / rows["ins"]
    print(table + f"{scenario}, seed 0, 20 s, 320×240: fused / ins = {ratio:.2f}\n")
    if scenario == "dvl_outages":  # the target 0.5 (measured 0.50)
        assert ratio <= 0.55
    else:  # in lock both carry the DVL's 0.5 % scale error (measured 0.30 vs 0.25 %)
        assert rows["fused"] <= rows["ins"] + 0.5 * SimConfig().dvl.scale_error * 100


def test_ins_increments_only_inside_the_solution() -> None:
    """A node after the INS solution's last sample gets no INS increment (a held sample would
    say "no motion"): on a turning dive whose solution stops 0.5 s before the camera, the last
    node's heading stays within 0.25° of the truth with the INS in the graph."""
    cfg = SimConfig(duration_s=6.0, seed=0, scenario="turns")
    sonar, camera, nav, t, pos, rpy = path_dive(cfg)
    ins = nav.ins
    cut = ins.window(None, int(round((t[-1] - 0.5) * 1e9)))
    nav = dataclasses.replace(nav, ins=cut)
    fcfg = with_start_pose(FuseConfig(), (*pos[0], *np.degrees(rpy[0])))
    res = fuse_estimates(sonar, camera, fcfg, sensors=("camera", "ins"), nav=nav)
    node_t = res.trajectory.t
    t_ins = cut.t_ns * 1e-9
    inside = int(((node_t >= t_ins[0]) & (node_t <= t_ins[-1])).sum())
    assert res.counts["ins_factors"] == inside - 1
    yaw_rate = np.degrees(abs(rpy[-1, 2] - rpy[-16, 2])) / 0.5
    d = np.degrees(res.trajectory.orientations_rpy[-1, 2] - rpy[-1, 2])
    print(f"turning {yaw_rate:.1f}°/s at the end: final heading error {d:.3f}°")
    assert yaw_rate > 1.0 and abs((d + 180) % 360 - 180) < 0.25  # 3.5° with held samples


@pytest.mark.parametrize("duration_s", [6.0, 20.0])
def test_ins_yaw_increments_hold_the_gyro_drift_once(duration_s: float) -> None:
    """The INS increments' yaw shares the gyro's rate bias b: over a dive of T ≤
    ``bias_time_s`` their variances sum to the drift (b·T)², not to the b²·T·τ of
    increments independent each at b·√(Δt·τ) (10× more over 60 s at τ = 600 s)."""
    import gtsam

    from uwfuse.fuse.nav_factors import add_ins_factors

    cfg = SimConfig(duration_s=duration_s, seed=0, scenario="nominal")
    sonar, camera, nav, t, pos, rpy = path_dive(cfg)
    fcfg = FuseConfig()
    graph = gtsam.NonlinearFactorGraph()
    counts = add_ins_factors(graph, lambda k: gtsam.symbol("x", k), t, nav, fcfg, ALL)
    sy = np.array([graph.at(i).noiseModel().sigmas()[2] for i in range(graph.size())])
    k0 = np.array([gtsam.Symbol(graph.at(i).keys()[0]).index() for i in range(graph.size())])
    span = float(np.sum(t[k0 + 1] - t[k0]))  # the intervals inside the INS solution
    b = np.radians(fcfg.ins.yaw_drift_deg_per_h) / 3600.0
    assert counts["ins_factors"] == graph.size() >= len(t) - 5
    print(f"{duration_s:.0f} s: summed yaw σ {np.degrees(np.sqrt(np.sum(sy**2))):.4f}° "
          f"against b·T {np.degrees(b * span):.4f}°")  # fmt: skip
    assert np.sqrt(np.sum(sy**2)) == pytest.approx(b * span, rel=0.02)
