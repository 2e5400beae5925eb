"""The camera front end at any frame rate and mount (issue 20, "Any frame rate, any mount").

Simulated dives with turns at 1, 5 and 30 frames/s, 1280×720, camera looking up or forward
(tilted up at the ice): per-pair rotation and direction errors against the truth (targets:
medians ≤ 0.1° and ≤ 3°, printed), and the fused drift at 5 frames/s against 30 (≤ 1.5×).
Pairs turning by 15°: tracked through the SIFT-guided retrack. The full matrix is ``slow``;
the default suite runs one short 1 frame/s dive and the synthetic pairs.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

import uwfuse.estimate.camera as camera_mod
from tests.helpers.sim_eval import sim_errors, summary
from uwfuse.estimate.camera import CameraTracker
from uwfuse.estimate.config import CameraConfig, EstimateConfig
from uwfuse.estimate.pipeline import run_estimate
from uwfuse.geometry import make_T, rpy_to_matrix_batch
from uwfuse.io.frames import CameraFrame, CameraInfo
from uwfuse.sim.config import SimConfig
from uwfuse.sim.mission import Scene, simulate

#: a dive with turns: 2 s legs, 75° turns over 10 s (yaw rate up to 15°/s: 15° a pair at
#: 1 frame/s), the default depth changes, roll and pitch
TURNS = {"leg_duration_s": 2.0, "turn_duration_s": 10.0, "turn_angle_deg": 75.0}


def _dive(out: Path, fps: float, mount: str, duration_s: float, size=(1280, 720)) -> Path:
    # the camera and the sonar only: the fused drift here measures the camera front end
    off = {"enabled": False}
    cfg = SimConfig(duration_s=duration_s).replace(
        vehicle=TURNS,
        camera={"width": size[0], "height": size[1], "fps": fps, "mount": mount},
        depth=off, ahrs=off, dvl=off, ins=off,
    )  # fmt: skip
    simulate(cfg, out, formats=("folder",), workers=2)
    return out


def _camera_errors(mission: Path, est: Path, label: str) -> dict[str, np.ndarray]:
    run_estimate(mission, est, EstimateConfig(), workers=2)
    e = {k: v for k, v in sim_errors(mission, est).items() if k.startswith("camera")}
    print(f"\n{label}\n" + summary(e))
    return e


def test_chord_spans_two_thirds_of_a_second_at_any_rate() -> None:
    """The direction chord holds the pairs within DIRECTION_BASELINE_S (plus half a pair):
    20 at 30 frames/s, as the 20-frame chord did, so 30 frames/s results are unchanged."""
    info = CameraInfo(64, 48, np.eye(3), np.zeros(5), np.eye(4))
    for fps, want in ((1, 1), (2, 1), (5, 3), (10, 7), (30, 20), (60, 40)):
        tr = CameraTracker(CameraConfig(), info)
        t = np.round(np.arange(200) * (1e9 / fps)).astype(np.int64)
        for t0, t1 in zip(t[:-1], t[1:], strict=True):
            tr._trim_chord(np.eye(3), int(t0), int(t1))
        assert len(tr.rots) == want, fps


def test_simulate_camera_fps_and_mount_options() -> None:
    """``simulate --camera-fps --camera-mount`` set the keys; the forward camera's optical
    axis is pitched 45° up at the ice (45° down at a seafloor), image right to starboard."""
    from uwfuse.cli.main import cli
    from uwfuse.sim.camera import camera_T_body_sensor

    args = ["simulate", "unused", "--show-config", "--camera-fps", "5", "--camera-mount", "forward"]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0, r.output
    assert "fps = 5.0" in r.output and 'mount = "forward"' in r.output
    s = np.sqrt(0.5)
    for surface, z in (("ice", -s), ("seafloor", s)):
        cfg = SimConfig(surface=surface).replace(camera={"mount": "forward"})
        R = camera_T_body_sensor(cfg)[:3, :3]
        np.testing.assert_allclose(R[:, 2], [s, 0.0, z], atol=1e-12)  # optical axis
        np.testing.assert_allclose(R[:, 0], [0.0, 1.0, 0.0], atol=1e-12)  # image right
        assert np.linalg.det(R) == pytest.approx(1.0)
    up = camera_T_body_sensor(SimConfig().replace(camera={"mount": "up"}))[:3, :3]
    np.testing.assert_allclose(up[:, 2], [0.0, 0.0, -1.0])


def _render(scene: Scene, T_wb: np.ndarray, index: int, log_gain=None) -> tuple[np.ndarray, float]:
    S, lg = scene.camera.signal(T_wb)
    g = scene.camera.next_gain(log_gain, lg)
    rng = np.random.default_rng([0, 1, index])
    return scene.camera.finish(S, g, rng), g


def _turn_pair(mount: str, axis: int, deg: float, size=(1280, 720)) -> tuple:
    """Two rendered frames: the body turns by ``deg`` about body ``axis`` (0 roll, 1 pitch,
    2 yaw) and moves 0.3 m forward. (img0, img1, CameraInfo, true body motion 4×4)."""
    cfg = SimConfig(duration_s=4.0).replace(
        camera={"mount": mount, "width": size[0], "height": size[1]}
    )
    scene = Scene(cfg)
    T0 = scene.path.T_world_body(1.0)
    rpy = np.zeros(3)
    rpy[axis] = np.radians(deg)
    dT = make_T(rpy_to_matrix_batch(rpy[None])[0], np.array([0.3, 0.0, 0.0]))
    img0, g = _render(scene, T0, 0)
    img1, _ = _render(scene, T0 @ dT, 1, g)
    cam = scene.camera
    return img0, img1, CameraInfo(cam.W, cam.H, cam.K, cam.D, cam.T_bs), dT


def _pair_error(pair: tuple) -> tuple[float, float, int]:
    """The tracker on one pair: (rotation error °, direction error °, inliers)."""
    img0, img1, info, dT = pair
    tr = CameraTracker(CameraConfig(), info)
    out = tr.step(CameraFrame(0, 0, img0)) + tr.step(CameraFrame(1, 10**9, img1)) + tr.flush()
    (m,) = out
    if m.inliers == 0:
        return np.inf, np.inf, 0
    R_est = rpy_to_matrix_batch(np.array(m.drpy)[None])[0]
    rot = np.degrees(Rotation.from_matrix(R_est.T @ dT[:3, :3]).magnitude())
    arm = info.T_body_sensor[:3, 3]
    lens = dT[:3, 3] + dT[:3, :3] @ arm - arm  # the lens's step (camera_estimates' direction)
    d = np.degrees(np.arccos(np.clip(np.dot(m.u, lens / np.linalg.norm(lens)), -1, 1)))
    return float(rot), float(d), m.inliers


@pytest.mark.parametrize(
    "mount, axis", [("up", 2), ("up", 1), ("forward", 2), ("forward", 0)],
    ids=["up-yaw", "up-pitch", "forward-yaw", "forward-roll"],
)  # fmt: skip
def test_tracking_holds_through_15_degrees_a_pair(mount, axis, monkeypatch) -> None:
    """A 15° turn between two frames, 1280×720 (~200 px of flow, or a 15° image rotation
    about the optical axis): LK alone loses the tracks, the SIFT-guided retrack keeps them and
    the pair's rotation is right to 0.1°."""
    pair = _turn_pair(mount, axis, 15.0)
    rot, d, n = _pair_error(pair)
    monkeypatch.setattr(camera_mod, "RETRACK_BELOW", 0.0)  # LK alone
    rot0, d0, n0 = _pair_error(pair)
    print(f"\n{mount} axis {axis}: guided rot {rot:.3f}° dir {d:.2f}° inliers {n}; "
          f"LK alone rot {rot0:.3f}° dir {d0:.2f}° inliers {n0}")  # fmt: skip
    assert n >= 100 and rot <= 0.1 and d <= 3.0
    assert n0 < n / 2


def test_one_frame_per_second_dive_1280x720() -> None:
    """A short 1 frame/s, 1280×720 dive into a turn (up to 13° a pair): every pair tracked,
    rotation ≤ 0.1° and direction ≤ 3° (medians)."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        m = _dive(Path(tmp) / "sim", 1.0, "up", 8.0)
        e = _camera_errors(m, Path(tmp) / "est", "1 frame/s, up, 1280x720, 8 s")
    assert e["camera_ok_frac"][0] == 1.0
    assert np.median(e["camera_rot_err_deg"]) <= 0.1
    assert np.median(e["camera_dir_err_deg"]) <= 3.0


# ------------------------------------------------------------------ the full matrix (slow)
#: dive length of the matrix, s (30 frames/s at 1280×720 renders ~0.4 s a frame)
MATRIX_S = 20.0
#: fused final drift, %, of the up-camera dives at 5 and 30 frames/s (filled by the matrix)
_DRIFT: dict[float, float] = {}


@pytest.fixture(scope="module")
def matrix_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("rates")


def _run_drift_pct(mission: Path, out: Path) -> float:
    """``uwfuse run`` on the mission: the fused trajectory's final drift, % of the path."""
    from uwfuse.cli.main import cli

    r = CliRunner().invoke(cli, ["run", str(mission), "-o", str(out), "--workers", "2", "-q"])
    assert r.exit_code == 0, r.output
    m = json.loads((out / "metrics.json").read_text())
    return float(m["trajectories"]["fused"]["evaluation"]["drift"]["final_pct"])


def _matrix_case(fps: float, mount: str, root: Path) -> dict[str, np.ndarray]:
    """Render and estimate one case (the up camera at 5 and 30 frames/s also fused)."""
    d = root / f"{mount}_{fps:g}"
    m = _dive(d / "sim", fps, mount, MATRIX_S)
    label = f"{fps:g} frames/s, {mount}, 1280x720, {MATRIX_S:g} s"
    if mount == "up" and fps in (5.0, 30.0):
        _DRIFT[fps] = _run_drift_pct(m, d / "run")
        e = {k: v for k, v in sim_errors(m, d / "run" / "estimates").items() if "camera" in k}
        print(f"\n{label} (fused drift {_DRIFT[fps]:.2f} %)\n" + summary(e))
        return e
    return _camera_errors(m, d / "est", label)


@pytest.mark.slow
@pytest.mark.parametrize("mount", ["up", "forward"])
@pytest.mark.parametrize("fps", [1.0, 5.0, 30.0])
def test_rates_and_mounts_1280x720(fps: float, mount: str, matrix_dir: Path) -> None:
    e = _matrix_case(fps, mount, matrix_dir)
    assert e["camera_ok_frac"][0] >= 0.98
    assert np.median(e["camera_rot_err_deg"]) <= 0.1
    assert np.median(e["camera_dir_err_deg"]) <= 3.0


@pytest.mark.slow
def test_fused_drift_at_5_frames_per_second(matrix_dir: Path) -> None:
    """The same dive (up camera, 1280×720) fused from 5 and from 30 frames/s: the final
    drift at 5 frames/s no worse than 1.5× that at 30."""
    for fps in (5.0, 30.0):
        if fps not in _DRIFT:  # run alone: render and fuse here
            _matrix_case(fps, "up", matrix_dir)
    print(f"\nfused final drift: 5 frames/s {_DRIFT[5.0]:.2f} %, 30 frames/s {_DRIFT[30.0]:.2f} %")
    assert _DRIFT[5.0] <= 1.5 * _DRIFT[30.0]
