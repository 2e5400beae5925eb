"""Camera calibration sanity checks and the distortion models (uwfuse.io.camera_model)."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.helpers.mcap_messages import McapFixture, camera_info_msg, image_msg
from uwfuse.errors import InputError
from uwfuse.estimate.camera import CameraTracker
from uwfuse.estimate.config import CameraConfig
from uwfuse.io.camera_model import undistort_points
from uwfuse.io.config import InputConfig
from uwfuse.io.frames import CameraInfo
from uwfuse.io.mounts import Mount
from uwfuse.io.sensors import camera_info_from_mapping
from uwfuse.io.sources import open_source

REPO = Path(__file__).resolve().parents[1]
W, H = 320, 240
GOOD = {"fx": 300.0, "fy": 300.0, "cx": 159.5, "cy": 119.5, "distortion": [0.0] * 5}

#: (case, keys changed, what the message must name)
IMPLAUSIBLE = [
    ("narrow", {"fx": 2000.0, "fy": 2000.0}, "horizontal field of view 9.1°"),
    ("wide", {"fx": 10.0, "fy": 10.0}, "horizontal field of view 172.8°"),
    ("aspect", {"fx": 300.0, "fy": 200.0}, "fx/fy = 1.500"),
    ("aspect_low", {"fx": 200.0, "fy": 300.0}, "fx/fy = 0.667"),
    ("cx_out", {"cx": -5.0}, "principal point (cx, cy) = (-5, 119.5)"),
    ("cy_out", {"cy": 300.0}, "principal point (cx, cy) = (159.5, 300)"),
]


def _info(d: dict, accept: bool = False) -> CameraInfo:
    cfg = InputConfig(accept_intrinsics=accept)
    mount = Mount(np.eye(4), "test")
    return camera_info_from_mapping({**GOOD, **d}, W, H, cfg, mount, "camera.yaml: ")


def test_plausible_intrinsics_pass() -> None:
    info = _info({})
    assert info.distortion_model == "plumb_bob"
    np.testing.assert_array_equal(info.K, [[300, 0, 159.5], [0, 300, 119.5], [0, 0, 1]])


@pytest.mark.parametrize(("case", "d", "named"), IMPLAUSIBLE, ids=[c[0] for c in IMPLAUSIBLE])
def test_each_check_refuses_and_the_override_accepts(case: str, d: dict, named: str) -> None:
    with pytest.raises(InputError, match="implausible camera intrinsics") as e:
        _info(d)
    assert named in str(e.value) and "accept_intrinsics" in str(e.value)
    info = _info(d, accept=True)
    merged = {**GOOD, **d}
    np.testing.assert_array_equal(np.diag(info.K)[:2], [merged["fx"], merged["fy"]])
    assert (info.K[0, 2], info.K[1, 2]) == (merged["cx"], merged["cy"])


@pytest.mark.parametrize("fx", [0.0, -300.0, float("nan")])
def test_non_positive_or_nan_focal_length_is_always_refused(fx: float) -> None:
    with pytest.raises(InputError, match=r"fx"):
        _info({"fx": fx}, accept=True)


def test_distortion_models_by_name() -> None:
    assert _info({"distortion_model": "rational_polynomial", "distortion": [0.1] * 8}).D.size == 8
    fish = _info({"distortion_model": "equidistant", "distortion": [0.1, 0.0, 0.0, 0.0]})
    assert fish.distortion_model == "equidistant"
    with pytest.raises(InputError, match="distortion model 'kannala_brandt' not supported"):
        _info({"distortion_model": "kannala_brandt"})
    with pytest.raises(InputError, match="4 coefficients"):
        _info({"distortion_model": "equidistant", "distortion": [0.1] * 5})


def _camera_info_mcap(p: Path, K: np.ndarray, model: str = "plumb_bob") -> Path:
    f = McapFixture(p)
    img = np.zeros((720, 1280), np.uint8)
    for i in range(2):
        t = (i + 1) * 10**8
        f.write("/camera/image_raw", "sensor_msgs/msg/Image", image_msg(t, img, "mono8"), t)
        msg = camera_info_msg(t, 1280, 720, K, [0.0] * 5)
        msg["distortion_model"] = model
        f.write("/camera/camera_info", "sensor_msgs/msg/CameraInfo", msg, t)
    f.metadata("uwfuse.camera", {"T_body_sensor": [0, 0, 0, 90, 0, 90]})  # forward
    f.close()
    return p


def test_the_issues_camera_info_is_refused_naming_its_values(tmp_path: Path) -> None:
    """fx 12572, fy 9842 on 1280×720, cy 107: a 5.8° field of view, fx/fy 1.277."""
    K = np.array([[12572.0, 0, 640.0], [0, 9842.0, 107.0], [0, 0, 1]])
    p = _camera_info_mcap(tmp_path / "c.mcap", K)
    with pytest.raises(InputError) as e:
        open_source(p, InputConfig()).camera_info()
    msg = str(e.value)
    assert "horizontal field of view 5.8°" in msg and "fx/fy = 1.277" in msg
    assert "fx = 12572" in msg and "fy = 9842" in msg
    info = open_source(p, InputConfig(accept_intrinsics=True)).camera_info()
    assert info.K[1, 2] == 107.0
    K = np.array([[900.0, 0, 640], [0, 900, 360], [0, 0, 1]])
    p = _camera_info_mcap(tmp_path / "d.mcap", K, "pinhole_xyz")
    with pytest.raises(InputError, match="distortion model 'pinhole_xyz' not supported"):
        open_source(p, InputConfig()).camera_info()


def test_estimate_exits_1_naming_the_values(tmp_path: Path) -> None:
    from tests.helpers.missions import tiny_mission

    m = tiny_mission(tmp_path / "m", duration_s=0.5)
    y = (m / "camera.yaml").read_text()
    (m / "mission.mcap").unlink()
    import yaml

    d = yaml.safe_load(y)
    d["fx"] = 3.0 * d["fy"]
    (m / "camera.yaml").write_text(yaml.safe_dump(d))
    cmd = [sys.executable, "-m", "uwfuse.cli.main", "estimate", str(m), "-o", str(tmp_path / "o")]
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 1, r.stderr
    assert "fx/fy = 3.000" in r.stderr and "accept_intrinsics" in r.stderr
    (tmp_path / "ok.toml").write_text("[input]\naccept_intrinsics = true\n")
    r = subprocess.run(
        [*cmd, "--config", str(tmp_path / "ok.toml")],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr


def test_sample_data_camera_info_passes() -> None:
    info = open_source(REPO / "sample_data/nominal_20s/mission.mcap", InputConfig()).camera_info()
    assert info.distortion_model == "plumb_bob"


def test_equidistant_points_undistort_to_the_true_rays() -> None:
    rng = np.random.default_rng(5)
    # 3-D points up to 75° off the axis (beyond what a pinhole model could image)
    theta = np.radians(rng.uniform(0, 75, 400))
    phi = rng.uniform(-np.pi, np.pi, 400)
    P = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], 1)
    P *= rng.uniform(0.5, 5.0, (400, 1))
    K = np.array([[280.0, 0, 330.0], [0, 281.0, 238.0], [0, 0, 1]])
    D = np.array([0.08, -0.02, 0.004, -0.001])
    px, _ = cv2.fisheye.projectPoints(P.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    px = px.reshape(-1, 2)
    truth = P[:, :2] / P[:, 2:]
    got = undistort_points(px, K, D, "equidistant")
    err = np.abs(got - truth) / np.maximum(1.0, np.linalg.norm(truth, axis=1, keepdims=True))
    assert err.max() < 1e-5
    # read as plumb_bob, the same pixels land far from the rays (the model matters)
    wrong = undistort_points(px, K, np.zeros(5), "plumb_bob")
    assert np.median(np.linalg.norm(wrong - truth, axis=1)) > 0.05
    # the camera front end undistorts through the model its CameraInfo carries
    info = CameraInfo(640, 480, K, D, np.eye(4), distortion_model="equidistant")
    tr = CameraTracker(CameraConfig(), info)
    np.testing.assert_allclose(tr._undistort(px), got, atol=1e-12)
    assert math.isfinite(float(tr.f))
