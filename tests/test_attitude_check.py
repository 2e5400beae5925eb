"""The camera's rotations checked against the AHRS (:mod:`uwfuse.fuse.attitude_check`): a
camera locked on the wrong motion is found by its summed tilt and set aside; a good one is
not; the AHRS cannot see yaw, so a yaw error is kept; the fused run is better with it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from tests.helpers.nav_dive import path_dive
from uwfuse.config import stage_config
from uwfuse.fuse import fuse_estimates
from uwfuse.fuse.attitude_check import CHI2_LIMIT, WINDOW_S, check_camera_attitude
from uwfuse.fuse.config import FuseConfig
from uwfuse.fuse.measurements import compute_measurements
from uwfuse.io.estimates import CameraEstimates
from uwfuse.pipeline import with_start_pose
from uwfuse.sim.config import SimConfig

TABLE = Path(__file__).parents[1] / "sample_data" / "calibrated_320x240.toml"
FPS = 30.0
#: the failure of the held-out dive turns seed 101: 0.35° of pitch a pair, over 7 s
BAD = slice(300, 510)
BAD_PITCH_RAD = np.radians(-0.35)


def _dive(scenario: str, seed: int = 0):
    cfg = SimConfig(duration_s=20.0, seed=seed, scenario=scenario)
    sonar, camera, nav, t, pos, rpy = path_dive(cfg, fps=FPS)
    fcfg = dataclasses.replace(FuseConfig(), noise=stage_config(TABLE, "fuse").noise)
    return sonar, camera, nav, with_start_pose(fcfg, (*pos[0], *np.degrees(rpy[0]))), rpy


def _with_error(camera: CameraEstimates, axis: int, per_pair_rad: float) -> CameraEstimates:
    drpy = camera.drpy_rad.copy()
    drpy[BAD, axis] += per_pair_rad
    return dataclasses.replace(camera, drpy_rad=drpy)


@pytest.mark.parametrize("scenario", ["nominal", "turns"])
@pytest.mark.parametrize("seed", [0, 1])
def test_good_camera_is_not_set_aside(scenario: str, seed: int) -> None:
    """A camera as good as its table (0.017° a pair) against the simulator's AHRS (0.1° noise,
    0.2° bias): no window over the limit; the statistic's median under χ²₂'s (1.39), the
    variance being conservative (the fuse config's 0.25° for the AHRS's 0.1° noise)."""
    _, camera, nav, fcfg, _ = _dive(scenario, seed)
    res = check_camera_attitude(camera, nav.attitude, fcfg)
    c = res.chi2[np.isfinite(res.chi2)]
    print(f"{scenario} s{seed}: χ² max {c.max():.2f}, median {np.median(c):.3f}")
    assert len(c) >= len(camera) - 2
    assert c.max() < CHI2_LIMIT / 2
    assert np.median(c) < 1.39
    assert not res.set_aside.any()


def test_pitch_error_is_found_and_set_aside() -> None:
    """0.35° of pitch a pair for 7 s in a turning dive: every one of those pairs set aside,
    and at most one window (30 pairs) of good pairs on either side."""
    _, camera, nav, fcfg, _ = _dive("turns")
    res = check_camera_attitude(_with_error(camera, 1, BAD_PITCH_RAD), nav.attitude, fcfg)
    aside = np.nonzero(res.set_aside)[0]
    w = int(WINDOW_S * FPS)
    print(f"set aside {len(aside)} pairs: {aside.min()}–{aside.max()}")
    assert res.set_aside[BAD].all()
    assert BAD.start - w <= aside.min() and aside.max() <= BAD.stop + w
    assert np.nanmax(res.chi2[BAD]) > 10 * CHI2_LIMIT


def test_yaw_error_is_not_seen_and_weak_pairs_stay() -> None:
    """The AHRS sees gravity, not heading: the same error on yaw in level flight passes. Pairs
    below the robust threshold are never set aside: Table I weights them weakly already (at
    150 inliers a pair's rotation σ is 0.9°, and the error is inside it)."""
    _, camera, nav, fcfg, _ = _dive("nominal")
    res = check_camera_attitude(_with_error(camera, 2, BAD_PITCH_RAD), nav.attitude, fcfg)
    assert not res.set_aside.any()
    weak = _with_error(camera, 1, BAD_PITCH_RAD)
    inl = weak.inliers.copy()
    inl[BAD] = 150
    res = check_camera_attitude(dataclasses.replace(weak, inliers=inl), nav.attitude, fcfg)
    assert not res.set_aside.any()


def test_set_aside_pairs_keep_their_yaw_and_horizontal_direction() -> None:
    """In the measurements a pair set aside has roll and pitch at Table I's largest variance
    and its direction's vertical across-track axis unobserved; its yaw variance, its
    direction's other variances and its motion stay as they were."""
    sonar, camera, nav, fcfg, _ = _dive("turns")
    off = np.zeros(len(camera), dtype=bool)
    off[BAD] = True
    use = ("sonar", "camera")
    base = compute_measurements(sonar, camera, fcfg, in_graph=use)
    meas = compute_measurements(sonar, camera, fcfg, in_graph=use, camera_off_attitude=off)
    assert meas.camera_off_attitude[BAD].all() and meas.camera_off_attitude.sum() == 210
    nc = fcfg.noise
    np.testing.assert_array_equal(meas.camera_var_r[BAD, :2], nc.camera_rot_var_max)
    np.testing.assert_array_equal(meas.camera_var_r[BAD, 2], base.camera_var_r[BAD, 2])
    np.testing.assert_array_equal(meas.camera_var_vertical[BAD], nc.unobserved_var)
    assert (base.camera_var_vertical[BAD] < 1e-3).all()
    keep = ~meas.camera_off_attitude
    np.testing.assert_array_equal(meas.camera_var_r[keep], base.camera_var_r[keep])
    np.testing.assert_array_equal(meas.camera_var_vertical[keep], base.camera_var_vertical[keep])
    for name in ("camera_var_t", "camera_var_across", "camera_rpy", "camera_t"):
        np.testing.assert_array_equal(getattr(meas, name), getattr(base, name), err_msg=name)


def _tilt_error_deg(rpy_est: np.ndarray, rpy_true: np.ndarray) -> np.ndarray:
    """(N,) deg: the angle between the estimated and the true gravity direction in the body."""
    from uwfuse.geometry import rpy_to_matrix_batch

    g_est = rpy_to_matrix_batch(rpy_est)[:, 2, :]
    g_true = rpy_to_matrix_batch(rpy_true)[:, 2, :]
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", g_est, g_true), -1.0, 1.0)))


def test_fused_run_with_the_check_holds_the_tilt() -> None:
    """The turning dive with the pitch error and its pairs' directions 40° off in the vertical
    (as on the held-out dive turns seed 101), fused with sonar, camera, depth and attitude and
    the calibrated table, against the same fusion of the good camera: with the check the
    largest tilt error is the AHRS's (measured 0.44°) and the final position error at most
    0.2× that without (``check_camera = false``: 57° of tilt, 5.2 m; 0.48 m with it). The
    count is reported."""
    from uwfuse.geometry import rpy_to_matrix_batch

    sonar, camera, nav, fcfg, rpy = _dive("turns")
    bad = _with_error(camera, 1, BAD_PITCH_RAD)
    u = bad.u.copy()
    u[BAD] = u[BAD] @ rpy_to_matrix_batch(np.radians([[0.0, 40.0, 0.0]]))[0].T
    bad = dataclasses.replace(bad, u=u)
    sensors = ("sonar", "camera", "depth", "attitude")
    unchecked = dataclasses.replace(
        fcfg, attitude=dataclasses.replace(fcfg.attitude, check_camera=False)
    )
    ok = fuse_estimates(sonar, camera, fcfg, sensors=sensors, nav=nav).trajectory
    rows, count = {}, {}
    for name, cfg in (("checked", fcfg), ("unchecked", unchecked)):
        res = fuse_estimates(sonar, bad, cfg, sensors=sensors, nav=nav)
        tr = res.trajectory
        count[name] = res.counts["camera_pairs_off_attitude"]
        pitch = np.degrees(np.abs(tr.orientations_rpy[:, 1] - rpy[:, 1])).max()
        rows[name] = (
            float(pitch),
            float(np.linalg.norm(tr.positions_xyz[-1] - ok.positions_xyz[-1])),
        )
    print({k: (round(a, 3), round(b, 3), count[k]) for k, (a, b) in rows.items()})
    assert count["checked"] >= 210 and count["unchecked"] == 0
    assert rows["checked"][0] < 1.0 < 10.0 < rows["unchecked"][0]
    assert rows["checked"][1] <= 0.2 * rows["unchecked"][1]
