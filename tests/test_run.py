"""``uwfuse run`` end to end on the bundled sample mission (issue: run and report)."""

from __future__ import annotations

import json
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from uwfuse.cli.main import cli
from uwfuse.io.trajectory import LATLON_COLUMNS, TRAJECTORY_COLUMNS

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "nominal_20s" / "mission.mcap"
#: the run fixture's --origin: an ice hole off McMurdo, world x 20° east of true north
ORIGIN = "-77.85,166.67,20"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    if not SAMPLE.exists():
        pytest.skip(f"sample mission missing: {SAMPLE}")
    out = tmp_path_factory.mktemp("run") / "sample"
    r = CliRunner().invoke(cli, ["run", str(SAMPLE), "-o", str(out), "--workers", "2",
                                 "--origin", ORIGIN], catch_exceptions=False)  # fmt: skip
    assert r.exit_code == 0, r.output
    (out.parent / "run_stderr.txt").write_text(r.stderr)
    return out


def test_run_prints_the_headline_result(run_dir):
    """The last lines on stderr: each run's unaligned ATE and final drift, as in metrics.json."""
    err = (run_dir.parent / "run_stderr.txt").read_text()
    m = json.loads((run_dir / "metrics.json").read_text())["trajectories"]["fused"]["evaluation"]
    rmse = m["ate"]["unaligned"]["translation_m"]["rmse"]
    tail = err.split("result:")[-1]
    assert f"fused: ATE RMSE {rmse:.3f} m (unaligned)" in tail
    assert f"final drift {m['drift']['final_pct']:.2f} %" in tail
    assert "sonar-only: ATE RMSE" in tail and "camera-only: ATE RMSE" in tail


def test_every_output_exists_and_parses(run_dir):
    for name in ("trajectory.csv", "baselines/sonar/trajectory.csv",
                 "baselines/camera/trajectory.csv"):  # fmt: skip
        df = pd.read_csv(run_dir / name)
        assert list(df.columns) == list(TRAJECTORY_COLUMNS + LATLON_COLUMNS) and len(df) == 600
        cov = np.load((run_dir / name).with_name("trajectory_cov.npy"))
        assert cov.shape == (600, 6, 6) and np.isfinite(cov).all()
        tum = np.loadtxt((run_dir / name).with_name("trajectory.tum"))
        assert tum.shape == (600, 8)
    for name in ("estimates/sonar_estimates.csv", "estimates/camera_estimates.csv",
                 "ground_truth.csv"):  # fmt: skip
        assert len(pd.read_csv(run_dir / name)) > 100
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert set(metrics["trajectories"]) == {"fused", "sonar_only", "camera_only"}
    assert metrics["schema"] == "uwfuse.metrics/1"
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert manifest["schema"] == "uwfuse.run-manifest/1"
    estimates_manifest = json.loads((run_dir / "estimates" / "manifest.json").read_text())
    assert estimates_manifest["schema"] == "uwfuse.estimate-manifest/1"
    assert manifest["version"] and len(manifest["inputs"][0]["sha256"]) == 64
    assert manifest["inputs"][0]["size_bytes"] == SAMPLE.stat().st_size
    assert {"estimate", "fuse_fused", "evaluate", "report"} <= set(manifest["stage_timings"])
    assert manifest["config"]["fuse"]["noise"]["inlier_threshold"] == 200
    figures = sorted(p.name for p in (run_dir / "figures").glob("*.png"))
    assert len(figures) >= 5

    class Imgs(HTMLParser):
        srcs: list[str] = []

        def handle_starttag(self, tag, attrs):
            if tag == "img":
                self.srcs.append(dict(attrs)["src"])

    p = Imgs()
    page = (run_dir / "report.html").read_text()
    p.feed(page)
    # the page names the run folder, not the staging folder it was built in
    assert "<h1>uwfuse report: sample</h1>" in page and ".partial" not in page
    assert len(p.srcs) >= len(figures) and all(
        s.startswith("data:image/png;base64,") for s in p.srcs
    )

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(run_dir / "trajectory.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        topics = {ch.topic for _, ch, _, _ in reader.iter_decoded_messages()}
    assert topics == {"/tf", "/tf_static", "/uwfuse/pose", "/uwfuse/path"} | {
        f"/uwfuse/{k}/{m}"
        for k in ("baselines/sonar", "baselines/camera", "ground_truth")
        for m in ("pose", "path")
    }


def test_fused_drifts_less_than_sonar_only_and_near_camera_only(run_dir):
    """With the default (calibrated) table the fused run drifts less than sonar-only and stays
    within 5 % of camera-only's drift and ATE (measured 3.85 against 3.71 %, ATE 0.266 against
    0.260 m): that run already has the sonar's speed for its scale (Eq. 8), and the fusion adds
    the sonar's yaw and, across the camera's direction, little. Issue 4's ordering (fused ahead
    of both) holds with Table I (below), not with calibrated weights on this one dive."""
    m = json.loads((run_dir / "metrics.json").read_text())["trajectories"]
    ate = {k: v["evaluation"]["ate"]["unaligned"]["translation_m"]["rmse"] for k, v in m.items()}
    drift = {k: v["evaluation"]["drift"]["final_pct"] for k, v in m.items()}
    print("ATE rmse (m, start pose known):", ate, "final drift %:", drift)
    assert drift["fused"] < drift["sonar_only"] and drift["fused"] < 1.05 * drift["camera_only"]
    assert ate["fused"] < ate["sonar_only"] and ate["fused"] < 1.05 * ate["camera_only"]


def test_table_i_keeps_issue_4s_ordering_on_the_sample(run_dir):
    """Issue 4's criterion, on the noise table it was set on: the sample's estimates re-fused
    with ``noise_table = "config"`` (the paper's Table I with the direction floor) drift less
    than camera-only (measured 3.63 against 3.71 %)."""
    from uwfuse.calibrate.shipped import CALIBRATED_320X240, check_for
    from uwfuse.evaluate.summary import evaluate_trajectory
    from uwfuse.fuse import fuse_estimates
    from uwfuse.fuse.config import FuseConfig
    from uwfuse.fuse.pipeline import read_estimates_dir
    from uwfuse.io.trajectory import read_ground_truth
    from uwfuse.pipeline import fuse_config_of_run

    used = json.loads((run_dir / "manifest.json").read_text())["config"]["fuse"]
    # the default picked the table calibrated at the sample's 320×240
    assert used["noise_table"] == "auto" and check_for(used["noise"]) is CALIBRATED_320X240
    cfg = fuse_config_of_run(run_dir, FuseConfig(noise_table="config"))
    sonar, camera = read_estimates_dir(run_dir / "estimates", ("sonar", "camera"))
    gt = read_ground_truth(run_dir / "ground_truth.csv")
    got = {
        name: evaluate_trajectory(fuse_estimates(sonar, camera, cfg, sensors=s).trajectory, gt)[
            "drift"
        ]["final_pct"]
        for name, s in {"fused": ("sonar", "camera"), "camera_only": ("camera",)}.items()
    }
    print("Table I, final drift %:", got)
    assert got["fused"] < got["camera_only"]


def test_report_regenerates_from_the_run_folder(run_dir, tmp_path):
    out = tmp_path / "again.html"
    r = CliRunner().invoke(cli, ["report", str(run_dir), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert out.stat().st_size > 10_000


def test_existing_run_folder_needs_overwrite(run_dir):
    r = CliRunner().invoke(cli, ["run", str(SAMPLE), "-o", str(run_dir)])
    assert r.exit_code == 1 and "--overwrite" in r.stderr


def test_camera_tracker_re_detects_before_the_inlier_threshold(run_dir):
    """The tracker tops its corners up before the next pair can fall below the fusion's
    inlier threshold, so the sample has no weak camera pair and no camera outage window
    (re-detecting only once below 200 left 7 pairs at 195–199 inliers, 7 "outages")."""
    from uwfuse.evaluate.sensors import stream_summary
    from uwfuse.report.rundir import load_run

    data = load_run(run_dir)
    cam = data.camera
    s = stream_summary(cam.t0, cam.t1, cam.inliers, data.inlier_threshold)
    print(f"camera inliers min {np.min(cam.inliers)}, weak pairs {s['weak_pairs']}")
    assert data.inlier_threshold == 200
    assert s["weak_pairs"] == 0 and s["outage_windows"] == 0 and s["failed_pairs"] == 0
    assert np.min(cam.inliers) >= 200 and np.max(cam.inliers) > 350  # re-detects, not saturated


def test_camera_direction_agrees_with_the_fused_lens_motion(run_dir):
    """The camera reads its lens's direction; the fused body origin's motion differs from the
    lens's by the 0.4 m lever arm's swing in turns. Compared as ``fuse`` applies the mount,
    the median disagreement over the dive is 0.11° (2026-12-18); ignoring the mount, the
    slow turn after 15 s reads 14° (median), as if the camera failed there."""
    from uwfuse.evaluate.sensors import camera_disagreement
    from uwfuse.report.rundir import load_run

    data = load_run(run_dir)
    arm = data.camera_lever_arm_m
    assert arm == pytest.approx((0.4, 0.0, -0.15))
    with_arm = camera_disagreement(data.fused, data.camera, arm)
    without = camera_disagreement(data.fused, data.camera)
    late = with_arm["t"] - data.fused.t[0] > 15.0
    med = np.nanmedian(with_arm["direction_deg"])
    med_late = np.nanmedian(with_arm["direction_deg"][late])
    print(f"camera direction disagreement median {med:.3f} deg, after 15 s {med_late:.3f} deg")
    assert med <= 2.0 and med_late <= 2.0
    assert np.nanmedian(without["direction_deg"][late]) > 5.0
    np.testing.assert_allclose(with_arm["rotation_deg"], without["rotation_deg"])


def test_fuse_with_ground_truth_starts_where_run_does(run_dir, tmp_path):
    """``uwfuse fuse --ground-truth`` sets the prior as ``run`` does: on the sample dive, which
    starts 6 m deep (not at the origin), its unaligned ATE equals the run's; ``--start-pose``
    at that pose gives the same trajectory; without either the start is the origin and the
    ATE is the depth off. The run folder carries the ground truth as TUM too."""
    from uwfuse.evaluate.metrics import ate
    from uwfuse.evaluate.summary import associate_for_evaluation
    from uwfuse.io.trajectory import read_ground_truth, read_trajectory, read_tum

    gt_csv = run_dir / "ground_truth.csv"
    gt = read_ground_truth(gt_csv)
    tum = read_tum(run_dir / "ground_truth.tum")
    np.testing.assert_allclose(tum.positions_xyz, gt.positions_xyz, atol=1e-6)
    m = json.loads((run_dir / "metrics.json").read_text())["trajectories"]["fused"]
    run_ate = m["evaluation"]["ate"]["unaligned"]["translation_m"]["rmse"]

    def fused_ate(*args: str) -> tuple[float, np.ndarray]:
        out = tmp_path / f"t{len(list(tmp_path.iterdir()))}.csv"
        r = CliRunner().invoke(cli, ["fuse", str(run_dir / "estimates"), "-o", str(out), *args])
        assert r.exit_code == 0, r.output
        e, g, _ = associate_for_evaluation(read_trajectory(out), gt)
        return ate(e, g, align_se3=False)["translation_m"]["rmse"], e.positions_xyz

    start = gt.positions_xyz[0]
    assert np.linalg.norm(start) > 5.0  # not the origin
    with_gt, p_gt = fused_ate("--ground-truth", str(gt_csv))
    print(f"unaligned ATE: run {run_ate:.6f} m, fuse --ground-truth {with_gt:.6f} m")
    assert with_gt == pytest.approx(run_ate, rel=1e-6)
    t0 = pd.read_csv(run_dir / "estimates" / "camera_estimates.csv").iloc[0, 0]
    i = int(np.argmin(np.abs(gt.t - t0)))
    pose = [*gt.positions_xyz[i], *np.degrees(gt.orientations_rpy[i])]
    _, p_pose = fused_ate("--start-pose", ",".join(f"{v:.12g}" for v in pose))
    np.testing.assert_allclose(p_pose, p_gt, atol=1e-6)
    at_origin, _ = fused_ate()
    assert at_origin > 3.0 * run_ate
    r = CliRunner().invoke(cli, ["fuse", str(run_dir / "estimates"), "--start-pose", "1,2"])
    assert r.exit_code == 2 and "--start-pose" in r.output


def test_run_origin_places_every_track_on_earth(run_dir):
    """``--origin``: each trajectory.csv has latitude/longitude from its x, y, z and a
    GeoJSON LineString ([lon, lat], RFC 7946) beside it; the manifest records the origin."""
    import json

    from uwfuse.geodesy import Origin, world_to_latlon

    origin = Origin.parse(ORIGIN)
    for folder in (run_dir, run_dir / "baselines" / "sonar", run_dir / "baselines" / "camera"):
        df = pd.read_csv(folder / "trajectory.csv")
        lat, lon = world_to_latlon(df[["x_m", "y_m", "z_m"]].to_numpy(), origin)
        np.testing.assert_allclose(df["latitude_deg"], lat, atol=1e-9)
        np.testing.assert_allclose(df["longitude_deg"], lon, atol=1e-9)
        assert abs(df["latitude_deg"] + 77.85).max() < 0.01  # within ~1 km of the hole
        gj = json.loads((folder / "trajectory.geojson").read_text())
        coords = np.array(gj["features"][0]["geometry"]["coordinates"])
        np.testing.assert_allclose(coords, df[["longitude_deg", "latitude_deg"]], atol=1e-8)
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert manifest["origin"] == {"lat_deg": -77.85, "lon_deg": 166.67, "heading_deg": 20.0}


def test_trajectory_mcap_stamps_equal_camera_frames_to_the_ns(run_dir):
    """Every fused pose, /tf and path stamp in trajectory.mcap is an input camera frame's
    header stamp (the MCAP's own) to the ns, and the body frame hangs off world_ned; so are
    the times of trajectory.csv and trajectory.tum, read as decimals."""
    from decimal import Decimal

    stamps, cam = _mcap_and_camera_stamps(run_dir)
    assert len(stamps["/uwfuse/pose"]) == len(cam) == 600
    # a float at 1.7e9 s resolves 0.24 µs: these stamps are not all on that grid
    assert np.any(cam != np.round(cam / 1e9 * 1e9).astype(np.int64))
    for topic in ("/uwfuse/pose", "/tf", "/uwfuse/path"):
        assert stamps[topic] == cam.tolist(), topic
    for name, sep in (("trajectory.csv", ","), ("trajectory.tum", " ")):
        lines = (run_dir / name).read_text().splitlines()[name.endswith(".csv") :]
        t = [int(Decimal(line.split(sep)[0]) * 10**9) for line in lines]
        assert t == cam.tolist(), name


def _mcap_and_camera_stamps(run_dir):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    def ns(st):
        return st.sec * 10**9 + st.nanosec

    stamps: dict[str, list[int]] = {}
    with open(run_dir / "trajectory.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, ch, _, ros in reader.iter_decoded_messages():
            if ch.topic == "/tf":
                (tf,) = ros.transforms
                assert (tf.header.frame_id, tf.child_frame_id) == ("world_ned", "base_link")
                stamps.setdefault("/tf", []).append(ns(tf.header.stamp))
            elif ch.topic in ("/uwfuse/pose", "/uwfuse/path"):
                assert ros.header.frame_id == "world_ned"
                stamps.setdefault(ch.topic, []).append(ns(ros.header.stamp))
    with open(SAMPLE, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        cam = np.array([ns(ros.header.stamp) for _, _, _, ros in reader.iter_decoded_messages(
            topics=["/camera/image_raw/compressed"])])  # fmt: skip
    return stamps, cam
