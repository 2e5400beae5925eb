"""Ground-truth accuracy of `uwfuse estimate` on a simulated nominal mission (slow).

Prints the per-pair error medians. Targets (issue 4): camera rotation ≤ 0.1°, direction
≤ 3°, sonar translation ≤ 3 % of the step, sonar yaw ≤ 0.2°.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.helpers.sim_eval import SonarRig, sim_errors, summary
from uwfuse.estimate.config import EstimateConfig
from uwfuse.estimate.pipeline import run_estimate


@pytest.fixture(scope="module")
def nominal(tmp_path_factory) -> Path:
    from uwfuse.sim.config import SimConfig
    from uwfuse.sim.mission import simulate

    out = tmp_path_factory.mktemp("nominal")
    simulate(SimConfig(duration_s=20.0), out, formats=("folder",))
    return out


def _errors(mission: Path, tmp: Path) -> dict[str, np.ndarray]:
    """Estimate the mission and return its per-pair errors (printed)."""
    run_estimate(mission, tmp / "est", EstimateConfig(), workers=2)
    errs = sim_errors(mission, tmp / "est")
    print("\n" + summary(errs))
    return errs


@pytest.fixture(scope="module")
def nominal_errors(nominal: Path, tmp_path_factory) -> dict[str, np.ndarray]:
    return _errors(nominal, tmp_path_factory.mktemp("est"))


@pytest.mark.slow
def test_nominal_camera_and_sonar_yaw(nominal_errors: dict[str, np.ndarray]) -> None:
    e = nominal_errors
    assert np.median(e["camera_rot_err_deg"]) <= 0.1
    assert np.median(e["camera_dir_err_deg"]) <= 3.0
    # no rotation bias: forward-translation flow must not leak into pitch
    assert np.abs(e["camera_rpy_signed_err_deg"].mean(axis=0)).max() <= 0.03
    # no planar-twin picks (a twin costs ≈0.5° of pitch), and no pitch bias
    assert (e["camera_rot_err_deg"] > 0.3).mean() <= 0.002
    assert abs(e["camera_rpy_signed_err_deg"][:, 1].mean()) <= 0.004
    # no roll bias: with each pair's own noisy direction the rotation trades roll for sway
    # over the keels; the rotation held at the chord's direction does not
    assert abs(e["camera_rpy_signed_err_deg"][:, 0].mean()) <= 0.005
    assert np.median(e["camera_rot_err_deg"]) <= 0.022  # 0.028° before, 0.016° now
    assert np.median(e["sonar_yaw_err_deg"]) <= 0.2
    assert e["camera_ok_frac"][0] > 0.95 and e["sonar_ok_frac"][0] > 0.9


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="sonar translation: median 9.8 % of the 17 cm step on the 640×480 nominal mission "
    "(p90 33 %; 2026-12-15). The paper's x, y, yaw model cannot reach 3 % on this motion: "
    "with the renderer's TRUE correspondences it is still 9.5 % (research/sonar_geometry.py; "
    "2.1 % on the same dive without roll, pitch or depth change, where LK's tracks give 5.3 %). "
    "The roll rate reads as sway and the descent as a backward surge; a 3-D fit with the "
    "camera's roll/pitch gets 2.6 % on true tracks but 7.6 % on LK's. And with every "
    "geometric unknown from the truth, LK's tracks give 4.4 % (5.8 % with the median "
    "despeckle): their speckle errors correlate over the LK window "
    "(research/sonar_speckle.py)",
)
def test_nominal_sonar_translation(nominal_errors: dict[str, np.ndarray]) -> None:
    assert np.median(nominal_errors["sonar_trans_err_frac"]) <= 0.03


def test_sim_mcap_and_folder_readers_agree(tmp_path: Path) -> None:
    """Both readers yield the same frames, times and sensor descriptions for one mission."""
    from uwfuse.io.config import InputConfig
    from uwfuse.io.sources import open_source
    from uwfuse.sim.config import SimConfig
    from uwfuse.sim.mission import simulate

    cfg = SimConfig(duration_s=0.5)
    cfg = cfg.replace(camera={"width": 160, "height": 120})
    simulate(cfg, tmp_path, formats=("mcap", "folder"))
    a = open_source(tmp_path, InputConfig())
    b = open_source(tmp_path / "mission.mcap", InputConfig())
    ca, cb = list(a.iter_camera()), list(b.iter_camera())
    assert len(ca) == len(cb) == 15
    for fa, fb in zip(ca, cb, strict=True):
        assert fa.t_ns == fb.t_ns
        np.testing.assert_array_equal(fa.image, fb.image)
    sa, sb = list(a.iter_sonar()), list(b.iter_sonar())
    assert len(sa) == len(sb) > 0
    for fa, fb in zip(sa, sb, strict=True):
        assert fa.t_ns == fb.t_ns
        np.testing.assert_array_equal(fa.image, fb.image)
        np.testing.assert_allclose(fa.geometry.ranges_m, fb.geometry.ranges_m, rtol=1e-6)
        np.testing.assert_allclose(fa.geometry.bearings_rad, fb.geometry.bearings_rad, atol=1e-6)
        np.testing.assert_allclose(fa.geometry.T_body_sensor, fb.geometry.T_body_sensor)
        assert fa.geometry.vertical_aperture_rad == pytest.approx(fb.geometry.vertical_aperture_rad)
    np.testing.assert_allclose(a.camera_info().K, b.camera_info().K)
    np.testing.assert_allclose(a.camera_info().D, b.camera_info().D)
    np.testing.assert_allclose(a.camera_info().T_body_sensor, b.camera_info().T_body_sensor)
    ga, gb = a.ground_truth(), b.ground_truth()
    # ground_truth.csv is read as float seconds (uwfuse.io.trajectory): ~0.2 µs at epoch times
    np.testing.assert_allclose(ga.t_ns, gb.t_ns, rtol=0, atol=1000)
    np.testing.assert_allclose(ga.positions_xyz, gb.positions_xyz, atol=1e-9)


def _sonar_to_body_plane(r, b, z_plane, T, sign):
    """(r, b) in the sonar → body (x, y) of the point at that range/bearing on z_body = z_plane."""
    es = np.radians(np.linspace(-30, 30, 2001))
    d = (
        np.stack(
            [
                np.cos(es)[None] * np.cos(b)[:, None],
                np.cos(es)[None] * np.sin(b)[:, None],
                -sign * np.sin(es)[None] * np.ones_like(b)[:, None],
            ],
            -1,
        )
        * r[:, None, None]
    )
    pb = d @ T[:3, :3].T + T[:3, 3]
    k = np.argmin(np.abs(pb[..., 2] - z_plane), axis=1)
    return pb[np.arange(len(k)), k, :2]


def test_sonar_tracks_match_true_projections() -> None:
    """LK tracks on simulated pings against the renderer's true projections of the same surface
    points (seen at ping t0, projected with the true poses to ping t1, placed on the tracking
    grid exactly as the estimator places the track): along the true step the tracks must
    follow the true flow within 1.5 % of the step (median over the pairs)."""
    from uwfuse.config import stage_config

    root = Path(__file__).resolve().parents[1]
    cfg = stage_config(root / "sample_data" / "sim_nominal.toml", "sim")
    cfg = cfg.replace(duration_s=20.0, camera={"width": 160, "height": 120})
    rig = SonarRig(cfg)
    ratios = []
    for i in range(5, 65, 4):
        p = rig.pair(i)
        Qt = _sonar_to_body_plane(*p.rb1, p.z1, rig.T_bs, rig.scene.world.sign)
        step = (np.linalg.inv(p.T0) @ p.T1)[:2, 3]
        u = step / np.linalg.norm(step)
        good = p.ok & (np.linalg.norm(p.Q - Qt, axis=1) < 0.3)  # outlier tracks are RANSAC's job
        ratios.append(np.median((p.Q - p.P)[good] @ u) / np.median((Qt - p.P)[good] @ u))
    ratios = np.array(ratios)
    print(
        f"\nLK / true flow along the step: median {np.median(ratios):.4f}, "
        f"per pair {ratios.round(3)}"
    )
    assert abs(np.median(ratios) - 1.0) <= 0.015


def test_matched_despeckle_makes_sonar_tracks_more_precise() -> None:
    """The polar pings' speckle is independent from cell to cell, the echo smooth over the
    beam width: the Gaussian of the beam width across beams (``speckle_beam_fwhm_deg``, the
    default) against the 5 × 5 median it replaced, on the LK tracks' errors against the
    renderer's true correspondences (10 pairs of the nominal dive): median |range error| and
    |bearing arc error|."""
    from dataclasses import replace

    from tests.helpers.sim_eval import range_bearing
    from uwfuse.estimate.sonar import SonarEstimator
    from uwfuse.sim.config import SimConfig

    rig = SonarRig(SimConfig(duration_s=20.0).replace(camera={"width": 160, "height": 120}))
    base = EstimateConfig().sonar
    errs = {}
    for name, sc in {"matched": base, "median": replace(base, speckle_beam_fwhm_deg=0.0)}.items():
        rig.estimator = SonarEstimator(sc)
        e_range, e_arc = [], []
        for i in range(3, 23, 2):
            p = rig.pair(i)
            r, b = range_bearing(p.Q, p.z1, rig.T_bs)
            r1, b1 = p.rb1
            e_range.append(np.median(np.abs(r - r1)[p.ok]))
            e_arc.append(np.median(np.abs(r1 * (b - b1))[p.ok]))
        errs[name] = (float(np.median(e_range)), float(np.median(e_arc)))
    print("\nmedian |range|, |arc| error of the tracks (m):", errs)
    assert errs["matched"][0] < 0.95 * errs["median"][0]
    assert errs["matched"][1] < 0.88 * errs["median"][1]


def _camera_true_flow(scene, T0: np.ndarray, T1: np.ndarray, px: np.ndarray) -> np.ndarray:
    """Where the renderer puts, at body pose ``T1``, the surface points seen at pixels ``px``
    (N, 2) from pose ``T0``: each pixel's ray cast onto the surface, then projected (NaN: no
    hit)."""
    import cv2

    cam = scene.camera
    T_wc0, T_wc1 = T0 @ cam.T_bs, T1 @ cam.T_bs
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
    n = cv2.undistortPoints(px.reshape(-1, 1, 2), cam.K, cam.D, None, None, None, crit)
    r = np.column_stack([n.reshape(-1, 2), np.ones(len(px))])
    d = (r / np.linalg.norm(r, axis=1, keepdims=True)) @ T_wc0[:3, :3].T
    X = T_wc0[:3, 3] + cam.raycast_coarse(T_wc0[:3, 3], d)[:, None] * d
    T_cw = np.linalg.inv(T_wc1)
    q, _ = cv2.projectPoints(
        np.nan_to_num(X).reshape(-1, 1, 3), cv2.Rodrigues(T_cw[:3, :3])[0], T_cw[:3, 3],
        cam.K, cam.D,
    )  # fmt: skip
    q = q.reshape(-1, 2)
    q[~np.isfinite(X).all(axis=1)] = np.nan
    return q


def test_camera_tracks_match_true_projections() -> None:
    """LK on the camera's tracking image against the renderer's geometry, on 640×480 frames of
    the 60 s nominal dive's first turn: the sensor's pixel noise makes LK miss the true flow
    and fall short of it (read as less yaw in turns); the tracking image's Gaussian blur
    (``presmooth_sigma_px``, default width / 400) must keep the miss and the shortfall
    small."""
    import dataclasses

    import cv2

    from uwfuse.estimate.camera import FLOW
    from uwfuse.estimate.camera_image import prepare_image
    from uwfuse.estimate.config import CameraConfig
    from uwfuse.estimate.tracking import track_lk_status
    from uwfuse.sim.config import SimConfig
    from uwfuse.sim.mission import Scene, camera_times_ns

    cfg = SimConfig(duration_s=60.0)
    sc = Scene(cfg)
    tns = camera_times_ns(cfg)
    frames = {}
    pairs = range(480, 620, 20)  # 16–20.7 s of the 60 s dive: its first turn, 89.6° in 7 s
    for i in pairs:
        for j in (i, i + 1):
            frames[j] = sc.camera_finish(j, sc.camera_signal(j, int(tns[j])), None)[0]
    stats = {}
    for name, blur in (("raw", -1.0), ("blurred", 0.0)):
        c = dataclasses.replace(CameraConfig(), presmooth_sigma_px=blur)
        miss, along = [], []
        for i in pairs:
            g0, g1 = prepare_image(frames[i], c), prepare_image(frames[i + 1], c)
            p0 = cv2.goodFeaturesToTrack(g0, 400, 0.01, 8, blockSize=5).reshape(-1, 2)
            good, p1 = track_lk_status(g0, g1, p0.astype(np.float64), FLOW)
            T0 = sc.path.T_world_body(sc.t_rel(int(tns[i])))
            T1 = sc.path.T_world_body(sc.t_rel(int(tns[i + 1])))
            q1 = _camera_true_flow(sc, T0, T1, p0.astype(np.float64))
            ok = good & np.isfinite(q1[:, 0])
            e, f = p1[ok] - q1[ok], q1[ok] - p0[ok]
            miss.append(np.median(np.linalg.norm(e, axis=1)))
            along.append(np.median((e * f).sum(axis=1) / (f * f).sum(axis=1)))
        stats[name] = (float(np.mean(miss)), float(np.mean(along)))
    print("\nLK against the true flow (median miss px, median shortfall along it):", stats)
    assert stats["raw"][0] > 0.3 and stats["raw"][1] < -0.004  # the failure (so it can fail)
    assert stats["blurred"][0] < 0.6 * stats["raw"][0]
    assert abs(stats["blurred"][1]) < 0.5 * abs(stats["raw"][1])


@pytest.fixture(scope="module")
def aided_drift(nominal: Path, tmp_path_factory) -> dict[str, float]:
    """The camera-aided profile on the nominal mission (``estimate.sonar.camera_aid``; the
    fusion's defaults): per-pair sonar error and the final drift (%) of the fused, camera-only
    and sonar-only runs, start pose known (printed)."""

    from uwfuse.config import load_config
    from uwfuse.estimate.config import SonarConfig
    from uwfuse.evaluate.associate import associate
    from uwfuse.evaluate.metrics import drift
    from uwfuse.fuse import fuse_estimates
    from uwfuse.fuse.pipeline import read_estimates_dir, with_camera_lever_arm
    from uwfuse.io.trajectory import read_ground_truth
    from uwfuse.pipeline import BASELINES, prior_from_ground_truth

    est = tmp_path_factory.mktemp("aided") / "est"
    run_estimate(nominal, est, EstimateConfig(sonar=SonarConfig(camera_aid=True)), workers=2)
    gt = read_ground_truth(nominal / "ground_truth.csv")
    fc = with_camera_lever_arm(load_config(None)["fuse"], est)
    fc = prior_from_ground_truth(fc, gt, float(read_estimates_dir(est, ("camera",))[1].t0[0]))
    out = {"sonar_per_pair": float(np.median(sim_errors(nominal, est)["sonar_trans_err_frac"]))}
    for name, sensors in {"fused": fc.sensors, **BASELINES}.items():
        sonar, camera = read_estimates_dir(est, tuple(sensors))
        e, g = associate(fuse_estimates(sonar, camera, fc, sensors=tuple(sensors)).trajectory, gt)
        out[name] = drift(e, g)["final_pct"]
    print("\ncamera-aided profile:", out)
    return out


@pytest.mark.slow
def test_camera_aided_profile_meets_the_drift_target(aided_drift: dict[str, float]) -> None:
    """Issue 4's drift criterion, with the camera-aided profile: fused < 2 % and below both
    single-sensor runs (current numbers: docs/accuracy.md, "The camera-aided profile"); the
    sonar's per-pair error within 6 % of the step (the ≤ 3 % per-pair target is missed)."""
    d = aided_drift
    assert d["fused"] < 1.2
    assert d["fused"] < d["camera"] and d["fused"] < d["sonar"]
    assert d["sonar_per_pair"] <= 0.06


@pytest.mark.slow
def test_cold_start_direction_keeps_the_true_twin_at_a_reset(tmp_path: Path) -> None:
    """The nominal dive's tracker reset at 30 s (a `reset_period_s` edge), where with no
    previous direction the homography normal alone can pick the planar twin (direction
    straight up), which the direction prior then keeps: with the assumed forward direction
    every pair's rotation stays within 0.3° of the truth."""
    import dataclasses

    from tests.helpers.sim_eval import relative_truth
    from uwfuse.estimate.config import CameraConfig
    from uwfuse.geometry import matrix_to_rpy_batch
    from uwfuse.io.estimates import read_camera_estimates
    from uwfuse.io.trajectory import read_ground_truth
    from uwfuse.sim.config import SimConfig
    from uwfuse.sim.mission import simulate

    mission = tmp_path / "m"
    simulate(SimConfig(duration_s=60.0), mission, formats=("folder",), workers=2)
    gt = read_ground_truth(mission / "ground_truth.csv")
    worst = {}
    # the failure showed before the tracking image was blurred (presmooth_sigma_px); with the
    # blur the twin is not picked here even without the prior (0.12°), so the failure and its
    # fix are shown without the blur, and the default (both on) is checked too
    for name, d, blur in (
        ("forward", (1.0, 0.0, 0.0), -1.0),
        ("none", (0.0, 0.0, 0.0), -1.0),
        ("default", (1.0, 0.0, 0.0), 0.0),
    ):
        cc = dataclasses.replace(CameraConfig(), cold_start_direction=d, presmooth_sigma_px=blur)
        cfg = EstimateConfig(camera=cc)
        out = tmp_path / name
        run_estimate(mission, out, cfg, workers=2, start_s=29.5, end_s=31.5)
        cam = read_camera_estimates(out / "camera_estimates.csv")
        ok = cam.inliers > 0
        T = relative_truth(gt, cam.t0[ok], cam.t1[ok])
        err = np.degrees(cam.drpy_rad[ok] - matrix_to_rpy_batch(T[:, :3, :3]))
        worst[name] = float(np.abs(err[:, 1]).max())
    print("worst pitch error per pair (deg):", worst)
    assert worst["forward"] < 0.3 and worst["default"] < 0.3
    assert worst["none"] > 0.3  # the failure it fixes (so the test can fail)
