"""MCAP reader: every message type and encoding of the issue, written here with mcap_ros2.

Message definitions are the ROS 2 ones (sensor_msgs, geometry_msgs, marine_acoustic_msgs 2.x).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.helpers.mcap_messages import (
    McapFixture,
    camera_info_msg,
    header,
    image_mcap,
    image_msg,
    sonar_msg,
)
from uwfuse.errors import InputError, StreamNotFoundError
from uwfuse.io.config import InputConfig
from uwfuse.io.sources import open_source


def pose_msg(t_ns: int, xyz, q_wxyz) -> dict:
    return {
        "header": header(t_ns, "world"),
        "pose": {
            "position": dict(zip("xyz", map(float, xyz), strict=True)),
            "orientation": {"w": q_wxyz[0], "x": q_wxyz[1], "y": q_wxyz[2], "z": q_wxyz[3]},
        },
    }


def _gradient(h: int = 48, w: int = 64, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)


@pytest.mark.parametrize("encoding", ["mono8", "mono16", "mono16be", "rgb8", "bgr8", "bgra8"])
def test_image_encodings(tmp_path: Path, encoding: str) -> None:
    bgr = _gradient()
    if encoding == "mono8":
        img, expect, enc, be = bgr[:, :, 0], bgr[:, :, 0], "mono8", False
    elif encoding.startswith("mono16"):
        img = bgr[:, :, 0].astype(np.uint16) * 257 + 3
        expect, enc, be = img, "mono16", encoding.endswith("be")
    elif encoding == "rgb8":
        img, expect, enc, be = (
            bgr[:, :, ::-1].copy(),
            cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY),
            "rgb8",
            False,
        )
    elif encoding == "bgr8":
        img, expect, enc, be = bgr, cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), "bgr8", False
    else:
        bgra = np.dstack([bgr, np.full(bgr.shape[:2], 200, np.uint8)])
        img, expect, enc, be = bgra, cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), "bgra8", False
    stamps = [10**9 + i * 33_000_000 for i in range(3)]
    p = image_mcap(tmp_path / "cam.mcap", "/camera/image_raw", img, enc, stamps, be, 5)
    src = open_source(p, InputConfig())
    assert src.first_camera_shape == img.shape[:2]  # without intrinsics, camera_info() raises
    frames = list(src.iter_camera())
    assert [fr.t_ns for fr in frames] == [10**9, 10**9 + 33_000_000, 10**9 + 66_000_000]
    assert frames[0].image.dtype == expect.dtype
    np.testing.assert_array_equal(frames[1].image, expect)
    # windowed reading: start ≤ t < end
    win = list(src.iter_camera(10**9 + 1, 10**9 + 66_000_000))
    assert [fr.t_ns for fr in win] == [10**9 + 33_000_000]


@pytest.mark.parametrize("fmt", ["jpeg", "png"])
def test_compressed_image_and_camera_info(tmp_path: Path, fmt: str) -> None:
    gray = cv2.GaussianBlur(_gradient(120, 160)[:, :, 1], (0, 0), 2.0)
    ok, buf = cv2.imencode(".jpg" if fmt == "jpeg" else ".png", gray)
    assert ok
    K = np.array([[400.0, 0, 80.5], [0, 410.0, 60.25], [0, 0, 1]])
    D = [-0.1, 0.02, 0.001, -0.002, 0.0]
    p = tmp_path / "c.mcap"
    f = McapFixture(p)
    f.write(
        "/camera/camera_info",
        "sensor_msgs/msg/CameraInfo",
        camera_info_msg(10**9, 160, 120, K, D),
        10**9,
    )
    for i in range(2):
        t = 10**9 + i * 10**8
        f.write(
            "/camera/image_raw/compressed",
            "sensor_msgs/msg/CompressedImage",
            {"header": header(t), "format": fmt, "data": buf.tobytes()},
            t,
        )
    f.metadata("uwfuse.camera", {"T_body_sensor": [0.5, 0.1, 0.2, 90.0, 0.0, 90.0]})
    f.close()
    src = open_source(p, InputConfig())
    fr = next(src.iter_camera())
    if fmt == "png":
        np.testing.assert_array_equal(fr.image, gray)
    else:
        assert np.abs(fr.image.astype(int) - gray).mean() < 2.0
    info = src.camera_info()
    np.testing.assert_allclose(info.K, K)
    np.testing.assert_allclose(info.D, D)
    assert (info.width, info.height) == (160, 120)
    np.testing.assert_allclose(info.T_body_sensor[:3, 3], [0.5, 0.1, 0.2])
    np.testing.assert_allclose(
        info.T_body_sensor[:3, :3], [[0, 0, 1], [1, 0, 0], [0, 1, 0]], atol=1e-12
    )
    used = {s.name for s in src.streams() if s.used}
    assert used == {"/camera/image_raw/compressed", "/camera/camera_info"}


DTYPES = [
    (0, np.uint8),
    (1, np.int8),
    (2, np.uint16),
    (3, np.int16),
    (4, np.uint32),
    (5, np.int32),
    (6, np.uint64),
    (7, np.int64),
    (8, np.float32),
    (9, np.float64),
]


#: a level sonar at the body origin: fixtures without a mount of their own give it in the config
LEVEL = (0.0,) * 6


@pytest.mark.parametrize(("code", "dt"), DTYPES)
def test_projected_sonar_all_dtypes_range_major(tmp_path: Path, code: int, dt) -> None:
    n_r, n_b = 40, 16
    ranges = 0.5 + np.cumsum(np.linspace(0.01, 0.05, n_r))  # uneven bins
    bearings = np.radians(np.linspace(-22.5, 22.5, n_b))
    r_idx, b_idx = np.mgrid[0:n_r, 0:n_b]
    img = (r_idx * 3 + b_idx).astype(dt)  # value encodes (range, beam): range-major layout
    p = tmp_path / "s.mcap"
    f = McapFixture(p)
    f.write(
        "/sonar/image",
        "marine_acoustic_msgs/msg/ProjectedSonarImage",
        sonar_msg(2 * 10**9, img, ranges, bearings, code, bigendian=code == 2),
        2 * 10**9,
    )
    f.close()
    src = open_source(p, InputConfig(sonar_extrinsic=LEVEL))  # the message has no mount
    fr = next(src.iter_sonar())
    assert fr.image.dtype == np.dtype(dt)
    np.testing.assert_array_equal(fr.image, img)
    np.testing.assert_allclose(fr.geometry.ranges_m, ranges.astype(np.float32))
    np.testing.assert_allclose(fr.geometry.bearings_rad, bearings, atol=1e-9)


def test_sonar_beam_conventions_and_zero_stamp(tmp_path: Path) -> None:
    n_r, n_b = 30, 8
    ranges = np.linspace(1, 10, n_r)
    bearings = np.radians(np.linspace(-20, 20, n_b))
    img = np.arange(n_r * n_b, dtype=np.uint8).reshape(n_r, n_b)
    p = tmp_path / "s.mcap"
    f = McapFixture(p)
    f.write(
        "/sonar/old",
        "marine_acoustic_msgs/msg/ProjectedSonarImage",
        sonar_msg(0, img, ranges, bearings, 0, z_forward=True),
        7_000,
    )
    # beams listed starboard → port: the reader flips them to increasing bearing
    f.write(
        "/sonar/new",
        "marine_acoustic_msgs/msg/ProjectedSonarImage",
        sonar_msg(5_000, img[:, ::-1].copy(), ranges, bearings[::-1], 0),
        5_000,
    )
    f.metadata("uwfuse.sonar", {"T_body_sensor": "[1.0, 0.0, 0.3, 0.0, 10.0, 0.0]"})
    f.close()
    for topic, t in (("/sonar/old", 7_000), ("/sonar/new", 5_000)):
        src = open_source(p, InputConfig(), sonar_topic=topic)
        fr = next(src.iter_sonar())
        assert fr.t_ns == t  # zero stamp → log time
        np.testing.assert_allclose(fr.geometry.bearings_rad, bearings, atol=1e-9)
        np.testing.assert_array_equal(fr.image, img)
        np.testing.assert_allclose(fr.geometry.T_body_sensor[:3, 3], [1.0, 0.0, 0.3])
    with pytest.raises(StreamNotFoundError, match="no topic /nope stream found"):
        open_source(p, InputConfig(), sonar_topic="/nope")


def test_cartesian_fan_sonar_image(tmp_path: Path) -> None:
    fan = (np.arange(200 * 150) % 4000).astype(np.uint16).reshape(200, 150)
    p = image_mcap(
        tmp_path / "b.mcap", "/blueview/sonar/image_mono", fan, "mono16", [10**9, 2 * 10**9]
    )
    cfg = InputConfig(sonar_extrinsic=LEVEL)
    src = open_source(p, cfg)
    assert src.sonar_topic == "/blueview/sonar/image_mono" and src.camera_topic is None
    fr = next(src.iter_sonar())
    np.testing.assert_array_equal(fr.image, fan)
    g = fr.geometry
    assert g.is_cartesian
    assert g.cartesian_origin_px == (74.5, 199.0)
    assert g.cartesian_m_per_px == pytest.approx(cfg.fan.range_max_m / 200)


def _two_cameras_with_truth(tmp_path: Path) -> Path:
    """An MCAP with cameras /cam_a (3 frames), /cam_b (5) and a ground-truth pose topic."""
    p = tmp_path / "g.mcap"
    f = McapFixture(p)
    img = _gradient(8, 8)[:, :, 0]
    for i in range(3):
        t = 10**9 + i * 10**8
        f.write("/cam_a/image_raw", "sensor_msgs/msg/Image", image_msg(t, img, "mono8"), t)
        f.write(
            "/ground_truth/pose",
            "geometry_msgs/msg/PoseStamped",
            pose_msg(t, (i, 2 * i, 3.0), (np.cos(0.05 * i), 0.0, 0.0, np.sin(0.05 * i))),
            t,
        )
    for i in range(5):
        t = 10**9 + i * 10**8
        f.write("/cam_b/image_raw", "sensor_msgs/msg/Image", image_msg(t, img, "mono8"), t)
    f.close()
    return p


def test_ground_truth_pose_and_several_cameras(tmp_path: Path) -> None:
    p = _two_cameras_with_truth(tmp_path)
    src = open_source(p, InputConfig())
    assert src.camera_topic == "/cam_b/image_raw"  # the busiest
    assert (
        open_source(p, InputConfig(), camera_topic="/cam_a/image_raw").camera_topic
        == "/cam_a/image_raw"
    )
    with pytest.raises(InputError, match="not a camera type"):
        open_source(p, InputConfig(), camera_topic="/ground_truth/pose")
    gt = src.ground_truth()
    np.testing.assert_allclose(gt.positions_xyz[2], [2, 4, 3])
    np.testing.assert_allclose(gt.orientations_rpy[:, 2], [0.0, 0.1, 0.2], atol=1e-12)
    counts = {s.name: s.count for s in src.streams()}
    assert counts == {"/cam_a/image_raw": 3, "/cam_b/image_raw": 5, "/ground_truth/pose": 3}
    s = next(s for s in src.streams() if s.name == "/cam_b/image_raw")
    assert s.rate_hz == pytest.approx(10.0)


def test_foreign_mcap_without_images(tmp_path: Path) -> None:
    """A navigation log written by mcap-ros2-support (not our writer): its streams, and no
    camera or sonar, said with what it has."""
    from tests.helpers.foreign_mcap import write_nav_mcap

    p = write_nav_mcap(tmp_path / "nav.mcap", n_odom=64, n_tf=91, n_amcl=7)
    src = open_source(p, InputConfig())
    counts = {s.name: s.count for s in src.streams()}
    assert counts == {"/odom": 64, "/tf": 91, "/amcl_pose": 7}
    assert not src.has_camera() and not src.has_sonar()
    with pytest.raises(
        StreamNotFoundError,
        match=r"no camera stream found in .*nav.mcap; it has: "
        r".*/odom \(nav_msgs/msg/Odometry, 64 msgs\)",
    ):
        src.camera_info()


def test_run_reads_ground_truth_with_the_users_topics(tmp_path: Path, caplog) -> None:
    """`run` opens the input again for ground truth, with the topics the user chose: no
    second "several camera topics" warning."""
    import logging

    from uwfuse.pipeline import load_ground_truth

    p = _two_cameras_with_truth(tmp_path)
    with caplog.at_level(logging.WARNING):
        gt = load_ground_truth(None, p, InputConfig(), camera_topic="/cam_a/image_raw")
    assert len(gt.t) == 3 and "several" not in caplog.text
    with caplog.at_level(logging.WARNING):
        load_ground_truth(None, p, InputConfig())
    assert "several camera topics" in caplog.text
