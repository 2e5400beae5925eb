"""Both output formats carry the same frames and timestamps; the MCAP round-trips through
mcap-ros2-support's decoder; the CLI refuses to overwrite."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import yaml
from click.testing import CliRunner

from uwfuse.cli.main import cli
from uwfuse.io.trajectory import read_ground_truth


@pytest.fixture(scope="module")
def mission(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "dive"
    r = CliRunner().invoke(
        cli,
        ["simulate", str(out), "--duration", "2", "--camera-size", "160x120", "--seed", "4", "-q"],
    )
    assert r.exit_code == 0, r.output
    return out


def _read_mcap(path: Path) -> dict[str, list]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, message, ros in reader.iter_decoded_messages():
            stamp = ros.header.stamp.sec * 1_000_000_000 + ros.header.stamp.nanosec
            assert stamp == message.log_time
            out.setdefault(channel.topic, []).append((schema.name, stamp, ros))
    return out


def _ns(s: str) -> int:
    a, b = s.split(".")
    return int(a) * 1_000_000_000 + int(b)


def test_layout_and_yaml(mission: Path) -> None:
    for name in ("camera", "sonar", "camera.yaml", "sonar.yaml", "ground_truth.csv",
                 "scenario.json", "mission.mcap"):  # fmt: skip
        assert (mission / name).exists(), name
    assert not [p for p in mission.iterdir() if p.name.startswith(".")]  # no staging left
    cam = yaml.safe_load((mission / "camera.yaml").read_text())
    for k in ("fx", "fy", "cx", "cy", "distortion", "T_body_sensor", "width", "height"):
        assert k in cam
    assert (cam["width"], cam["height"]) == (160, 120)
    T = np.array(cam["T_body_sensor"])
    assert T.shape == (4, 4) and np.allclose(T[:3, 2], [0, 0, -1])  # looking up
    son = yaml.safe_load((mission / "sonar.yaml").read_text())
    for k in ("range_min_m", "range_max_m", "fov_deg", "T_body_sensor", "n_beams", "n_ranges",
              "tilt_deg", "vertical_aperture_deg"):  # fmt: skip
        assert k in son
    Ts = np.array(son["T_body_sensor"])
    # centre beam pitched up by the tilt (FRD: up is −z)
    assert np.isclose(np.degrees(np.arcsin(-Ts[2, 0])), son["tilt_deg"])


def test_formats_carry_same_frames_and_times(mission: Path) -> None:
    m = _read_mcap(mission / "mission.mcap")
    cam_csv = pd.read_csv(mission / "camera" / "times.csv", dtype=str)
    son_csv = pd.read_csv(mission / "sonar" / "times.csv", dtype=str)
    cams = m["/camera/image_raw/compressed"]
    pings = m["/sonar/image"]
    assert len(cams) == len(cam_csv) == 60
    assert len(pings) == len(son_csv) > 5
    assert len(m["/camera/camera_info"]) == len(cams) == len(m["/ground_truth/pose"])
    t_cam = np.array([_ns(s) for s in cam_csv["t"]])
    t_son = np.array([_ns(s) for s in son_csv["t"]])
    assert np.array_equal(t_cam, [s for _, s, _ in cams])
    assert np.array_equal(t_son, [s for _, s, _ in pings])
    assert np.all(np.diff(t_cam) > 0) and np.all(np.diff(t_son) > 0)
    for k in (0, 31, 59):
        name, _, msg = cams[k]
        assert name == "sensor_msgs/msg/CompressedImage" and msg.format == "png"
        a = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_UNCHANGED)
        b = cv2.imread(str(mission / "camera" / cam_csv["file"][k]), cv2.IMREAD_UNCHANGED)
        assert a.shape == (120, 160) and np.array_equal(a, b)
    son = yaml.safe_load((mission / "sonar.yaml").read_text())
    for k in (0, len(pings) - 1):
        _, _, msg = pings[k]
        nb = msg.image.beam_count
        assert nb == son["n_beams"] == len(msg.beam_directions)
        img = np.frombuffer(bytes(msg.image.data), np.uint8).reshape(-1, nb)  # range-major
        assert img.shape[0] == son["n_ranges"] == len(msg.ranges)
        f = cv2.imread(str(mission / "sonar" / son_csv["file"][k]), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(img, f)
        assert np.isclose(msg.ranges[0], son["range_min_m"]) and np.isclose(
            msg.ranges[-1], son["range_max_m"]
        )
        bear = np.degrees([np.arctan2(d.y, d.x) for d in msg.beam_directions])
        assert np.all(np.diff(bear) > 0)  # port → starboard
        assert np.isclose(bear[0], -son["fov_deg"] / 2) and np.isclose(bear[-1], son["fov_deg"] / 2)
        assert all(d.z == 0.0 for d in msg.beam_directions)
        assert msg.ping_info.sound_speed > 1400 and msg.ping_info.frequency > 1e5


def test_ground_truth_matches_poses(mission: Path) -> None:
    gt = read_ground_truth(mission / "ground_truth.csv")
    m = _read_mcap(mission / "mission.mcap")
    poses = m["/ground_truth/pose"]
    assert len(gt) == len(poses)
    t = np.array([s for _, s, _ in poses]) * 1e-9
    assert np.allclose(gt.t, t, atol=1e-6)
    p = np.array([[q.pose.position.x, q.pose.position.y, q.pose.position.z] for _, _, q in poses])
    assert np.allclose(gt.positions_xyz, p, atol=1e-6)
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(t)
    assert 0.3 <= speed.min() and speed.max() <= 1.5


def test_mcap_metadata_and_schema(mission: Path) -> None:
    from mcap.reader import make_reader

    with open(mission / "mission.mcap", "rb") as fh:
        reader = make_reader(fh)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        summary = reader.get_summary()
    assert {"uwfuse.camera", "uwfuse.sonar", "uwfuse.scenario"} <= set(meta)
    cam = yaml.safe_load((mission / "camera.yaml").read_text())
    assert json.loads(meta["uwfuse.camera"]["fx"]) == pytest.approx(cam["fx"])
    son = yaml.safe_load((mission / "sonar.yaml").read_text())
    assert np.allclose(json.loads(meta["uwfuse.sonar"]["T_body_sensor"]), son["T_body_sensor"])
    schemas = {s.name: s for s in summary.schemas.values()}
    assert all(s.encoding == "ros2msg" for s in schemas.values())
    text = schemas["marine_acoustic_msgs/msg/ProjectedSonarImage"].data.decode()
    assert "MSG: marine_acoustic_msgs/SonarImageData" in text and "=" * 80 in text


def test_refuses_non_empty_out_and_overwrites(mission: Path, tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["simulate", str(mission), "--duration", "1", "-q"])
    assert r.exit_code == 1 and "--overwrite" in r.output
    out = tmp_path / "o"
    args = ["simulate", str(out), "--duration", "0.5", "--camera-size", "64x48", "-q"]
    assert CliRunner().invoke(cli, [*args, "--format", "both"]).exit_code == 0
    r = CliRunner().invoke(cli, [*args, "--format", "mcap", "--overwrite"])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.iterdir()) == [
        "ground_truth.csv",
        "mission.mcap",
        "scenario.json",
    ]
    r = CliRunner().invoke(cli, [*args, "--format", "folder", "--overwrite"])
    assert r.exit_code == 0 and not (out / "mission.mcap").exists()
    assert len(pd.read_csv(out / "camera" / "times.csv")) == 15


def test_bad_options() -> None:
    r = CliRunner().invoke(cli, ["simulate", "x", "--camera-size", "big"])
    assert r.exit_code == 2
    r = CliRunner().invoke(cli, ["simulate", "x", "--scenario", "storm"])
    assert r.exit_code == 2
