"""The camera's aid to the sonar fit (uwfuse.estimate.sonar_aid): exact geometry.

Echoes on a level ice plane above a fan tilted 12° up (the simulator's mount), seen from two
body poses that differ by a known 6-DOF motion: the aided fit must recover x, y, yaw given the
camera's roll, pitch and climb, the 2-D x, y, yaw reading of the same echoes must not (so the
test can fail), and the height fit must find the plane.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from uwfuse.estimate.sonar_aid import (
    CameraAid,
    PairTracks,
    camera_aid,
    fit_aided,
    fit_plane_height,
    plane_points,
    range_bearing,
    smoothed_heights,
)
from uwfuse.geometry import make_T, rpy_to_matrix
from uwfuse.io.estimates import CameraEstimates

#: the simulator's mount: 0.9 m ahead, 0.1 m up, centre beam 12° up (pitch +12° in FRD)
T_BS = make_T(rpy_to_matrix(0.0, math.radians(12.0), 0.0), np.array([0.9, 0.0, -0.1]))
ICE_Z = -6.0  # body z of the ice underside, m (6 m above the body origin)


def _seen(P_body: np.ndarray, T_b0_b1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Range/bearing of body-t0 points from the body at t1 (``T_b0_b1``: pose of t1 in t0)."""
    T_s = np.linalg.inv(T_b0_b1 @ T_BS)
    ps = P_body @ T_s[:3, :3].T + T_s[:3, 3]
    return np.linalg.norm(ps, axis=1), np.arctan2(ps[:, 1], ps[:, 0])


def _pair(motion: tuple[float, ...], n: int = 300, seed: int = 0) -> PairTracks:
    """Echoes on the ice in the fan (ranges 8–28 m, bearings ±20°), seen at t0 and after
    ``motion`` = (dx, dy, dz m, droll, dpitch, dyaw rad)."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(8.0, 28.0, n)
    b = rng.uniform(-0.35, 0.35, n)
    P = plane_points(r, b, ICE_Z, T_BS)
    r0, b0 = _seen(P, np.eye(4))
    T = make_T(rpy_to_matrix(*motion[3:]), np.array(motion[:3]))
    r1, b1 = _seen(P, T)
    return PairTracks(0, 1, r0, b0, r1, b1, ICE_Z, ICE_Z)


def test_plane_points_and_range_bearing_invert():
    rng = np.random.default_rng(1)
    r, b = rng.uniform(8, 30, 50), rng.uniform(-0.3, 0.3, 50)  # ranges that reach the ice
    P = plane_points(r, b, ICE_Z, T_BS)
    np.testing.assert_allclose(P[:, 2], ICE_Z, atol=1e-9)
    r2, b2 = range_bearing(P[:, :2], ICE_Z, T_BS)
    np.testing.assert_allclose(r2, r, atol=1e-9)
    np.testing.assert_allclose(b2, b, atol=1e-12)


@pytest.mark.parametrize(
    "motion",
    [
        (0.20, 0.01, 0.0, 0.0, 0.0, 0.0),
        (0.18, -0.02, 0.03, math.radians(0.6), math.radians(-0.8), math.radians(2.0)),
        (0.15, 0.03, -0.02, math.radians(-1.0), math.radians(1.5), math.radians(-3.0)),
    ],
)
def test_aided_fit_recovers_the_motion(motion):
    tr = _pair(motion)
    aid = CameraAid(motion[3], motion[4], motion[2] / motion[0])
    # yaw of Rz·Ry·Rx is not the relative yaw exactly; the fit reads the same Z-Y-X yaw
    dx, dy, dyaw = fit_aided(tr, ICE_Z, aid, T_BS, (0.1, 0.0, 0.0))
    assert dx == pytest.approx(motion[0], abs=1e-6)
    assert dy == pytest.approx(motion[1], abs=1e-6)
    assert dyaw == pytest.approx(motion[5], abs=1e-8)
    z, sd = fit_plane_height(tr, aid, T_BS, (dx, dy, dyaw))
    assert z == pytest.approx(ICE_Z, abs=1e-3) and sd == 1e-3  # exact echoes: the 1 mm floor


def test_unmodelled_roll_pitch_and_climb_bias_the_fit():
    """Without the camera's aid the same echoes read a different surge and sway: what the
    aid removes (a test that could not fail would not show the aid is needed)."""
    motion = (0.18, -0.02, 0.03, math.radians(0.6), math.radians(-0.8), math.radians(2.0))
    tr = _pair(motion)
    dx, dy, _ = fit_aided(tr, ICE_Z, CameraAid(0.0, 0.0, 0.0), T_BS, (0.1, 0.0, 0.0))
    assert math.hypot(dx - motion[0], dy - motion[1]) > 0.05 * math.hypot(*motion[:2])


def test_plane_height_is_what_scales_the_surge():
    """On a plane half as far above the sonar the same echoes read a shorter surge (3–7 %
    short): the height the aid fits matters."""
    motion = (0.20, 0.0, 0.0, 0.0, 0.0, 0.0)
    tr = _pair(motion)
    aid = CameraAid(0.0, 0.0, 0.0)
    low = fit_aided(tr, 0.5 * (ICE_Z + T_BS[2, 3]), aid, T_BS, (0.1, 0.0, 0.0))[0]
    assert 0.20 * 0.93 < low < 0.20 * 0.97


def _camera_table(n: int, dt: float, u, drpy_deg, inliers=300) -> CameraEstimates:
    t0 = np.arange(n) * dt
    return CameraEstimates(
        t0,
        t0 + dt,
        np.tile(np.asarray(u, float) / np.linalg.norm(u), (n, 1)),
        np.tile(np.radians(drpy_deg), (n, 1)),
        np.full(n, inliers),
    )


def test_camera_aid_composes_the_pairs_over_the_ping_pair():
    cam = _camera_table(30, 1 / 30, [1.0, 0.0, 0.1], [0.01, -0.02, 0.0])
    aid = camera_aid(cam, 0.1, 0.3)  # 6 camera pairs, the same motion each
    assert aid.roll == pytest.approx(math.radians(0.06), rel=1e-3)
    assert aid.pitch == pytest.approx(math.radians(-0.12), rel=1e-3)
    # the later pairs' directions are turned by the pitch so far: the climb grows by ~0.001
    assert aid.climb == pytest.approx(0.1 + math.radians(0.06), rel=2e-3)
    straight = camera_aid(_camera_table(30, 1 / 30, [1.0, 0.0, 0.1], [0, 0, 0]), 0.1, 0.3)
    assert straight.climb == pytest.approx(0.1, rel=1e-9)
    # a ping pair partly outside the camera's pairs, or over a failed one: no aid
    assert camera_aid(cam, 0.9, 1.5) is None
    bad = CameraEstimates(cam.t0, cam.t1, cam.u, cam.drpy_rad, cam.inliers.copy())
    bad.inliers[5] = 0
    assert camera_aid(bad, 0.1, 0.3) is None
    # a sideways camera motion gives no climb ratio
    assert camera_aid(_camera_table(30, 1 / 30, [0.1, 1.0, 0.0], [0, 0, 0]), 0.1, 0.3) is None


def test_smoothed_heights_weigh_by_inverse_variance():
    off = np.array([-2.0, -1.0, 5.0, np.nan, -1.5, 3.0])
    sd = np.array([0.5, 0.5, 4.0, 0.5, 0.5, np.inf])  # the 5 m outlier barely counts
    med = smoothed_heights(off, sd, 2)
    np.testing.assert_allclose(med[:5], [-1.0, -1.0, -1.5, -1.0, -1.5])
    assert np.isnan(smoothed_heights(np.array([1.0, np.nan]), np.array([np.inf, 1.0]), 0)).all()


@pytest.mark.parametrize("with_height", [False, True])
def test_analytic_jacobian_matches_finite_differences(with_height):
    from scipy.optimize._numdiff import approx_derivative

    from uwfuse.estimate.sonar_aid import _AidedResidual, rb_residual

    motion = (0.18, -0.02, 0.03, math.radians(0.6), math.radians(-0.8), math.radians(2.0))
    tr = _pair(motion, n=40)
    aid = CameraAid(motion[3], motion[4], motion[2] / motion[0])
    f = _AidedResidual(tr, aid, T_BS, None if with_height else ICE_Z + 0.7)
    q = np.array([0.1, 0.02, 0.01] + ([ICE_Z + 0.7] if with_height else []))
    # the residual is rb_residual's
    P0 = plane_points(tr.r0, tr.b0, ICE_Z + 0.7, T_BS)
    ref = rb_residual(P0, (0.1, 0.02, aid.climb * 0.1), (aid.roll, aid.pitch, 0.01),
                      tr.r1, tr.b1, T_BS)  # fmt: skip
    np.testing.assert_allclose(f.residual(q), ref, atol=1e-12)
    num = approx_derivative(f.residual, q, method="3-point")
    np.testing.assert_allclose(f.jacobian(q), num, atol=1e-6)


# ----------------------------------------------------------------------------- in estimate


@pytest.fixture(scope="module")
def short_dive(tmp_path_factory):
    """A 4 s simulated nominal dive (tilted fan, small camera) as folders."""
    from uwfuse.sim.config import SimConfig
    from uwfuse.sim.mission import simulate

    out = tmp_path_factory.mktemp("dive")
    cfg = SimConfig(duration_s=4.0).replace(camera={"width": 320, "height": 240})
    simulate(cfg, out, formats=("folder",), workers=2)
    return out


def test_estimate_writes_the_aided_and_the_sonar_only_tables(short_dive, tmp_path):
    """With ``camera_aid`` the folder holds the aided table and the sonar alone; the sonar
    alone is byte-identical to a run without the aid; workers do not change a byte; the
    aided pairs carry no heave column (their climb is modelled) and are closer to the truth;
    a sonar-only fusion reads the sonar alone; a later run without the aid removes it."""
    from tests.helpers.sim_eval import relative_truth
    from uwfuse.estimate.config import EstimateConfig, SonarConfig
    from uwfuse.estimate.pipeline import run_estimate
    from uwfuse.fuse.pipeline import read_estimates_dir
    from uwfuse.io.estimates import SONAR_ONLY_FILE, read_sonar_estimates
    from uwfuse.io.trajectory import read_ground_truth

    aided = EstimateConfig(sonar=SonarConfig(camera_aid=True))
    man = run_estimate(short_dive, tmp_path / "a1", aided, workers=1)
    run_estimate(short_dive, tmp_path / "a2", aided, workers=2)
    run_estimate(short_dive, tmp_path / "plain", EstimateConfig(), workers=2)
    for name in ("sonar_estimates.csv", SONAR_ONLY_FILE, "camera_estimates.csv"):
        assert (tmp_path / "a1" / name).read_bytes() == (tmp_path / "a2" / name).read_bytes()
    assert (tmp_path / "a1" / SONAR_ONLY_FILE).read_bytes() == (
        tmp_path / "plain" / "sonar_estimates.csv"
    ).read_bytes()
    assert not (tmp_path / "plain" / SONAR_ONLY_FILE).exists()
    a = read_sonar_estimates(tmp_path / "a1" / "sonar_estimates.csv")
    b = read_sonar_estimates(tmp_path / "a1" / SONAR_ONLY_FILE)
    ok = a.inliers > 0
    # aided: every pair the camera covers (the last ping outlasts the camera's last frame)
    is_aided = ok & (a.heave == 0.0).all(axis=1)
    assert man["counts"]["sonar"]["camera_aided_pairs"] == is_aided.sum() >= ok.sum() - 1 >= 15
    assert (np.abs(b.heave[ok, 0]) > 0.05).all()  # the first pass's own sensitivity
    np.testing.assert_array_equal(a.dxy_m[ok & ~is_aided], b.dxy_m[ok & ~is_aided])
    gt = read_ground_truth(short_dive / "ground_truth.csv")
    step = relative_truth(gt, a.t0[ok], a.t1[ok])[:, :2, 3]
    err_a = np.linalg.norm(a.dxy_m[ok] - step, axis=1) / np.linalg.norm(step, axis=1)
    err_b = np.linalg.norm(b.dxy_m[ok] - step, axis=1) / np.linalg.norm(step, axis=1)
    print(f"per-pair sonar translation error, median: aided {np.median(err_a):.3f}, "
          f"sonar alone {np.median(err_b):.3f}")  # fmt: skip
    assert np.median(err_a) < np.median(err_b)
    son_only, _ = read_estimates_dir(tmp_path / "a1", ("sonar",))
    np.testing.assert_array_equal(son_only.dxy_m, b.dxy_m)
    fused_in, _ = read_estimates_dir(tmp_path / "a1", ("sonar", "camera"))
    np.testing.assert_array_equal(fused_in.dxy_m, a.dxy_m)
    run_estimate(short_dive, tmp_path / "a1", EstimateConfig(), workers=1, overwrite=True)
    assert not (tmp_path / "a1" / SONAR_ONLY_FILE).exists()
