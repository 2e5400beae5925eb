"""The report: figures and one self-contained report.html from a synthetic run folder."""

from __future__ import annotations

import base64
import json
import shutil
import subprocess

import numpy as np
import pytest

from tests.helpers.run_folder import ReportParser, make_run_dir, parse_report, survey
from uwfuse.errors import InputError
from uwfuse.evaluate import evaluate_run
from uwfuse.evaluate.associate import poses_se3
from uwfuse.evaluate.metrics import _rel
from uwfuse.geometry import matrix_to_rpy_batch
from uwfuse.io.estimates import (
    CameraEstimates,
    SonarEstimates,
)
from uwfuse.io.trajectory import Trajectory, write_trajectory
from uwfuse.report import load_run, make_figures, write_report

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _check_images(p: ReportParser) -> None:
    assert p.imgs
    for a in p.imgs:
        src = a["src"]
        assert src.startswith("data:image/png;base64,"), src[:40]
        raw = base64.b64decode(src.split(",", 1)[1], validate=True)
        assert raw.startswith(PNG_MAGIC) and len(raw) > 5000


def test_full_report_is_well_formed_and_self_contained(tmp_path):
    run = make_run_dir(tmp_path)
    out = write_report(run)
    assert out == run / "report.html"
    p = parse_report(out)
    assert not p.errors and not p.stack, (p.errors, p.stack)
    assert not p.external, p.external
    _check_images(p)
    names = {a["alt"] for a in p.imgs}
    assert names == {"top_view", "depth", "std_dev", "inliers", "disagreement", "errors"}
    for h in ("Summary", "Trajectory", "Uncertainty", "Sensor health", "Accuracy",
              "Run details", "Configuration", "Inputs", "Stage timings", "Warnings"):  # fmt: skip
        assert h in p.headings, (h, p.headings)
    text = out.read_text(encoding="utf-8")
    # metrics table carries the numbers of metrics.json
    m = json.loads((run / "metrics.json").read_text())
    ate = m["trajectories"]["fused"]["evaluation"]["ate"]["unaligned"]["translation_m"]["rmse"]
    assert f'<td class="best">{ate:.4g}</td>' in text  # fused best on this run, and bold
    assert text.count('<td class="best">0</td>') == 0  # ties (exact rotations) not bold
    assert "sonar only" in text and "camera only" in text and "ANEES" in text
    assert "inlier_threshold = 200" in text  # the config, as TOML
    assert "ab" * 32 in text and "estimate_s" in text
    # figures written beside it
    assert sorted(x.name for x in (run / "figures").glob("*.png")) == sorted(
        f"{n}.png" for n in names
    )


def test_metrics_table_headers_for_the_keys_uwfuse_run_writes(tmp_path):
    """``uwfuse run`` keys the baselines ``sonar_only`` / ``camera_only`` in metrics.json; the
    table header reads "sonar only" / "camera only", not the raw keys."""
    run = make_run_dir(tmp_path)
    path = run / "metrics.json"
    m = json.loads(path.read_text())
    m["trajectories"] = {
        {"sonar": "sonar_only", "camera": "camera_only"}.get(k, k): v
        for k, v in m["trajectories"].items()
    }
    path.write_text(json.dumps(m, allow_nan=False), encoding="utf-8")
    text = write_report(run).read_text(encoding="utf-8")
    head = '<tr><th class="k">metric</th><th>fused</th><th>sonar only</th><th>camera only</th></tr>'
    assert head in text
    assert "<th>sonar_only</th>" not in text and "<th>camera_only</th>" not in text


def test_sensor_summary_finds_the_outages(tmp_path):
    from uwfuse.evaluate.sensors import (
        camera_disagreement,
        outage_windows,
        sonar_disagreement,
        stream_summary,
    )

    run = make_run_dir(tmp_path)
    data = load_run(run)
    w = outage_windows(data.camera.t0, data.camera.t1, data.camera.inliers, 200)
    assert len(w) == 1
    assert w[0] == pytest.approx((data.camera.t0[200], data.camera.t1[259]))
    s = stream_summary(data.camera.t0, data.camera.t1, data.camera.inliers)
    assert s["frames"] == 601 and s["failed_pairs"] == 1 and s["weak_pairs"] == 60
    assert s["rate_hz"] == pytest.approx(10.0) and s["outage_total_s"] == pytest.approx(6.0)
    # disagreement against the fused run: the blunder stands out, the rest is small
    d = sonar_disagreement(data.fused, data.sonar)
    assert np.nanargmax(d["translation_m"]) == 165
    assert d["translation_m"][165] > 0.4
    c = camera_disagreement(data.fused, data.camera)
    assert np.isnan(c["direction_deg"][230]) and np.isnan(c["rotation_deg"][230])
    # the fused run is gt + a 2 cm random walk: rotation agrees exactly, direction roughly
    assert np.nanmax(c["rotation_deg"]) < 1e-6
    assert np.nanmedian(c["direction_deg"]) < 30


def test_disagreement_is_zero_against_truth(tmp_path):
    """With the ground truth as 'fused' and exact estimates the disagreement vanishes, and the
    batched relative motion equals geometry.relative_T pair by pair."""
    from uwfuse.evaluate.sensors import fused_relative_motion, sonar_disagreement
    from uwfuse.geometry import make_T, relative_T, rpy_to_matrix

    gt = survey(101, 0.1)
    T = poses_se3(gt)
    rel = fused_relative_motion(gt, gt.t[:-1], gt.t[1:])
    for k in (0, 50, 99):
        Ta = make_T(rpy_to_matrix(*gt.orientations_rpy[k]), gt.positions_xyz[k])
        Tb = make_T(rpy_to_matrix(*gt.orientations_rpy[k + 1]), gt.positions_xyz[k + 1])
        np.testing.assert_allclose(rel[k], relative_T(Ta, Tb), atol=1e-9)
    r = _rel(T[:-1], T[1:])
    est = SonarEstimates(gt.t[:-1], gt.t[1:], r[:, :2, 3], np.arctan2(r[:, 1, 0], r[:, 0, 0]),
                         np.full(100, 300))  # fmt: skip
    d = sonar_disagreement(gt, est)
    assert np.max(d["translation_m"]) < 1e-9 and np.max(np.abs(d["yaw_deg"])) < 1e-9


def test_report_without_ground_truth_or_baselines(tmp_path):
    run = make_run_dir(tmp_path, ground_truth=False, baselines=False)
    (run / "manifest.json").unlink()
    (run / "metrics.json").unlink()
    out = write_report(run, tmp_path / "elsewhere" / "r.html")
    p = parse_report(out)
    assert not p.errors and not p.stack
    _check_images(p)
    names = {a["alt"] for a in p.imgs}
    assert "errors" not in names and {"top_view", "std_dev", "inliers"} <= names
    text = out.read_text(encoding="utf-8")
    assert "No ground truth for this run" in text
    assert "no sonar-only baseline" in text and "no camera-only baseline" in text
    assert "manifest.json missing" in text and "metrics.json missing" in text
    assert "ATE RMSE" not in text


def test_report_with_missing_estimates_and_covariance(tmp_path):
    run = make_run_dir(tmp_path)
    shutil.rmtree(run / "estimates")
    (run / "trajectory_cov.npy").unlink()
    shutil.rmtree(run / "baselines")
    figs = make_figures(run)
    assert set(figs) == {"top_view", "depth", "errors"}
    for f in figs.values():
        assert f.read_bytes().startswith(PNG_MAGIC)
    out = write_report(run)
    text = out.read_text(encoding="utf-8")
    assert "no sonar inlier/disagreement figures" in text
    assert "No covariances in the run folder" in text


def test_not_a_run_folder(tmp_path):
    with pytest.raises(InputError, match="not a run folder"):
        write_report(tmp_path)
    with pytest.raises(InputError, match="not a run folder"):
        load_run(tmp_path / "nope")


def test_report_of_a_real_fused_run(tmp_path):
    """The report on trajectories from uwfuse.fuse itself (fused and single-sensor runs)."""
    import dataclasses

    fuse_pipeline = pytest.importorskip("uwfuse.fuse.pipeline", reason="fuse not merged")
    from uwfuse.fuse.config import FuseConfig
    from uwfuse.io.trajectory import read_ground_truth

    run = make_run_dir(tmp_path)
    g = read_ground_truth(run / "ground_truth.csv")
    (r, p, y), (x, e, z) = np.degrees(g.orientations_rpy[0]), g.positions_xyz[0]
    cfg = FuseConfig()
    cfg = dataclasses.replace(cfg, prior=dataclasses.replace(
        cfg.prior, x_m=x, y_m=e, z_m=z, roll_deg=r, pitch_deg=p, yaw_deg=y))  # fmt: skip
    fuse_pipeline.run_fuse(run / "estimates", run / "trajectory.csv", cfg, overwrite=True)
    for s in ("sonar", "camera"):
        fuse_pipeline.run_fuse(run / "estimates", run / "baselines" / s / "trajectory.csv", cfg,
                               overwrite=True, sensors=(s,))  # fmt: skip
    (run / "metrics.json").unlink()  # recomputed by the report
    out = write_report(run)
    p = parse_report(out)
    assert not p.errors and len(p.imgs) == 6
    data = load_run(run)
    m = evaluate_run(data.fused, data.baselines, data.ground_truth)
    sd = {k: v["final_position_sd_m"] for k, v in m["trajectories"].items()}
    assert sd["fused"] < sd["sonar"] and sd["fused"] < sd["camera"]  # information only adds
    ate = m["trajectories"]["fused"]["evaluation"]["ate"]["unaligned"]["translation_m"]["rmse"]
    assert ate < 5.0  # 140 m survey, start pose known


def test_camera_disagreement_takes_the_lever_arm_out():
    """A lens 0.4 m ahead of the body origin on a turning survey: its direction is that of
    the lens's motion, t + R·p − p. Against the body's truth the disagreement is 0 (rounding)
    with the lever arm and large in the tight turns without it."""
    from uwfuse.evaluate.sensors import camera_disagreement

    gt = survey(601, 0.1)
    T = poses_se3(gt)
    rel = _rel(T[:-1], T[1:])
    p = np.array([0.4, 0.0, -0.15])
    lens = rel[:, :3, 3] + rel[:, :3, :3] @ p - p
    u = lens / np.linalg.norm(lens, axis=1)[:, None]
    cam = CameraEstimates(gt.t[:-1], gt.t[1:], u, matrix_to_rpy_batch(rel[:, :3, :3]),
                          np.full(600, 300))  # fmt: skip
    good = camera_disagreement(gt, cam, tuple(p))
    assert np.nanmax(good["direction_deg"]) < 1e-4  # arccos near 1: ~1e-6 deg
    bad = camera_disagreement(gt, cam)
    assert np.nanmax(bad["direction_deg"]) > 1.0
    assert np.nanmax(np.abs(bad["direction_deg"] - good["direction_deg"])) > 1.0


def test_report_marks_unobserved_axes_and_says_what_cards_measure(tmp_path):
    """A sonar-only baseline whose depth, roll and pitch carry the unobserved variance (10⁶
    per step, as fuse gives them): its σ, NEES and share inside 3σ read "unobserved"; the
    observed runs keep their numbers; the cards name what they measure; the configuration
    leaves out the simulator's table and shows the mounts the estimates used."""
    from uwfuse.evaluate.observability import unobserved, unobserved_axes
    from uwfuse.io.trajectory import read_trajectory

    run = make_run_dir(tmp_path)
    p = run / "baselines" / "sonar" / "trajectory.csv"
    tr = read_trajectory(p, p.with_name("trajectory_cov.npy"))
    k = np.arange(1, len(tr) + 1, dtype=float)[:, None]
    cov = tr.cov6.copy()
    for i in (0, 1, 5):  # roll, pitch, z in GTSAM's tangent order
        cov[:, i, i] += 1e6 * k[:, 0]
    sonar = Trajectory(tr.t, tr.positions_xyz, tr.orientations_rpy, cov)
    write_trajectory(p, sonar, p.with_name("trajectory_cov.npy"))
    gone = unobserved_axes(sonar)  # and world axes the unknown attitude leaks into
    assert {"z", "roll", "pitch"} <= set(gone) and "yaw" not in gone
    assert not unobserved(load_run(run).fused)[1:].any()
    man = json.loads((run / "manifest.json").read_text())
    man["config"]["sim"] = {"seed": 7}
    man["config"]["estimate"] = {"input": {"camera_extrinsic": [0.4, 0, 0.15, 0, 90, 0]}}
    (run / "manifest.json").write_text(json.dumps(man))
    T = [[0, 1, 0, 0.4], [1, 0, 0, 0], [0, 0, -1, -0.15], [0, 0, 0, 1]]
    src = {"camera": {"source": "/tf_static base_link→cam_optical"}}
    (run / "estimates" / "manifest.json").write_text(
        json.dumps({"T_body_sensor": {"camera": T}, "mounts": src})
    )
    (run / "metrics.json").unlink()
    text = write_report(run).read_text(encoding="utf-8")
    rows = {r.split("</td>")[0]: r for r in text.split('<tr><td class="k">')[1:]}
    row = rows["position ANEES (ideal 3)"]
    cells = row.split("<td")[1:]
    assert "unobserved" not in cells[0] and "unobserved" in cells[1]  # fused | sonar only
    assert "unobserved" in rows["inside 3σ ellipsoid, position [%] (ideal 99.73)"]
    assert "unobserved" not in rows["ATE RMSE, unaligned [m]"]
    assert "√trace of the last node" in text and "final position error ÷ true path" in text
    assert "true path length (ground truth)" in text
    cfg_text = text.split("Effective config</h3><pre>")[1].split("</pre>")[0]
    assert "[sim]" not in cfg_text and "camera_extrinsic" not in cfg_text
    assert "[fuse" in cfg_text
    assert "Sensor mounts used" in text and "0.4, 0, -0.15 m" in text
    assert "<td>/tf_static base_link→cam_optical</td></tr>" in text  # where the mount came from


def _chromium() -> str | None:
    return next((p for p in (shutil.which(n) for n in ("chromium", "chromium-browser",
                                                       "google-chrome")) if p), None)  # fmt: skip


@pytest.mark.skipif(_chromium() is None, reason="no headless Chromium to screenshot with")
def test_report_renders_in_headless_chromium(tmp_path):
    """The page as a browser draws it: Chromium's screenshot is the page width, and the
    embedded figures are painted (a tall run of rows with plot colours, not a blank page)."""
    import matplotlib.image as mpimg

    run = make_run_dir(tmp_path)
    html_path = write_report(run)
    png = tmp_path / "shot.png"
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}"]  # fmt: skip
    cmd = [_chromium(), *flags, "--window-size=1200,4000", f"--screenshot={png}",
           html_path.resolve().as_uri()]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    assert png.read_bytes().startswith(PNG_MAGIC)
    im = mpimg.imread(png)[..., :3]
    assert im.shape[:2] == (4000, 1200)
    # the fused track's blue (#1f77b4) is painted in the top view
    blue = np.all(np.abs(im - np.array([0x1F, 0x77, 0xB4]) / 255.0) < 0.08, axis=2)
    assert blue.sum() > 500
    ink = (np.abs(im - im[-1, -1]).sum(axis=2) > 0.05).mean(axis=1)
    assert (ink > 0.05).sum() > 1000  # many rows carry content: text, tables, figures
