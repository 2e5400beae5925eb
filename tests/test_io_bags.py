"""ROS 1 bags and rosbag2 recordings (issue 20, "Bags").

One simulated dive (4 s, 320×240 camera) is written by the simulator to MCAP, then rewritten
with ``rosbags``' own writers (tests/helpers/bags.py: no uwfuse code) as a ROS 1 bag (ROS 1
definitions: ``CameraInfo`` ``D``/``K``, ``Header.seq``; payloads in ROS 1 serialization) and
as rosbag2 recordings (sqlite3 and mcap storage, CDR). The pixels are the same bytes, so
``estimate`` must give byte-identical CSVs. Bags have no metadata records: the MCAP's
``uwfuse.camera`` / ``uwfuse.sonar`` records (the mounts) are written as the camera.yaml /
sonar.yaml beside each bag, the place the bag reader reads them from.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tests.helpers.bags import write_ros1_bag, write_rosbag2, write_sidecars
from uwfuse.cli.main import cli
from uwfuse.errors import InputError
from uwfuse.estimate.config import EstimateConfig
from uwfuse.estimate.pipeline import run_estimate
from uwfuse.io.bag_reader import BagSource
from uwfuse.io.config import InputConfig
from uwfuse.io.mounts import Mount, mount_record
from uwfuse.io.sources import open_source

CSVS = ("camera_estimates.csv", "sonar_estimates.csv")
TF = "tf2_msgs/msg/TFMessage"


@pytest.fixture(scope="module")
def dive(tmp_path_factory) -> dict[str, Path]:
    """The dive as MCAP, ROS 1 bag (+ sidecars beside it), rosbag2 sqlite3 directory and
    rosbag2 mcap directory (each with its sidecars inside)."""
    root = tmp_path_factory.mktemp("bags")
    sim = root / "sim"
    args = ["simulate", str(sim), "--duration", "4", "--format", "mcap"]
    r = CliRunner().invoke(cli, [*args, "--camera-size", "320x240"])
    assert r.exit_code == 0, r.output
    mcap = sim / "mission.mcap"
    (root / "ros1").mkdir()
    paths = {
        "mcap": mcap,
        "bag": write_ros1_bag(mcap, root / "ros1" / "dive.bag"),
        "db3": write_rosbag2(mcap, root / "dive_db3"),
        "r2mcap": write_rosbag2(mcap, root / "dive_mcap", storage="mcap"),
    }
    for folder in (root / "ros1", paths["db3"], paths["r2mcap"]):
        names = sorted(p.name for p in write_sidecars(mcap, folder))
        assert names == ["camera.yaml", "sonar.yaml"]
    return paths


def _estimate(path: Path, out: Path) -> dict[str, bytes]:
    run_estimate(path, out, EstimateConfig(), workers=1)
    return {n: (out / n).read_bytes() for n in CSVS}


def test_bag_and_db3_give_the_mcap_csvs(dive, tmp_path):
    """The acceptance test: estimate on the ROS 1 bag and on the rosbag2 .db3 writes the
    same bytes as on the MCAP, and records the mounts read from the sidecars."""
    want = _estimate(dive["mcap"], tmp_path / "mcap")
    assert want["camera_estimates.csv"].count(b"\n") > 50
    assert want["sonar_estimates.csv"].count(b"\n") > 10
    for kind in ("bag", "db3"):
        got = _estimate(dive[kind], tmp_path / kind)
        for name in CSVS:
            assert got[name] == want[name], (kind, name)
    man = {
        k: json.loads((tmp_path / k / "manifest.json").read_text()) for k in ("mcap", "bag", "db3")
    }
    for kind in ("bag", "db3"):
        assert man[kind]["T_body_sensor"] == man["mcap"]["T_body_sensor"]
        assert man[kind]["topics"] == man["mcap"]["topics"]


@pytest.mark.parametrize("kind", ["bag", "db3", "r2mcap", "lone_db3"])
def test_frames_times_and_sensors_match_the_mcap(dive, kind):
    """Every reader view equals the MCAP reader's: times, the first frames' pixels,
    intrinsics, mounts (from the sidecars), sonar geometry and ground truth."""
    path = dive["db3"] / "dive_db3.db3" if kind == "lone_db3" else dive[kind]
    src, ref = open_source(path), open_source(dive["mcap"])
    assert isinstance(src, BagSource) and src.ros1 == (kind == "bag")
    assert (src.camera_topic, src.sonar_topic) == (ref.camera_topic, ref.sonar_topic)
    np.testing.assert_array_equal(src.camera_times(), ref.camera_times())
    np.testing.assert_array_equal(src.sonar_times(), ref.sonar_times())
    a, b = src.camera_info(), ref.camera_info()
    for field in ("K", "D", "T_body_sensor"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert b.T_body_sensor[0, 3] == 0.4  # the simulator's camera mount, not the default
    g, h = src.sonar_geometry(), ref.sonar_geometry()
    np.testing.assert_array_equal(g.ranges_m, h.ranges_m)
    np.testing.assert_array_equal(g.bearings_rad, h.bearings_rad)
    np.testing.assert_array_equal(g.T_body_sensor, h.T_body_sensor)
    assert g.vertical_aperture_rad == h.vertical_aperture_rad
    t = ref.camera_times()
    window = (int(t[10]), int(t[14]))
    for x, y in zip(src.iter_camera(*window), ref.iter_camera(*window), strict=True):
        assert x.t_ns == y.t_ns and np.array_equal(x.image, y.image)
    for x, y in zip(list(src.iter_sonar())[:3], list(ref.iter_sonar())[:3], strict=True):
        assert x.t_ns == y.t_ns and np.array_equal(x.image, y.image)
    gt, gt_ref = src.ground_truth(), ref.ground_truth()
    np.testing.assert_array_equal(gt.t_ns, gt_ref.t_ns)
    np.testing.assert_array_equal(gt.positions_xyz, gt_ref.positions_xyz)
    nav, nav_ref = src.navigation(), ref.navigation()
    assert nav.sensors() == nav_ref.sensors() == ("depth", "attitude", "dvl", "ins")
    np.testing.assert_array_equal(nav.depth.depth_m, nav_ref.depth.depth_m)
    np.testing.assert_array_equal(nav.attitude.t_ns, nav_ref.attitude.t_ns)
    np.testing.assert_array_equal(nav.attitude.roll_rad, nav_ref.attitude.roll_rad)
    np.testing.assert_array_equal(nav.dvl.v_mps, nav_ref.dvl.v_mps)
    np.testing.assert_array_equal(nav.ins.positions_xyz, nav_ref.ins.positions_xyz)


def _xyz_rpy(m: Mount) -> tuple[float, ...]:
    """A mount as the config's [x, y, z, roll_deg, pitch_deg, yaw_deg]."""
    r = mount_record(m)
    return (*r["xyz_m"], *r["rpy_deg"])


def test_without_sidecars_the_config_mounts_are_used(dive, tmp_path):
    """A bag alone, without tf and sidecars, has no mounts: an error naming where it looked,
    unless the [input] config sets them."""
    bag = tmp_path / "dive.bag"
    shutil.copy(dive["bag"], bag)
    with pytest.raises(InputError, match="camera.yaml beside the bag, /tf_static"):
        open_source(bag).camera_info()
    cfg = InputConfig(camera_extrinsic=(0.4, 0.0, -0.15, 180.0, 0.0, 90.0))
    T = open_source(bag, cfg).camera_info().T_body_sensor
    np.testing.assert_allclose(T, open_source(dive["mcap"]).camera_info().T_body_sensor, atol=1e-12)


def test_rosbag2_without_definitions_uses_the_stores(dive, tmp_path):
    """A .db3 whose message_definitions table is empty (rosbag2 before Iron): the standard
    types from rosbags' humble store, ProjectedSonarImage from uwfuse's msgdefs."""
    db3 = tmp_path / "old.db3"
    shutil.copy(dive["db3"] / "dive_db3.db3", db3)
    with sqlite3.connect(db3) as con:
        assert con.execute("SELECT COUNT(*) FROM message_definitions").fetchone()[0] >= 4
        con.execute("DELETE FROM message_definitions")
    ref = open_source(dive["mcap"])
    mounts = {f"{k}_extrinsic": _xyz_rpy(ref.mount(k)) for k in ("camera", "sonar")}
    src = open_source(db3, InputConfig(**mounts))
    first, want = next(src.iter_sonar()), next(ref.iter_sonar())
    assert np.array_equal(first.image, want.image)
    np.testing.assert_array_equal(first.geometry.bearings_rad, want.geometry.bearings_rad)
    assert np.array_equal(next(src.iter_camera()).image, next(ref.iter_camera()).image)
    np.testing.assert_array_equal(src.camera_info().K, ref.camera_info().K)


def test_tf_static_messages_for_the_mount_resolution(dive, tmp_path):
    """The /tf_static messages of a bag, as (log time ns, TFMessage) with their transforms."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)  # has no tf2_msgs: its one-line definition
    ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF))
    m = ts.types
    stamp = m["builtin_interfaces/msg/Time"](sec=1_700_000_000, nanosec=5)
    tf = m["geometry_msgs/msg/TransformStamped"](
        header=m["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id="base_link"),
        child_frame_id="sonar_link",
        transform=m["geometry_msgs/msg/Transform"](
            translation=m["geometry_msgs/msg/Vector3"](x=0.9, y=0.0, z=0.1),
            rotation=m["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )
    msg = m[TF](transforms=[tf])
    t0 = 1_700_000_000_000_000_000
    bag = write_ros1_bag(dive["mcap"], tmp_path / "tf.bag", [("/tf_static", TF, t0, msg, ts)])
    got = BagSource(bag, InputConfig()).tf_static_messages()
    assert len(got) == 1 and got[0][0] == t0
    (tr,) = got[0][1].transforms
    assert (tr.header.frame_id, tr.child_frame_id) == ("base_link", "sonar_link")
    assert (tr.transform.translation.x, tr.transform.translation.z) == (0.9, 0.1)
    assert tr.header.stamp.nanosec == 5
    assert open_source(dive["mcap"]).tf_static_messages() == []


def test_inspect_describes_a_bag(dive):
    r = CliRunner().invoke(cli, ["inspect", str(dive["bag"]), "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output)
    rows = {s["stream"]: s for s in doc["streams"]}
    ref = json.loads(CliRunner().invoke(cli, ["inspect", str(dive["mcap"]), "--json"]).output)
    assert rows == {s["stream"]: s for s in ref["streams"]}
    assert rows["/sonar/image"]["type"] == "marine_acoustic_msgs/msg/ProjectedSonarImage"
    assert rows["/camera/image_raw/compressed"]["count"] == 120
    assert (doc["camera"], doc["sonar"]) == ("/camera/image_raw/compressed", "/sonar/image")
    r = CliRunner().invoke(cli, ["inspect", str(dive["db3"])])
    assert r.exit_code == 0, r.output
    assert "estimate would use: camera /camera/image_raw/compressed, sonar /sonar/image" in r.output


def test_truncated_and_foreign_bags_are_input_errors(dive, tmp_path):
    """Cut or foreign .bag / .db3 files: exit 1 with one line naming the file and why."""
    bag = dive["bag"].read_bytes()
    db3 = (dive["db3"] / "dive_db3.db3").read_bytes()
    cases = {
        "cut.bag": (bag[: len(bag) // 2], r"cut\.bag: not a readable ROS 1 bag: Bag index looks"),
        "text.bag": (b"not a bag\n" * 10, r"text\.bag: not a readable ROS 1 bag: File magic"),
        "cut.db3": (
            db3[: len(db3) // 2],
            r"cut\.db3: not a readable rosbag2 recording: .*malformed",
        ),
        "text.db3": (b"x" * 1000, r"text\.db3: not a readable rosbag2 recording: .*not a database"),
    }
    for name, (data, pattern) in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(InputError, match=pattern):
            open_source(p)
        for cmd in (["inspect", str(p)], ["estimate", str(p), "-o", str(tmp_path / "o")]):
            r = CliRunner().invoke(cli, cmd)
            assert r.exit_code == 1, (name, r.output)
            lines = [ln for ln in r.output.splitlines() if ln.strip()]
            assert len(lines) == 1 and "Traceback" not in r.output, (name, r.output)


def _read_all(path: Path) -> None:
    """Everything estimate reads of a source."""
    src = open_source(path)
    if src.has_camera():
        src.camera_times()
        src.camera_info()
        for _ in src.iter_camera():
            pass
    if src.has_sonar():
        src.sonar_times()
        for _ in src.iter_sonar():
            pass
    src.ground_truth()
    src.streams()


def _byte_flip_cases(n: int):
    @pytest.mark.parametrize("kind", [".bag", ".db3"])
    def test(tmp_path, kind):
        """Seeded byte flips (1, 5 or 50 bytes) anywhere in a tiny bag: every reader view
        returns, or raises an InputError of one line; never another exception."""
        from tests.helpers.missions import tiny_mission

        mcap = tiny_mission(tmp_path / "m", duration_s=0.5) / "mission.mcap"
        if kind == ".bag":
            good = write_ros1_bag(mcap, tmp_path / "good.bag").read_bytes()
        else:
            good = (write_rosbag2(mcap, tmp_path / "r2") / "r2.db3").read_bytes()
        rng = np.random.default_rng(20)
        for k in range(n):
            data = bytearray(good)
            at = rng.integers(0, len(data), int(rng.choice([1, 5, 50])))
            data_at = rng.integers(0, 256, len(at))
            for i, v in zip(at, data_at, strict=True):
                data[i] = int(v)
            p = tmp_path / f"flip{k}{kind}"
            p.write_bytes(bytes(data))
            try:
                _read_all(p)
            except InputError as e:
                assert "\n" not in str(e), str(e)

    return test


test_byte_flips = _byte_flip_cases(12)
test_byte_flips_long = pytest.mark.slow(_byte_flip_cases(300))
