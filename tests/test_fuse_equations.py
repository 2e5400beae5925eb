"""Unit tests of each equation of the fusion (paper Eq. 6–16) and of node coverage."""

from __future__ import annotations

import numpy as np
import pytest

from uwfuse.fuse import fuse_estimates, noise
from uwfuse.fuse.config import FuseConfig, NoiseConfig
from uwfuse.fuse.measurements import camera_scale, compute_measurements
from uwfuse.fuse.synthetic import constant_motion
from uwfuse.fuse.timing import node_times, node_times_ns, sonar_per_interval, sonar_velocity
from uwfuse.io.estimates import CameraEstimates, SonarEstimates

CFG = NoiseConfig()
BOTH, SONAR_ONLY = ("sonar", "camera"), ("sonar",)  # the sensors whose factors are in the graph


def sonar(t, dx, dy=None, dyaw=None, inliers=None):
    t = np.asarray(t, float)
    k = len(t) - 1
    dy = np.zeros(k) if dy is None else np.asarray(dy, float)
    dyaw = np.zeros(k) if dyaw is None else np.asarray(dyaw, float)
    inl = np.full(k, 300) if inliers is None else np.asarray(inliers)
    return SonarEstimates(t[:-1], t[1:], np.column_stack([dx, dy]), dyaw, inl)


def camera(t, u=(1.0, 0.0, 0.0), inliers=300, drpy=(0.0, 0.0, 0.0)):
    t = np.asarray(t, float)
    k = len(t) - 1
    return CameraEstimates(
        t[:-1], t[1:], np.tile(u, (k, 1)), np.tile(drpy, (k, 1)), np.full(k, inliers)
    )


# --- Eq. 11, Tables I–II -------------------------------------------------------------------
@pytest.mark.parametrize(
    "n, trans, rot",
    [(0, 1e-2, 1e-3), (100, 0.5 * (1e-2 + 1e-4), 0.5 * (1e-3 + 1e-5)), (200, 1e-4, 1e-5),
     (5000, 1e-4, 1e-5)],
)  # fmt: skip
def test_sonar_noise_endpoints_and_linear_interpolation(n, trans, rot):
    assert noise.sonar_trans_var(n, CFG) == pytest.approx(trans)
    assert noise.sonar_rot_var(n, CFG) == pytest.approx(rot)
    assert noise.camera_rot_var(n, CFG) == pytest.approx(rot)


def test_noise_is_monotonic_and_continuous_at_threshold():
    n = np.arange(0, 400)
    v = noise.sonar_trans_var(n, CFG)
    assert np.all(np.diff(v) <= 0)
    # no jump at 200 (the literal Eq. 11 would drop to ~0 at 199 and jump up to 1e-4 at 200)
    assert v[199] == pytest.approx(1e-4 + (1e-2 - 1e-4) / 200)
    assert v[199] > v[200]


@pytest.mark.parametrize(
    "n_cam, n_son, expected",
    [(0, 0, 0.1), (200, 0, 1e-3), (0, 200, 1e-2), (200, 200, 1e-4)],
)  # Table II: camera (sonar = MAX) 0.1 … 0.001, camera (sonar = MIN) 0.01 … 1e-4
def test_camera_translation_variance_eq12_to_14(n_cam, n_son, expected):
    s = noise.sonar_trans_var(n_son, CFG)
    assert noise.camera_trans_var(n_cam, s, CFG) == pytest.approx(expected)


def test_fusion_equations_15_16():
    assert noise.fused_variance(0.01, 0.1) == pytest.approx(0.009091, rel=1e-3)
    ws, wc = noise.fused_weights(1e-4, 1e-2)
    assert (ws, wc) == (pytest.approx(0.990099, rel=1e-5), pytest.approx(0.009901, rel=1e-4))


# --- Eq. 6–7 -------------------------------------------------------------------------------
def test_sonar_velocity_eq6():
    s = sonar([0.0, 0.5, 2.5], dx=[1.0, 4.0], dyaw=[0.1, 0.2])
    np.testing.assert_allclose(sonar_velocity(s), [[2.0, 0.0, 0.2], [2.0, 0.0, 0.1]])


def test_sonar_subdivided_over_camera_intervals_eq7():
    # one sonar pair of 1 s and 0.3 m: three camera intervals of 1/3 s get 0.1 m each
    s = sonar([0.0, 1.0], dx=[0.3], dyaw=[0.03])
    nodes = np.array([0.0, 1 / 3, 2 / 3, 1.0])
    r = sonar_per_interval(s, nodes, 200)
    np.testing.assert_allclose(r.delta, [[0.1, 0.0, 0.01]] * 3, atol=1e-12)
    np.testing.assert_allclose(r.coverage, 1.0)


def test_camera_interval_straddling_a_sonar_frame_gets_time_weighted_mix():
    s = sonar([0.0, 1.5, 4.0], dx=[1.5, 5.0], inliers=[300, 0])  # 1 m/s then 2 m/s
    r = sonar_per_interval(s, np.array([0.0, 1.0, 2.0, 3.0]), 200)
    np.testing.assert_allclose(r.delta[:, 0], [1.0, 1.5, 2.0])
    np.testing.assert_allclose(r.fraction, [1.0, 0.5, 0.0])


# --- Eq. 8–10 ------------------------------------------------------------------------------
def test_scale_eq8_cases():
    dt = np.ones(4)
    d = np.array([[0.6, 0.8], [0.5, 0.0], [0.0, 0.5], [0.3, 0.4]])
    u = np.array([[0.6, 0.8, 0.0], [1.0, 0.05, 0.0], [0.05, 1.0, 0.0], [0.0, 0.05, 1.0]])
    u /= np.linalg.norm(u, axis=1)[:, None]
    s, ok = camera_scale(u, d, dt, guard=0.1)
    assert ok.all()
    assert s[0] == pytest.approx(1.0)  # both components ≥ 0.1: the average agrees
    assert s[1] == pytest.approx(0.5 / u[1, 0], rel=0.01)  # ŷ < 0.1: x alone
    assert s[2] == pytest.approx(0.5 / u[2, 1], rel=0.01)  # x̂ < 0.1: y alone
    assert s[3] == pytest.approx(s[2])  # |u_xy| < 0.1 (heave): the last valid speed is held


def test_camera_translation_is_zero_before_first_robust_sonar():
    s = sonar([0.0, 1.0, 2.0, 3.0], dx=[0.5, 0.5, 0.5], inliers=[50, 50, 300])
    m = compute_measurements(s, camera([0.0, 1.0, 2.0, 3.0]), FuseConfig())
    np.testing.assert_allclose(m.camera_t[:2], 0.0)
    np.testing.assert_allclose(m.camera_t[2], [0.5, 0.0, 0.0])
    # without a scale the camera says nothing about translation (rotation only)
    assert list(m.camera_scale_known) == [False, False, True]
    assert m.camera_var_t[0] == FuseConfig().noise.unobserved_var
    assert m.camera_var_t[2] == pytest.approx(1e-4)
    # the sonar factor itself still carries the unreliable motion as measured
    np.testing.assert_allclose(m.sonar_delta[:, 0], 0.5)


def test_camera_scale_uses_latest_robust_sonar_when_current_is_unreliable():
    s = sonar([0.0, 1.0, 2.0], dx=[0.4, 9.0], inliers=[300, 0])
    m = compute_measurements(s, camera([0.0, 1.0, 2.0]), FuseConfig())
    np.testing.assert_allclose(m.camera_t[:, 0], [0.4, 0.4])


# --- nodes not covered by sonar ------------------------------------------------------------
def test_camera_intervals_outside_sonar_still_get_nodes():
    t_cam = np.arange(11.0)  # camera 0..10 s, 10 intervals
    s = SonarEstimates(
        np.array([2.0, 4.0, 7.0]), np.array([4.0, 6.0, 9.0]),
        np.array([[0.2, 0.0], [0.4, 0.0], [0.6, 0.0]]), np.zeros(3), np.full(3, 300),
    )  # fmt: skip
    res = fuse_estimates(s, camera(t_cam, inliers=0), sensors=("sonar",))
    tr = res.trajectory
    assert len(tr) == 11
    np.testing.assert_allclose(tr.t, t_cam)
    # before the first ping: no motion known (0); 6→7 gap and after 9: hold the last robust v
    expected_dx = [0.0, 0.0, 0.1, 0.1, 0.2, 0.2, 0.2, 0.3, 0.3, 0.3]
    np.testing.assert_allclose(np.diff(tr.positions_xyz[:, 0]), expected_dx, atol=1e-6)
    step_var = np.diff(tr.position_cov_world[:, 0, 0])
    covered = np.array([0, 0, 1, 1, 1, 1, 0, 1, 1, 0], bool)
    np.testing.assert_allclose(step_var[covered], 1e-4, rtol=0.02)
    np.testing.assert_allclose(step_var[~covered], 1e-2, rtol=0.02)
    assert res.counts["sonar_uncovered"] == 4


def test_missing_camera_pair_holds_robust_camera_rotation_rate():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    c = CameraEstimates(
        np.array([0.0, 2.0]), np.array([1.0, 3.0]), np.array([[1.0, 0, 0], [1.0, 0, 0]]),
        np.array([[0.0, 0.0, 0.01], [0.0, 0.0, 0.01]]), np.array([300, 300]),
    )  # fmt: skip
    m = compute_measurements(sonar(t, dx=[0.1] * 3), c, FuseConfig())
    assert not m.camera_present[1]
    assert m.camera_rpy[1, 2] == pytest.approx(0.01)
    assert m.camera_inliers[1] == 0 and m.camera_var_r[1] == pytest.approx(1e-3)


def test_nodes_are_camera_timestamps():
    c = camera([0.0, 0.033, 0.066, 0.1])
    np.testing.assert_allclose(node_times(c), [0.0, 0.033, 0.066, 0.1])


# --- the camera's lever arm ------------------------------------------------------------------
def _turning_with_lever_arm(p_lens: np.ndarray):
    """Ten 0.1 s intervals of a body going 0.2 m forward while yawing 3° per interval, seen
    by a lens at ``p_lens`` (body, m): the lens's own direction (what ``estimate`` writes),
    the body's true translation and a sonar that measures the body origin's x, y exactly."""
    from uwfuse.geometry import rpy_to_matrix_batch

    t = np.arange(11) * 0.1
    yaw = np.radians(3.0)
    R = rpy_to_matrix_batch(np.array([[0.0, 0.0, yaw]]))[0]
    t_body = np.array([0.2, 0.0, 0.01])
    t_lens = t_body + R @ p_lens - p_lens  # T_lens = T_bl⁻¹ T_body T_bl, in body axes
    u = t_lens / np.linalg.norm(t_lens)
    son = sonar(t, np.full(10, t_body[0]), np.full(10, t_body[1]), np.full(10, yaw))
    return son, camera(t, u=u, drpy=(0.0, 0.0, yaw)), t_body


def test_lever_arm_swing_is_taken_out_of_the_camera_translation():
    p = np.array([0.4, 0.0, -0.15])
    son, cam, t_body = _turning_with_lever_arm(p)
    with_arm = compute_measurements(son, cam, FuseConfig(camera_lever_arm_m=tuple(p)))
    np.testing.assert_allclose(with_arm.camera_t, np.tile(t_body, (10, 1)), atol=1e-12)
    # the paper's body-frame assumption reads the lens's swing as sway: 2 cm per 20 cm here
    without = compute_measurements(son, cam, FuseConfig())
    lateral = np.abs(without.camera_t[:, 1] - t_body[1])
    assert lateral.min() > 0.015
    # straight ahead there is no swing: the lever arm changes nothing
    son0, cam0, _ = _turning_with_lever_arm(np.zeros(3))
    a = compute_measurements(
        son0, camera(np.arange(11) * 0.1), FuseConfig(camera_lever_arm_m=(0.4, 0, 0))
    )
    b = compute_measurements(son0, camera(np.arange(11) * 0.1), FuseConfig())
    np.testing.assert_allclose(a.camera_t, b.camera_t, atol=1e-15)


def test_lever_arm_comes_from_the_estimates_manifest_unless_configured(tmp_path):
    import json

    from uwfuse.fuse.pipeline import with_camera_lever_arm

    assert with_camera_lever_arm(FuseConfig(), tmp_path).camera_lever_arm_m is None
    T = np.eye(4)
    T[:3, 3] = [0.4, 0.05, -0.15]
    (tmp_path / "manifest.json").write_text(json.dumps({"T_body_sensor": {"camera": T.tolist()}}))
    assert with_camera_lever_arm(FuseConfig(), tmp_path).camera_lever_arm_m == (0.4, 0.05, -0.15)
    mine = FuseConfig(camera_lever_arm_m=(0.0, 0.0, 0.0))
    assert with_camera_lever_arm(mine, tmp_path).camera_lever_arm_m == (0.0, 0.0, 0.0)
    (tmp_path / "manifest.json").write_text("{}")  # an older manifest: no lever arm
    assert with_camera_lever_arm(FuseConfig(), tmp_path).camera_lever_arm_m is None


def test_sonar_heave_reading_is_taken_out_with_the_camera_heave():
    """A body going 0.2 m forward and 0.02 m down per interval, seen by a sonar that reads
    −0.3 m of surge per metre of heave (a tilted fan under ice): with its heave column the
    fusion recovers 0.2 m in the sonar factor and in the camera's scale; without it (or in a
    sonar-only run) the sonar's 0.194 m stands."""
    t = np.arange(11) * 0.1
    t_body = np.array([0.2, 0.0, 0.02])
    J = np.array([-0.3, 0.01, 0.002])  # d(dx m, dy m, dyaw rad) per metre of heave
    read = t_body[:2] + J[:2] * t_body[2]
    base = sonar(t, np.full(10, read[0]), np.full(10, read[1]), np.full(10, J[2] * t_body[2]))
    son = SonarEstimates(
        base.t0, base.t1, base.dxy_m, base.dyaw_rad, base.inliers, np.tile(J, (10, 1))
    )
    cam = camera(t, u=t_body / np.linalg.norm(t_body))
    m = compute_measurements(son, cam, FuseConfig(), in_graph=BOTH)
    np.testing.assert_allclose(m.camera_t[1:], np.tile(t_body, (9, 1)), atol=1e-12)
    np.testing.assert_allclose(m.sonar_delta[1:, :2], np.tile(t_body[:2], (9, 1)), atol=1e-12)
    np.testing.assert_allclose(m.sonar_delta[1:, 2], 0.0, atol=1e-12)
    for off in (
        compute_measurements(son, cam, FuseConfig(), in_graph=SONAR_ONLY),  # sonar-only
        compute_measurements(son, cam, FuseConfig(sonar_heave_correction=False), in_graph=BOTH),
        compute_measurements(base, cam, FuseConfig(), in_graph=BOTH),  # no heave columns
    ):
        np.testing.assert_allclose(off.sonar_delta[1:, 0], read[0], atol=1e-12)


def test_weak_sonar_pairs_give_way_to_a_robust_camera():
    """Sonar pairs 2–3 read 30 inliers and a wrong step in a turn (the fan lost the ice): with
    a robust camera over them their intervals carry the held robust sonar translation
    (0.1 m per interval) and their own yaw (the turn, 0.04 rad a pair, not the robust pairs'
    straight 0), both at the largest variance; as measured when the gate is off, in a
    sonar-only run, or where the camera is not robust on average over the pair."""
    from uwfuse.fuse.measurements import weak_sonar_pairs

    t = np.arange(9) * 0.2  # sonar pairs of 0.2 s, camera intervals of 0.1 s
    dx = np.array([0.2, 0.2, 0.5, 0.5, 0.2, 0.2, 0.2, 0.2])
    dyaw = np.array([0.0, 0.0, 0.04, 0.04, 0.0, 0.0, 0.0, 0.0])
    son = sonar(t, dx, dyaw=dyaw, inliers=[300, 300, 30, 30, 300, 300, 300, 300])
    tc = np.arange(17) * 0.1
    cam = camera(tc)
    m = compute_measurements(son, cam, FuseConfig(), in_graph=BOTH)
    assert m.sonar_set_aside == 2
    held = slice(4, 8)  # the camera intervals inside sonar pairs 2 and 3
    np.testing.assert_allclose(m.sonar_delta[held, 0], 0.1, atol=1e-12)
    np.testing.assert_allclose(m.sonar_delta[held, 2], 0.02, atol=1e-12)  # its own turn
    np.testing.assert_allclose(m.sonar_var_t[held], CFG.sonar_trans_var_max)
    np.testing.assert_allclose(m.sonar_var_r[held], CFG.sonar_rot_var_max)
    np.testing.assert_allclose(m.sonar_delta[:4, 0], 0.1, atol=1e-12)  # untouched before
    for measured in (
        compute_measurements(son, cam, FuseConfig(sonar_min_inliers=0), in_graph=BOTH),
        compute_measurements(son, cam, FuseConfig(), in_graph=SONAR_ONLY),  # sonar-only
        compute_measurements(son, camera(tc, inliers=150), FuseConfig(), in_graph=BOTH),
    ):
        np.testing.assert_allclose(measured.sonar_delta[held, 0], 0.25, atol=1e-12)
        assert measured.sonar_set_aside == 0
    # the camera's own average decides: one failed camera pair among the pair's two halves
    inl = np.full(16, 300)
    inl[4] = 0  # mean over pair 2's intervals 4–5: 150 < 200
    cam2 = CameraEstimates(cam.t0, cam.t1, cam.u, cam.drpy_rad, inl)
    weak = weak_sonar_pairs(son, node_times_ns(cam2), inl.astype(float), 50, 200)
    np.testing.assert_array_equal(weak, [False, False, False, True, False, False, False, False])
    # a pair outside the camera's span is never gated
    late = sonar(np.arange(9) * 0.2 + 10.0, dx, inliers=[30] * 8)
    assert not weak_sonar_pairs(late, node_times_ns(cam), np.full(16, 300.0), 50, 200).any()


def test_sonar_min_inliers_is_validated():
    from uwfuse.errors import ConfigError

    for bad in (-1, 201):
        with pytest.raises(ConfigError, match="sonar_min_inliers"):
            FuseConfig(sonar_min_inliers=bad).validate()


def test_weak_sonar_rule_is_counted_in_fused_runs_only():
    """The run's counts give the sonar pairs set aside; a camera-only baseline has no sonar
    factors to set aside, and its camera factors are those of the rule switched off."""
    t = np.arange(9) * 0.2
    son = sonar(t, np.full(8, 0.2), inliers=[300, 300, 30, 30, 300, 300, 300, 300])
    cam = camera(np.arange(17) * 0.1, u=(1.0, 0.0, 0.0))
    fused = fuse_estimates(son, cam, FuseConfig())
    assert fused.counts["sonar_pairs_set_aside"] == 2
    cam_only = fuse_estimates(son, cam, FuseConfig(), sensors=("camera",))
    off = fuse_estimates(son, cam, FuseConfig(sonar_min_inliers=0), sensors=("camera",))
    assert cam_only.counts["sonar_pairs_set_aside"] == 0
    np.testing.assert_array_equal(cam_only.trajectory.cov6, off.trajectory.cov6)


def test_weak_sonar_before_any_robust_velocity_is_used_as_measured():
    """Three camera intervals at 0.5 m/s (0.1 s, 0.05 m each) under a robust camera, every
    sonar pair at 30 inliers: there is no robust sonar velocity to hold, so the weak pairs are
    used as measured (the paper's rule) and the vehicle moves, by default as with the gate
    off; once a robust pair exists, a later weak one is held at it."""
    son, cam = constant_motion(np.full(3, 30), np.full(3, 300), dt=0.1, step_m=(0.05, 0, 0))
    for cfg in (FuseConfig(), FuseConfig(sonar_min_inliers=0)):
        res = fuse_estimates(son, cam, cfg)
        x = res.trajectory.positions_xyz[:, 0]
        print("x", np.round(x, 6), "set aside", res.counts["sonar_pairs_set_aside"])
        np.testing.assert_allclose(x, [0.0, 0.05, 0.10, 0.15], atol=1e-6)
        assert res.counts["sonar_pairs_set_aside"] == 0
    son, cam = constant_motion([300, 30, 30], np.full(3, 300), dt=0.1, step_m=(0.05, 0, 0))
    son.dxy_m[1:, 0] = 0.2  # the weak pairs read wrong; the held robust 0.05 m stands
    res = fuse_estimates(son, cam, FuseConfig())
    assert res.counts["sonar_pairs_set_aside"] == 2
    np.testing.assert_allclose(res.trajectory.positions_xyz[:, 0], [0, 0.05, 0.1, 0.15], atol=1e-6)


def test_camera_factor_is_validated(tmp_path):
    from uwfuse.config import stage_config
    from uwfuse.errors import ConfigError

    p = tmp_path / "c.toml"
    p.write_text('[fuse]\ncamera_factor = "both"\n')
    with pytest.raises(ConfigError, match="fuse.camera_factor"):
        stage_config(p, "fuse")
    p.write_text('[fuse]\ncamera_factor = "paper"\n')
    assert stage_config(p, "fuse").camera_factor == "paper"
