"""The paper's own numbers (Sec. VI): Table III, Fig. 7 and Fig. 8, through the whole fusion
(GTSAM graph, Levenberg–Marquardt, QR marginals), with the paper's noise model and camera
factor (``sample_data/paper.toml``: Eq. 13's camera translation variance on all axes, the
scale counted as an independent measurement); the anisotropic option and the default camera
factor (the scale counted once) are tested against the same cases at the end."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from uwfuse.config import stage_config
from uwfuse.fuse import fuse_estimates
from uwfuse.fuse.synthetic import constant_motion, fig8_inliers
from uwfuse.io.estimates import CameraEstimates, SonarEstimates

MAX, MIN = 0, 300  # inlier counts giving the maximum / minimum variance (Table II)

# Table III: (sonar, camera) variance case → fused translational variance, weights (son, cam)
TABLE_III = {
    ("MAX", "MAX"): (0.009091, (0.9091, 0.09091)),
    ("MIN", "MIN"): (0.00005, (0.5, 0.5)),
    ("MAX", "MIN"): (0.000909, (0.09091, 0.9091)),
    ("MIN", "MAX"): (0.000099, (0.99, 0.0099)),
}
INLIERS = {"MAX": MAX, "MIN": MIN}
#: the paper's noise model and camera factor: Eq. 13's camera translation variance on all axes
PAPER = stage_config(Path(__file__).parents[1] / "sample_data" / "paper.toml", "fuse")
#: the anisotropic option: across the camera's direction, (|t| · tan 1°)² (floor 1 mm²)
ANISO = replace(PAPER, noise=replace(PAPER.noise, camera_direction_sd_deg=1.0))


def three_node_mission(son: str, cam: str, equal: bool):
    """First pair reliable and equal; second pair with the given cases. In the unequal case
    the camera's direction is rotated 30° off the sonar's, so the two translations differ."""
    t0, t1 = np.array([0.0, 1.0]), np.array([1.0, 2.0])
    sonar = SonarEstimates(
        t0, t1, np.array([[0.1, 0.0], [0.1, 0.0]]), np.zeros(2), np.array([MIN, INLIERS[son]])
    )
    a = 0.0 if equal else np.radians(30.0)
    u = np.array([[1.0, 0.0, 0.0], [np.cos(a), np.sin(a), 0.0]])
    camera = CameraEstimates(t0, t1, u, np.zeros((2, 3)), np.array([MIN, INLIERS[cam]]))
    return sonar, camera


@pytest.mark.parametrize("equal", [True, False], ids=["equal", "not-equal"])
@pytest.mark.parametrize("case", list(TABLE_III), ids=lambda c: f"{c[0]}-{c[1]}")
def test_table_iii(case, equal):
    var_expected, (w_son, w_cam) = TABLE_III[case]
    sonar, camera = three_node_mission(*case, equal=equal)
    res = fuse_estimates(sonar, camera, PAPER)
    P = res.trajectory.position_cov_world
    step_var = P[2, 0, 0] - P[1, 0, 0]
    print(f"{case} {'equal' if equal else 'unequal'}: step variance {step_var:.6g}")
    assert step_var == pytest.approx(var_expected, rel=0.02)

    p = res.trajectory.positions_xyz
    step = p[2] - p[1]
    son_t = np.array([0.1, 0.0])
    a = 0.0 if equal else np.radians(30.0)
    u = np.array([np.cos(a), np.sin(a)])
    cam_t = 0.1 * np.cos(a) * u  # Eq. 8–10: scale from the robust sonar velocity
    if equal:
        np.testing.assert_allclose(step[:2], son_t, atol=1e-9)
    else:
        # Eq. 16: fused = w_son · sonar + w_cam · camera; y isolates the camera's weight
        w_cam_measured = step[1] / cam_t[1]
        w_son_measured = (step[0] - w_cam_measured * cam_t[0]) / son_t[0]
        print(f"  weights measured son={w_son_measured:.5f} cam={w_cam_measured:.5f}")
        assert w_cam_measured == pytest.approx(w_cam, rel=0.02)
        assert w_son_measured == pytest.approx(w_son, rel=0.02)


def _cov_xx(sonar, camera, sensors=None):
    res = fuse_estimates(sonar, camera, PAPER, sensors=sensors)
    return res.trajectory.position_cov_world[:, 0, 0]


def test_fig7_equal_reliable_sensors_halve_the_variance():
    n = 30
    sonar, camera = constant_motion(np.full(n, MIN), np.full(n, MIN))
    fused = _cov_xx(sonar, camera)
    son_only = _cov_xx(sonar, camera, ("sonar",))
    cam_only = _cov_xx(sonar, camera, ("camera",))
    np.testing.assert_allclose(son_only[1:], 1e-4 * np.arange(1, n + 1), rtol=0.02)
    np.testing.assert_allclose(cam_only[1:], 1e-4 * np.arange(1, n + 1), rtol=0.02)
    np.testing.assert_allclose(fused[1:], 0.5 * son_only[1:], rtol=0.02)
    np.testing.assert_allclose(fused[1:], 0.5 * cam_only[1:], rtol=0.02)


def test_fig8_alternating_dropouts():
    son_in, cam_in = fig8_inliers(30, good=MIN)
    sonar, camera = constant_motion(son_in, cam_in, sonar_failed=son_in == 0)
    fused = _cov_xx(sonar, camera)
    son_only = _cov_xx(sonar, camera, ("sonar",))
    cam_only = _cov_xx(sonar, camera, ("camera",))
    s = np.where(son_in >= 200, 1e-4, 1e-2)  # Table I sonar translation
    c = np.sqrt(np.where(cam_in >= 200, 1e-4, 1.0) * s)  # Eq. 13
    expected = np.cumsum(s * c / (s + c))  # Eq. 15, compounding
    print("fused cov_xx", np.round(fused[1:], 7))
    np.testing.assert_allclose(fused[1:], expected, rtol=0.02)
    assert np.all(fused[1:] < son_only[1:]) and np.all(fused[1:] < cam_only[1:])
    # the fused per-step variance never exceeds the worst case of one sensor out
    assert np.max(np.diff(fused)) < 1e-3
    # while each single sensor jumps by two orders of magnitude during its outage
    assert np.max(np.diff(son_only)) > 5e-3 and np.max(np.diff(cam_only)) > 5e-3


def test_anisotropic_camera_translation_variance():
    """The option: a robust camera pair's translation is its direction times the sonar's
    scale, so Eq. 13's variance holds along the direction and the direction's error, (|t| ·
    tan 1°)², across it. Table III's MIN–MIN case: along the motion the fused step variance
    stays the paper's 5e-5 m²; across it the camera's 3.05e-6 m² dominates the sonar's 1e-4."""
    sonar, camera = three_node_mission("MIN", "MIN", equal=True)
    P = fuse_estimates(sonar, camera, ANISO).trajectory.position_cov_world
    step = P[2] - P[1]
    across = (0.1 * np.tan(np.radians(1.0))) ** 2
    # node 1's heading (fused 5e-6 rad²) and pitch (camera 1e-5 rad²) swing the 0.1 m step
    assert step[0, 0] == pytest.approx(5e-5, rel=0.02)
    fused_y = 1e-4 * across / (1e-4 + across)
    assert step[1, 1] == pytest.approx(fused_y + 0.1**2 * 5e-6, rel=0.01)
    assert step[2, 2] == pytest.approx(across + 0.1**2 * 1e-5, rel=0.01)  # z: the camera alone
    # with the camera's direction u 30° off the sonar's step s = (0.1, 0), the step follows
    # u: along it both agree (0.1 cos 30°, Eq. 8's scale), across it the sonar's 0.05 m gets
    # the weight across / (across + 1e-4) = 0.03 (Eq. 16 per axis)
    sonar, camera = three_node_mission("MIN", "MIN", equal=False)
    p = fuse_estimates(sonar, camera, ANISO).trajectory.positions_xyz
    d = p[2] - p[1]
    a = np.radians(30.0)
    u, u_perp = np.array([np.cos(a), np.sin(a)]), np.array([np.sin(a), -np.cos(a)])
    expected = 0.1 * np.cos(a) * u + across / (across + 1e-4) * 0.1 * np.sin(a) * u_perp
    assert d[1] / d[0] == pytest.approx(expected[1] / expected[0], rel=0.02)
    # the paper's isotropic model weighs the two equally (Table III: 0.5 / 0.5)
    p = fuse_estimates(sonar, camera, PAPER).trajectory.positions_xyz
    d = p[2] - p[1]
    assert d[1] / d[0] < 0.5 * np.tan(np.radians(30.0))


def _tangent(rot, trans):
    return np.diag(np.concatenate([rot, trans]).astype(float))


def _compound(step_cov: np.ndarray, step_m: float, n: int) -> np.ndarray:
    """Position covariance (world = body: heading 0) of n straight steps of ``step_m`` along x,
    each with the tangent covariance ``step_cov`` (right perturbation, [rot, trans]):
    Σ_k+1 = Ad(T⁻¹) Σ_k Ad(T⁻¹)ᵀ + Σ_step, Ad(T) = [[R, 0], [t^ R, R]] (R = I here)."""
    t = np.array([-step_m, 0.0, 0.0])  # T⁻¹'s translation
    hat = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    ad = np.eye(6)
    ad[3:, :3] = hat
    cov = np.zeros((6, 6))
    out = [cov[3:, 3:]]
    for _ in range(n):
        cov = ad @ cov @ ad.T + step_cov
        out.append(cov[3:, 3:])
    return np.array(out)


@pytest.mark.parametrize("sd_deg", [0.0, 1.0], ids=["paper-noise", "aniso-1deg"])
def test_fig7_camera_scale_counted_once(sd_deg):
    """Fig. 7's straight run, both sensors robust, with the default camera factor (the scale
    counted once): along the track the fused variance is the sonar's 1e-4 m² a step (not
    half of it); across it (y) both sensors fuse (Eq. 15 per axis: the sonar's 1e-4 with the
    camera's Eq. 13 1e-4, or its direction's (0.1 m · tan 1°)²); z, roll and pitch are the
    camera's. Closed form: the two factors' information summed per step, compounded."""
    n, d = 30, 0.1
    cfg = replace(PAPER, camera_factor="direction")
    cfg = replace(cfg, noise=replace(cfg.noise, camera_direction_sd_deg=sd_deg))
    sonar, camera = constant_motion(np.full(n, MIN), np.full(n, MIN))
    P = fuse_estimates(sonar, camera, cfg).trajectory.position_cov_world
    across = 1e-4 if sd_deg == 0 else (d * np.tan(np.radians(sd_deg))) ** 2
    unobs = cfg.noise.unobserved_var
    son = _tangent([unobs, unobs, 1e-5], [1e-4, 1e-4, unobs])
    cam = _tangent([1e-5] * 3, [unobs, across, across])
    step = np.linalg.inv(np.linalg.inv(son) + np.linalg.inv(cam))
    expected = _compound(step, d, n)
    print(f"sd {sd_deg}: final var x {P[-1, 0, 0]:.6g} y {P[-1, 1, 1]:.6g} z {P[-1, 2, 2]:.6g}")
    np.testing.assert_allclose(P[1:, 0, 0], 1e-4 * np.arange(1, n + 1), rtol=0.02)
    for axis in range(3):
        np.testing.assert_allclose(P[1:, axis, axis], expected[1:, axis, axis], rtol=0.02)
    # the paper's factor halves the along-track variance on the same run (Fig. 7)
    P_paper = fuse_estimates(sonar, camera, PAPER).trajectory.position_cov_world
    np.testing.assert_allclose(P_paper[1:, 0, 0], 0.5e-4 * np.arange(1, n + 1), rtol=0.02)
    # the camera-only baseline keeps the paper's factor whatever the setting
    cam_only = fuse_estimates(sonar, camera, cfg, sensors=("camera",))
    np.testing.assert_allclose(
        cam_only.trajectory.position_cov_world[1:, 0, 0], 1e-4 * np.arange(1, n + 1), rtol=0.02
    )


def test_fig7_camera_vertical_bias_counted_once():
    """``camera_vertical_bias_deg`` b: the camera direction's elevation error that the pairs
    share. On Fig. 7's straight run (30 intervals within the 300 s bias time) each robust
    pair's variance across its step in the vertical gains (0.1 m · tan b)² · 30, so summed over the
    run the bias enters once; the lateral axis and the along-track keep theirs (closed form,
    as above)."""
    n, d, b = 30, 0.1, 0.5
    cfg = replace(PAPER, camera_factor="direction")
    cfg = replace(cfg, noise=replace(cfg.noise, camera_direction_sd_deg=1.0,
                                     camera_vertical_bias_deg=b))  # fmt: skip
    sonar, camera = constant_motion(np.full(n, MIN), np.full(n, MIN))
    P = fuse_estimates(sonar, camera, cfg).trajectory.position_cov_world
    across = (d * np.tan(np.radians(1.0))) ** 2
    vertical = across + (d * np.tan(np.radians(b))) ** 2 * n
    unobs = cfg.noise.unobserved_var
    son = _tangent([unobs, unobs, 1e-5], [1e-4, 1e-4, unobs])
    cam = _tangent([1e-5] * 3, [unobs, across, vertical])
    expected = _compound(np.linalg.inv(np.linalg.inv(son) + np.linalg.inv(cam)), d, n)
    for axis in range(3):
        np.testing.assert_allclose(P[1:, axis, axis], expected[1:, axis, axis], rtol=0.02)
    unbiased = replace(cfg, noise=replace(cfg.noise, camera_vertical_bias_deg=0.0))
    without = fuse_estimates(sonar, camera, unbiased).trajectory.position_cov_world
    # z after 30 steps: 9.5e-4 → 1.66e-3 m² (the pitch's random walk holds most of it)
    assert P[-1, 2, 2] > 1.5 * without[-1, 2, 2]
    np.testing.assert_allclose(P[1:, :2, :2], without[1:, :2, :2], rtol=0.02)


def test_fig7_camera_rotation_rate_bias_per_axis_counted_once():
    """``camera_rot_bias_deg_per_s`` (b_x, b_y, b_z): the camera's rotation rate error that
    its pairs share, per body axis. Fig. 7's straight run, camera only, 30 one-second
    intervals (all within the 300 s bias time): each interval's variance on axis i gains
    (1 s · b_i)² · 30, so the final rotation variance on that axis is 30 v + (30 s · b_i)²,
    the bias once over the run (closed form; the chain does not turn, so the axes add)."""
    n, b = 30, (0.02, 0.05, 0.01)
    cfg = replace(PAPER, noise=replace(PAPER.noise, camera_rot_bias_deg_per_s=b))
    sonar, camera = constant_motion(np.full(n, MIN), np.full(n, MIN))
    cov = fuse_estimates(sonar, camera, cfg, sensors=("camera",)).trajectory.cov6
    v = PAPER.noise.camera_rot_var_min
    for axis in range(3):
        per = v + np.radians(b[axis]) ** 2 * n
        np.testing.assert_allclose(cov[1:, axis, axis], per * np.arange(1, n + 1), rtol=1e-3)
        assert cov[-1, axis, axis] == pytest.approx(n * v + np.radians(n * b[axis]) ** 2, 1e-3)
    plain = fuse_estimates(sonar, camera, PAPER, sensors=("camera",)).trajectory.cov6
    np.testing.assert_allclose(plain[1:, 0, 0], v * np.arange(1, n + 1), rtol=1e-3)
