"""Mounts from a log's transform tree (issue 20): a simulated dive rewritten as a ROS 2 MCAP by
a writer of our own (tests/helpers/ros2_writer.py), its mounts only in /tf_static (or /tf) in
ROS conventions, gives the folder's CSVs; without any mount estimate refuses in one line; a
mount set in the config wins; ``inspect`` lists the frames."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from click.testing import CliRunner

from tests.helpers.ros2_writer import F, write_ros2_mcap
from uwfuse.cli.main import cli
from uwfuse.geometry import make_T, rot_y
from uwfuse.io.config import InputConfig
from uwfuse.io.mounts import ASSUMED, extrinsic_matrix
from uwfuse.io.sources import open_source
from uwfuse.io.tf_tree import TfTree, ros_to_uwfuse


@pytest.fixture(scope="module")
def dive(tmp_path_factory) -> Path:
    """A 6 s 320×240 folder dive with turns (upward camera, sonar tilted up 12°)."""
    out = tmp_path_factory.mktemp("tf") / "dive"
    args = ["simulate", str(out), "--duration", "6", "--format", "folder"]
    args += ["--camera-size", "320x240", "--scenario", "turns", "--workers", "1", "-q"]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0, r.output
    return out


@pytest.fixture(scope="module")
def mcaps(dive: Path) -> dict[str, Path]:
    root = dive.parent
    return {k: write_ros2_mcap(dive, root / f"{k}.mcap", tf) for k, tf in
            (("static", "static"), ("dynamic", "dynamic"), ("none", None))}  # fmt: skip


def _mount(dive: Path, kind: str) -> np.ndarray:
    return np.asarray(yaml.safe_load((dive / f"{kind}.yaml").read_text())["T_body_sensor"])


def _float32_ranges_folder(dive: Path, dst: Path) -> Path:
    """The folder with the sonar's range bins and bearings as the MCAP carries them (float32
    ranges, bearings through their unit vectors): the one encoding difference."""
    import shutil

    shutil.copytree(dive, dst)
    y = yaml.safe_load((dst / "sonar.yaml").read_text())
    r = np.linspace(y["range_min_m"], y["range_max_m"], y["n_ranges"]).astype(np.float32)
    h = np.radians(y["fov_deg"]) / 2
    b = np.linspace(-h, h, y["n_beams"])
    y["ranges_m"] = r.astype(float).tolist()
    y["bearings_deg"] = np.degrees(np.arctan2(np.sin(b), np.cos(b))).tolist()
    (dst / "sonar.yaml").write_text(yaml.safe_dump(y))
    return dst


def test_tf_static_mounts_give_the_folders_csvs(dive: Path, mcaps: dict, tmp_path: Path) -> None:
    """Same CSVs as the folder. Pixels are identical (mono8 Image from lossless PNG); the
    message carries ranges as float32, so the folder is given those (with them the float64
    ones move a few sonar pairs by up to 5 cm: LK on resampled pings); the mount composed
    from quaternions differs from camera.yaml by ~2e-16, which shows as at most one unit in
    the 8th decimal of the camera CSV: tolerance 2e-8 there, exact for the sonar."""
    folder = _float32_ranges_folder(dive, tmp_path / "folder32")
    for name, inp in (("folder", folder), ("mcap", mcaps["static"])):
        r = CliRunner().invoke(cli, ["estimate", str(inp), "-o", str(tmp_path / name), "-q"])
        assert r.exit_code == 0, r.output
    for csv, atol in (("camera_estimates.csv", 2e-8), ("sonar_estimates.csv", 0.0)):
        a, b = pd.read_csv(tmp_path / "folder" / csv), pd.read_csv(tmp_path / "mcap" / csv)
        assert len(a) == len(b) > 20 and list(a.columns) == list(b.columns)
        np.testing.assert_array_equal(a.t0, b.t0)
        np.testing.assert_array_equal(a.inliers, b.inliers)
        np.testing.assert_allclose(a.to_numpy(float), b.to_numpy(float), rtol=0, atol=atol)
    man = json.loads((tmp_path / "mcap" / "manifest.json").read_text())
    assert man["mounts"]["camera"]["source"] == "/tf_static base_link→camera_optical_frame"
    assert man["mounts"]["sonar"]["source"] == "/tf_static base_link→sonar_link"
    np.testing.assert_allclose(man["mounts"]["sonar"]["xyz_m"], [0.9, 0.0, -0.1], atol=1e-12)
    np.testing.assert_allclose(man["mounts"]["sonar"]["rpy_deg"], [0, 12, 0], atol=1e-9)
    for kind in ("camera", "sonar"):
        np.testing.assert_allclose(man["T_body_sensor"][kind], _mount(dive, kind), atol=1e-12)
    ref = json.loads((tmp_path / "folder" / "manifest.json").read_text())["mounts"]
    assert ref["camera"]["source"] == "camera.yaml" and ref["sonar"]["source"] == "sonar.yaml"


def test_no_mount_is_one_error_line_naming_the_frames(mcaps: dict, tmp_path: Path) -> None:
    out = tmp_path / "o"
    r = CliRunner().invoke(cli, ["estimate", str(mcaps["none"]), "-o", str(out)])
    assert r.exit_code == 1, r.output
    errs = [x for x in r.output.splitlines() if x.startswith("uwfuse: error: ")]
    assert len(errs) == 1 and "Traceback" not in r.output, r.output
    e = errs[0]
    assert "camera (frame 'camera_optical_frame')" in e and "sonar (frame 'sonar_link')" in e
    for place in ("[input] camera_extrinsic", "mcap metadata uwfuse.camera", "/tf_static", "/tf"):
        assert place in e
    assert not out.exists() or not any(out.iterdir())
    # assume_mounts names the default: a forward camera and a level sonar, with a warning
    src = open_source(mcaps["none"], InputConfig(assume_mounts=True))
    np.testing.assert_allclose(src.camera_info().T_body_sensor, extrinsic_matrix(ASSUMED["camera"]))
    np.testing.assert_allclose(src.sonar_geometry().T_body_sensor, np.eye(4))
    assert src.camera_info().mount_source == "assumed (assume_mounts)"
    assert src.warnings.counts()["assumed_mounts"] == 2


def test_config_mount_wins(dive: Path, mcaps: dict) -> None:
    six = (0.1, 0.2, 0.3, 0.0, 90.0, 0.0)
    for inp in (dive, mcaps["static"]):  # over camera.yaml, and over /tf_static
        src = open_source(inp, InputConfig(camera_extrinsic=six))
        info = src.camera_info()
        assert info.mount_source == "config"
        np.testing.assert_allclose(info.T_body_sensor, extrinsic_matrix(six))
        g = src.sonar_geometry()  # the sonar's is still the log's
        np.testing.assert_allclose(g.T_body_sensor, _mount(dive, "sonar"), atol=1e-12)
        assert g.mount_source in ("sonar.yaml", "/tf_static base_link→sonar_link")


def test_tf_only_mounts_at_the_message_time(dive: Path, mcaps: dict) -> None:
    src = open_source(mcaps["dynamic"], InputConfig())
    info, g = src.camera_info(), src.sonar_geometry()
    np.testing.assert_allclose(info.T_body_sensor, _mount(dive, "camera"), atol=1e-12)
    np.testing.assert_allclose(g.T_body_sensor, _mount(dive, "sonar"), atol=1e-12)
    assert re.fullmatch(r"/tf at 1700000000\.000 s base_link→camera_optical_frame",
                        info.mount_source), info.mount_source  # fmt: skip
    assert g.mount_source.startswith("/tf at 1700000000.014 s")  # the first ping's stamp


def test_tree_interpolates_in_time_and_walks_edges_both_ways() -> None:
    """/tf samples at 0 and 2 s: at 1 s the translation is halfway and the rotation slerped;
    a chain body → a ← b (b's edge points to a) is walked against its direction."""
    from types import SimpleNamespace as N

    def ts(parent: str, child: str, t_s: float, xyz, yaw: float):
        q = N(x=0.0, y=0.0, z=np.sin(yaw / 2), w=np.cos(yaw / 2))
        st = N(sec=int(t_s), nanosec=int(round((t_s % 1) * 1e9)))
        tr = N(translation=N(x=xyz[0], y=xyz[1], z=xyz[2]), rotation=q)
        return N(header=N(stamp=st, frame_id=parent), child_frame_id=child, transform=tr)

    tree = TfTree()
    tree.add(N(transforms=[ts("base_link", "a", 0, (0, 0, 0), 0.0)]), static=False)
    tree.add(N(transforms=[ts("base_link", "a", 2, (2, 0, 0), 0.4)]), static=False)
    tree.add(N(transforms=[ts("b", "a", 0, (0, 1, 0), 0.0)]), static=True)
    T = tree.lookup("base_link", "a", 1_000_000_000)
    np.testing.assert_allclose(T[:3, 3], [1, 0, 0], atol=1e-12)
    assert np.arctan2(T[1, 0], T[0, 0]) == pytest.approx(0.2, abs=1e-12)
    Tb = tree.lookup("base_link", "b", 1_000_000_000)  # T_base_a · T_b_a⁻¹
    np.testing.assert_allclose(Tb @ np.array([0, 1, 0, 1.0]), T @ np.array([0, 0, 0, 1.0]))
    assert tree.lookup("base_link", "nowhere") is None


def test_ros_conventions_convert_once() -> None:
    """REP 103: a forward camera's optical frame in the FLU body is x_opt = -y, y_opt = -z,
    z_opt = x: uwfuse's forward camera. A sonar pitched +12° about FLU's y (left) looks down:
    FRD pitch -12°. A body frame named *_frd is taken as is."""
    R_opt = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0.0]])
    T = ros_to_uwfuse(make_T(R_opt, [0.4, 0.1, 0.2]), "camera", "base_link", "cam_optical")
    np.testing.assert_allclose(T[:3, :3], extrinsic_matrix(ASSUMED["camera"])[:3, :3], atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [0.4, -0.1, -0.2])
    S = ros_to_uwfuse(make_T(rot_y(np.radians(12)), [0.9, 0, 0]), "sonar", "base_link", "sonar")
    np.testing.assert_allclose(S, make_T(rot_y(np.radians(-12)), [0.9, 0, 0]), atol=1e-12)
    assert S[2, 0] > 0  # the centre beam points down (FRD z)
    np.testing.assert_allclose(ros_to_uwfuse(F, "sonar", "base_link_frd", "sonar_frd"), F)


def test_real_turtlebot_tf_static_chain(shared_data) -> None:
    """nav2's TurtleBot 4 log: base_link → … → oakd_rgb_camera_optical_frame through four
    static edges is a forward camera 0.24 m above the body origin."""
    src = open_source(shared_data("mcap", "nav2_turtlebot.mcap"), InputConfig())
    T_ros = src.mounts.static_tree.lookup("base_link", "oakd_rgb_camera_optical_frame")
    T = ros_to_uwfuse(T_ros, "camera", "base_link", "oakd_rgb_camera_optical_frame")
    np.testing.assert_allclose(T[:3, :3], extrinsic_matrix(ASSUMED["camera"])[:3, :3], atol=1e-6)
    assert T[2, 3] == pytest.approx(-0.2435, abs=1e-3)


def test_inspect_lists_tf_frames_and_mounts(mcaps: dict) -> None:
    r = CliRunner().invoke(cli, ["inspect", str(mcaps["static"])])
    assert r.exit_code == 0, r.output
    for line in ("tf: base_link→camera_link (static)",
                 "tf: camera_link→camera_optical_frame (static)",
                 "tf: base_link→sonar_link (static)",
                 "camera mount: /tf_static base_link→camera_optical_frame"):  # fmt: skip
        assert line in r.output, r.output
    r = CliRunner().invoke(cli, ["inspect", str(mcaps["dynamic"]), "--json"])
    doc = json.loads(r.output)
    assert {"parent": "base_link", "child": "sonar_link", "kind": "dynamic"} in doc["tf"]
    assert doc["mounts"]["sonar"].startswith("/tf at ")


def test_camera_frame_not_optical_warns(dive: Path, tmp_path: Path) -> None:
    p = write_ros2_mcap(dive, tmp_path / "c.mcap", "static", camera_frame="camera_link")
    src = open_source(p, InputConfig())
    src.camera_info()
    w = src.warnings.summary()["camera_frame_not_optical"]
    assert (
        w["count"] == 1
        and "'camera_link' does not look like an optical frame" in (w["examples"][0])
    )


def test_wrong_body_frame_names_the_edges_seen(mcaps: dict) -> None:
    from uwfuse.io.mounts import MountNotFound

    src = open_source(mcaps["static"], InputConfig(body_frame="base_footprint"))
    with pytest.raises(MountNotFound) as e:
        src.camera_info()
    msg = str(e.value)
    assert "no transform chain from body frame 'base_footprint' to 'camera_optical_frame'" in msg
    assert "base_link→camera_link (static)" in msg and "\n" not in msg
