"""Bags whose mounts are only in /tf_static (issue 20): a simulated dive written as a ROS 2
MCAP by our own writer (tests/helpers/ros2_writer.py: the mounts as REP 103 transforms on
/tf_static, no uwfuse metadata), rewritten with ``rosbags``' writers (tests/helpers/bags.py)
as a ROS 1 bag (``tf2_msgs/TFMessage`` in ROS 1 serialization, ``Header.seq``) and a rosbag2
.db3, with no camera.yaml / sonar.yaml and no config mounts: the same mounts and the same
CSV bytes as the MCAP."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from tests.helpers.bags import write_ros1_bag, write_rosbag2
from tests.helpers.ros2_writer import write_ros2_mcap
from uwfuse.cli.main import cli
from uwfuse.io.bag_reader import BagSource, bag_sidecars
from uwfuse.io.sources import open_source

CSVS = ("camera_estimates.csv", "sonar_estimates.csv")


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    """The folder dive, its /tf_static MCAP, and that MCAP as a .bag and a .db3 directory."""
    root = tmp_path_factory.mktemp("bagtf")
    folder = root / "dive"
    args = ["simulate", str(folder), "--duration", "4", "--format", "folder", "--workers", "1"]
    r = CliRunner().invoke(cli, [*args, "--camera-size", "320x240", "--scenario", "turns", "-q"])
    assert r.exit_code == 0, r.output
    mcap = write_ros2_mcap(folder, root / "static.mcap", "static")
    (root / "ros1").mkdir()
    logs = {
        "folder": folder,
        "mcap": mcap,
        "bag": write_ros1_bag(mcap, root / "ros1" / "static.bag"),
        "db3": write_rosbag2(mcap, root / "static_db3"),
    }
    assert not bag_sidecars(logs["bag"]) and not bag_sidecars(logs["db3"])
    return logs


def _folder_mount(folder: Path, kind: str) -> np.ndarray:
    return np.asarray(yaml.safe_load((folder / f"{kind}.yaml").read_text())["T_body_sensor"])


def test_bag_and_db3_resolve_the_mcaps_tf_static_mounts(logs: dict) -> None:
    ref = open_source(logs["mcap"])
    for kind in ("bag", "db3"):
        src = open_source(logs[kind])
        assert isinstance(src, BagSource) and src.ros1 == (kind == "bag")
        for sensor, frame in (("camera", "camera_optical_frame"), ("sonar", "sonar_link")):
            m, want = src.mount(sensor), ref.mount(sensor)
            assert m.source == want.source == f"/tf_static base_link→{frame}", (kind, m.source)
            np.testing.assert_array_equal(m.T, want.T)
            # and the simulator's mount, written independently in ROS conventions
            np.testing.assert_allclose(m.T, _folder_mount(logs["folder"], sensor), atol=1e-12)
        edges = {(p, c, k) for p, c, k in src.mounts.edges_seen()}
        assert ("camera_link", "camera_optical_frame", "static") in edges, edges


def test_bag_and_db3_estimate_the_mcaps_csvs(logs: dict, tmp_path: Path) -> None:
    got = {}
    for kind in ("mcap", "bag", "db3"):
        out = tmp_path / kind
        r = CliRunner().invoke(cli, ["estimate", str(logs[kind]), "-o", str(out), "-q"])
        assert r.exit_code == 0, (kind, r.output)
        got[kind] = {n: (out / n).read_bytes() for n in CSVS}
        got[kind]["mounts"] = json.loads((out / "manifest.json").read_text())["mounts"]
    assert got["mcap"]["camera_estimates.csv"].count(b"\n") > 50
    assert got["mcap"]["sonar_estimates.csv"].count(b"\n") > 10
    for kind in ("bag", "db3"):
        assert got[kind] == got["mcap"], kind


def _with_sidecars(logs: dict, dst: Path, shift_m: float = 0.0, yaw_deg: float = 0.0) -> Path:
    """The .bag beside the folder's camera.yaml / sonar.yaml, the sonar moved ``shift_m``
    along body x and the camera turned ``yaw_deg`` about body z (in place)."""
    import shutil

    from uwfuse.geometry import rot_z

    dst.mkdir()
    bag = dst / "static.bag"
    shutil.copy(logs["bag"], bag)
    for kind in ("camera", "sonar"):
        y = yaml.safe_load((logs["folder"] / f"{kind}.yaml").read_text())
        T = np.asarray(y["T_body_sensor"], dtype=float)
        if kind == "sonar":
            T[0, 3] += shift_m
        else:
            T[:3, :3] = rot_z(np.radians(yaw_deg)) @ T[:3, :3]
        y["T_body_sensor"] = T.tolist()
        (dst / f"{kind}.yaml").write_text(yaml.safe_dump(y))
    return bag


def test_description_and_tf_static_disagreeing_warns(logs: dict, tmp_path: Path) -> None:
    """camera.yaml / sonar.yaml win over /tf_static; 2 cm or 1° apart is a warning naming
    both, 5 mm and 0.2° (within 1 cm / 0.5°) none."""
    src = open_source(_with_sidecars(logs, tmp_path / "far", shift_m=0.02, yaw_deg=1.0))
    cam, son = src.mount("camera"), src.mount("sonar")
    assert (cam.source, son.source) == ("camera.yaml beside the bag", "sonar.yaml beside the bag")
    assert son.T[0, 3] == pytest.approx(0.92, abs=1e-12)
    w = src.warnings.summary()["mount_disagrees_with_tf"]
    assert w["count"] == 2, w
    text = " | ".join(w["examples"])
    assert "sonar mount: sonar.yaml beside the bag (xyz [0.920, 0.000, -0.100] m" in text, text
    assert "and /tf_static base_link→sonar_link (xyz [0.900, 0.000, -0.100] m" in text, text
    assert "differ by 0.020 m and 0.00 deg; using sonar.yaml beside the bag" in text, text
    assert "differ by 0.000 m and 1.00 deg; using camera.yaml beside the bag" in text, text
    near = open_source(_with_sidecars(logs, tmp_path / "near", shift_m=0.005, yaw_deg=0.2))
    assert near.mount("sonar").T[0, 3] == pytest.approx(0.905, abs=1e-12)
    near.mount("camera")
    assert "mount_disagrees_with_tf" not in near.warnings.counts()
