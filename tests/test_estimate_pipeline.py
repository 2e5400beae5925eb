"""`uwfuse estimate` / `uwfuse inspect` end to end on small missions written here (folder and
MCAP), and on the real nav2 MCAP (no images)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from tests.helpers.camera_scene import R_BC, D, H, K, W, render, scene
from tests.helpers.mcap_messages import McapFixture, camera_info_msg, image_msg, sonar_msg
from tests.helpers.sonar_scene import polar_from_scene, sonar_moved, synthetic_floor
from uwfuse.cli.main import cli
from uwfuse.geometry import make_T, rpy_to_matrix
from uwfuse.io.config import InputConfig
from uwfuse.io.estimates import read_camera_estimates, read_sonar_estimates
from uwfuse.io.sources import open_source

N_CAM, FPS = 31, 30.0
N_SON, SON_DT = 7, 0.15
CAM_STEP = (0.04, 0.0, 0.0, 0.0, 0.0, 0.4)  # body step per camera frame: x, y, z, r, p, y (deg)
SON_STEP = (0.06, 0.01, 0.6)  # sonar step per ping: dx, dy (m), dyaw (deg)
RANGES = 0.6 + 4.8 * np.linspace(0, 1, 500) ** 1.1
BEARINGS = np.radians(np.linspace(-14, 14, 200))


def _cam_frames():
    X, vals = scene(seed=5)
    T_bc = make_T(R_BC, np.zeros(3))
    step = make_T(rpy_to_matrix(*np.radians(CAM_STEP[3:])), np.array(CAM_STEP[:3]))
    pose = np.eye(4)
    for i in range(N_CAM):
        yield i, int(round(1e9 + i * 1e9 / FPS)), render(X, vals, T_bc, pose)
        pose = pose @ step


def _son_frames():
    """Sonar pings of a made-up sonar texture moved by SON_STEP per ping (the plumbing under
    test needs known motion, not a real sonar's look: tests/test_estimate_sonar.py has the
    real ARIS fans)."""
    scene_img = cv2.GaussianBlur(synthetic_floor(5), (0, 0), 0.7)
    T = np.eye(3)
    dx, dy, yaw = SON_STEP
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    step = np.array([[c, -s, dx], [s, c, dy], [0, 0, 1]])
    for i in range(N_SON):
        x, y, th = T[0, 2], T[1, 2], math.atan2(T[1, 0], T[0, 0])
        img = polar_from_scene(sonar_moved(scene_img, x, y, th), RANGES, BEARINGS)
        yield i, int(round(1.02e9 + i * SON_DT * 1e9)), img
        T = T @ step


@pytest.fixture(scope="module")
def mission(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("mission")
    (root / "camera").mkdir()
    (root / "sonar").mkdir()
    with open(root / "camera" / "times.csv", "w") as fh:
        fh.write("file,t\n")
        for i, t, img in _cam_frames():
            cv2.imwrite(str(root / "camera" / f"{i:05d}.png"), img)
            fh.write(f"{i:05d}.png,{t / 1e9:.9f}\n")
    with open(root / "sonar" / "times.csv", "w") as fh:
        fh.write("file,t\n")
        for i, t, img in _son_frames():
            np.save(root / "sonar" / f"{i:05d}.npy", img)
            fh.write(f"{i:05d}.npy,{t / 1e9:.9f}\n")
    (root / "camera.yaml").write_text(
        f"fx: {K[0, 0]}\nfy: {K[1, 1]}\ncx: {K[0, 2]}\ncy: {K[1, 2]}\nwidth: {W}\nheight: {H}\n"
        f"distortion: {list(map(float, D))}\nT_body_sensor: [0, 0, 0, 90, 0, 90]\n"
    )
    (root / "sonar.yaml").write_text(
        f"range_min_m: 0.6\nrange_max_m: 5.4\nfov_deg: 28\nranges_m: {[float(r) for r in RANGES]}\n"
        "T_body_sensor: [0, 0, 0, 0, 0, 0]\n"
    )
    return root


@pytest.fixture(scope="module")
def mission_mcap(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("mcap") / "mission.mcap"
    f = McapFixture(p)
    f.write(
        "/camera/camera_info",
        "sensor_msgs/msg/CameraInfo",
        camera_info_msg(10**9, W, H, K, list(map(float, D))),
        10**9,
    )
    for _, t, img in _cam_frames():
        f.write("/camera/image_raw", "sensor_msgs/msg/Image", image_msg(t, img, "mono8"), t + 1000)
    for _, t, img in _son_frames():
        f.write(
            "/sonar/image",
            "marine_acoustic_msgs/msg/ProjectedSonarImage",
            sonar_msg(t, img.astype(np.uint16) * 200, RANGES, BEARINGS, 2),
            t + 1000,
        )
    f.metadata("uwfuse.camera", {"T_body_sensor": [0, 0, 0, 90, 0, 90]})
    f.metadata("uwfuse.sonar", {"T_body_sensor": [0, 0, 0, 0, 0, 0]})
    f.close()
    return p


def _rows(path: Path) -> list[list[str]]:
    with path.open() as fh:
        return list(csv.reader(fh))


def _check_estimates(out: Path) -> None:
    son = read_sonar_estimates(out / "sonar_estimates.csv")
    cam = read_camera_estimates(out / "camera_estimates.csv")
    assert len(son) == N_SON - 1 and len(cam) == N_CAM - 1
    assert (son.inliers > 100).all()
    np.testing.assert_allclose(
        son.dxy_m, np.tile(SON_STEP[:2], (N_SON - 1, 1)), atol=0.03 * math.hypot(*SON_STEP[:2])
    )
    np.testing.assert_allclose(np.degrees(son.dyaw_rad), SON_STEP[2], atol=0.2)
    ok = cam.inliers > 0
    assert ok.mean() > 0.9
    rot_err = np.abs(np.degrees(cam.drpy_rad[ok]) - np.array(CAM_STEP[3:]))
    print(
        "camera rotation error per pair, deg: median",
        np.median(rot_err, axis=0),
        "max",
        rot_err.max(axis=0),
    )
    assert np.median(rot_err) < 0.05 and rot_err.max() < 0.3
    ang = np.degrees(np.arccos(np.clip(cam.u[ok] @ np.array([1.0, 0, 0]), -1, 1)))
    assert np.median(ang) < 3.0


def test_folder_estimate_cli_and_workers_identical(mission: Path, tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("[estimate.camera]\nreset_period_s = 0.5\n")
    r1 = CliRunner().invoke(
        cli, ["estimate", str(mission), "-o", str(tmp_path / "w1"), "--config", str(cfg)]
    )
    assert r1.exit_code == 0, r1.output
    _check_estimates(tmp_path / "w1")
    r2 = CliRunner().invoke(
        cli,
        [
            "estimate",
            str(mission),
            "-o",
            str(tmp_path / "w2"),
            "--config",
            str(cfg),
            "--workers",
            "2",
        ],
    )
    assert r2.exit_code == 0, r2.output
    for name in ("sonar_estimates.csv", "camera_estimates.csv"):
        assert (tmp_path / "w1" / name).read_bytes() == (tmp_path / "w2" / name).read_bytes(), name
    man = json.loads((tmp_path / "w2" / "manifest.json").read_text())
    assert (
        man["counts"]["camera"]["pairs"] == N_CAM - 1
        and man["counts"]["sonar"]["pairs"] == N_SON - 1
    )
    assert man["config"]["camera"]["reset_period_s"] == 0.5 and man["workers"] == 2
    assert man["input"]["size_bytes"] > 0 and man["wall_time_s"] > 0
    for kind in ("camera", "sonar"):  # the mounts used (fuse takes the camera's lever arm)
        T = np.asarray(man["T_body_sensor"][kind])
        assert T.shape == (4, 4) and np.allclose(T[3], [0, 0, 0, 1])
    # outputs exist: refuse without --overwrite
    r3 = CliRunner().invoke(cli, ["estimate", str(mission), "-o", str(tmp_path / "w1")])
    assert r3.exit_code == 1 and "--overwrite" in r3.output


def test_start_end_window(mission: Path, tmp_path: Path) -> None:
    r = CliRunner().invoke(
        cli,
        ["estimate", str(mission), "-o", str(tmp_path / "o"), "--start", "0.3", "--end", "0.65"],
    )
    assert r.exit_code == 0, r.output
    cam = read_camera_estimates(tmp_path / "o" / "camera_estimates.csv")
    son = read_sonar_estimates(tmp_path / "o" / "sonar_estimates.csv")
    assert cam.t0.min() >= 1.3 - 1e-6 and cam.t1.max() < 1.65
    assert son.t0.min() >= 1.3 - 1e-6 and son.t1.max() < 1.65
    assert len(cam) == 10 and len(son) == 2  # sonar pings at 1.32, 1.47, 1.62 s


def test_mcap_and_folder_give_same_frames_and_estimates(
    mission: Path, mission_mcap: Path, tmp_path: Path
) -> None:
    a, b = open_source(mission, InputConfig()), open_source(mission_mcap, InputConfig())
    for fa, fb in zip(a.iter_camera(), b.iter_camera(), strict=True):
        assert fa.t_ns == fb.t_ns
        np.testing.assert_array_equal(fa.image, fb.image)
    for fa, fb in zip(a.iter_sonar(), b.iter_sonar(), strict=True):
        assert fa.t_ns == fb.t_ns
        np.testing.assert_array_equal(fa.image.astype(np.uint16) * 200, fb.image)
        np.testing.assert_allclose(fa.geometry.ranges_m, fb.geometry.ranges_m, rtol=1e-6)
    np.testing.assert_allclose(a.camera_info().K, b.camera_info().K)
    np.testing.assert_allclose(a.camera_info().T_body_sensor, b.camera_info().T_body_sensor)
    r = CliRunner().invoke(cli, ["estimate", str(mission_mcap), "-o", str(tmp_path / "m")])
    assert r.exit_code == 0, r.output
    _check_estimates(tmp_path / "m")
    r = CliRunner().invoke(cli, ["inspect", str(mission_mcap)])
    assert r.exit_code == 0
    assert "estimate would use: camera /camera/image_raw, sonar /sonar/image" in r.output


def test_failed_pairs_are_written_not_dropped(mission: Path, tmp_path: Path) -> None:
    """A mission whose camera stares at a blank wall: every pair is written with 0 inliers."""
    m = tmp_path / "blank"
    (m / "camera").mkdir(parents=True)
    with open(m / "camera" / "times.csv", "w") as fh:
        fh.write("file,t\n")
        for i in range(4):
            cv2.imwrite(str(m / "camera" / f"{i}.png"), np.full((120, 160), 80, np.uint8))
            fh.write(f"{i}.png,{i / 30:.9f}\n")
    (m / "camera.yaml").write_text(  # intrinsics and mount required
        "fx: 500\nfy: 500\ncx: 79.5\ncy: 59.5\nT_body_sensor: [0, 0, 0, 90, 0, 90]\n"
    )
    r = CliRunner().invoke(cli, ["estimate", str(m), "-o", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    rows = _rows(tmp_path / "o" / "camera_estimates.csv")
    assert len(rows) == 4 and all(row[-1] == "0" and row[2] == "" for row in rows[1:])
    assert _rows(tmp_path / "o" / "sonar_estimates.csv") == [
        ["t0", "t1", "dx_m", "dy_m", "dyaw_deg", "inliers"]
    ]


def test_foreign_mcap_no_stream_and_inspect(tmp_path: Path) -> None:
    """A navigation log written by mcap-ros2-support (not our writer): estimate says it has
    no camera or sonar and what it has; inspect lists it."""
    from tests.helpers.foreign_mcap import write_nav_mcap

    p = write_nav_mcap(tmp_path / "nav.mcap", n_odom=2639 // 20, n_tf=542, n_amcl=13)
    r = CliRunner().invoke(cli, ["estimate", str(p), "-o", str(tmp_path / "o")])
    assert r.exit_code == 1
    assert "no camera/sonar stream found in" in r.output
    assert (
        "/odom (nav_msgs/msg/Odometry, 131 msgs)" in r.output
        and "/tf (tf2_msgs/msg/TFMessage, 542 msgs)" in r.output
    )
    assert not (tmp_path / "o" / "camera_estimates.csv").exists()
    r = CliRunner().invoke(cli, ["inspect", str(p)])
    assert r.exit_code == 0
    for topic, n in (("/odom", 131), ("/tf", 542), ("/amcl_pose", 13)):
        assert any(
            line.startswith(topic + " ") and f" {n} " in line for line in r.output.splitlines()
        ), topic
    assert "estimate would use: camera none, sonar none" in r.output
    r = CliRunner().invoke(cli, ["inspect", str(p), "--json"])
    doc = json.loads(r.output)
    odom = next(s for s in doc["streams"] if s["stream"] == "/odom")
    assert odom["count"] == 131 and odom["rate_hz"] == pytest.approx(20.0, abs=0.01)
    assert doc["camera"] is None and doc["sonar"] is None


def _job_env(delay_s: float) -> tuple[float, int, int]:
    """A pool job: its argument, the process it ran in and OpenCV's thread count there."""
    import os
    import time

    time.sleep(delay_s)
    return delay_s, os.getpid(), cv2.getNumThreads()


def test_jobs_run_alike_in_this_process_and_a_pool() -> None:
    """Every job runs with OpenCV's threads at 1 and reports its end, whether on one worker
    (this process, its thread count restored after) or a pool, a single job included; the
    results come in job order whatever order the jobs finish in."""
    import os

    from uwfuse.estimate.pool import executor, run_jobs

    n0 = cv2.getNumThreads()
    for workers, jobs in ((1, [0.0, 0.01]), (2, [0.0]), (2, [0.5, 0.0])):
        done: list = []
        with executor(workers) as ex:
            out = run_jobs(ex, _job_env, jobs, done.append)
        assert [o[0] for o in out] == jobs and sorted(done) == sorted(out)
        assert all(o[2] == 1 for o in out)
        assert all((o[1] == os.getpid()) == (workers == 1) for o in out), (workers, jobs)
        if jobs == [0.5, 0.0]:
            assert [d[0] for d in done] == [0.0, 0.5]  # the short job finished first
    assert cv2.getNumThreads() == n0
    done = []
    with executor(1) as ex, pytest.raises(ZeroDivisionError):
        run_jobs(ex, lambda x: 1 / x, [1, 0, 2], done.append)
    assert done == [1.0]  # the jobs after a failed one do not run


def _step_power(k: int) -> np.ndarray:
    """The 2-D body motion of ``k`` sonar steps (3×3 homogeneous)."""
    dx, dy, yaw = SON_STEP
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    step = np.array([[c, -s, dx], [s, c, dy], [0, 0, 1]])
    return np.linalg.matrix_power(step, k)


def test_keyframe_registration_workers_identical_and_true(mission: Path, tmp_path: Path) -> None:
    """Keyframe rows: t0 is the keyframe's (shared by its rows), the motion is the true one
    over the keyframe's baseline, the keyframe restarts at each 0.5 s window, and the CSV is
    the same for 1 and 2 workers."""
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        '[estimate.camera]\nreset_period_s = 0.5\n[estimate.sonar]\nregistration = "keyframe"\n'
    )
    for w in ("1", "2"):
        args = ["estimate", str(mission), "-o", str(tmp_path / w), "--config", str(cfg)]
        r = CliRunner().invoke(cli, [*args, "--workers", w])
        assert r.exit_code == 0, r.output
    name = "sonar_estimates.csv"
    assert (tmp_path / "1" / name).read_bytes() == (tmp_path / "2" / name).read_bytes()
    assert _rows(tmp_path / "1" / name)[0][-1] == "keyframe"
    son = read_sonar_estimates(tmp_path / "1" / name)
    assert len(son) == N_SON - 1 and son.keyframe is not None and son.keyframe.all()
    assert (son.inliers > 100).all()
    t_ping = 1.02 + SON_DT * np.arange(N_SON)
    k0 = np.rint((son.t0 - t_ping[0]) / SON_DT).astype(int)
    k1 = np.rint((son.t1 - t_ping[0]) / SON_DT).astype(int)
    assert (k1 == np.arange(1, N_SON)).all()
    assert (k1 - k0 > 1).sum() >= 2, (k0, k1)  # some rows span more than one ping
    for i in range(len(son)):  # each window (0.5 s) starts its own keyframe: no row reaches
        inner = t_ping[k0[i] + 1 : k1[i]]  # past a ping of the next window
        assert (np.floor(inner / 0.5) == np.floor(son.t0[i] / 0.5)).all(), (k0, k1)
        T = _step_power(int(k1[i] - k0[i]))
        err = math.hypot(son.dxy_m[i, 0] - T[0, 2], son.dxy_m[i, 1] - T[1, 2])
        assert err < 0.03 * math.hypot(T[0, 2], T[1, 2]), (i, son.dxy_m[i], T[:2, 2])
        assert abs(math.degrees(son.dyaw_rad[i]) - (k1[i] - k0[i]) * SON_STEP[2]) < 0.2
