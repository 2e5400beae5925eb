"""Analytic checks of uwfuse.evaluate: known offsets, alignments, drift and NEES statistics."""

from __future__ import annotations

import json

import gtsam
import numpy as np
import pytest
from scipy.stats import chi2

from uwfuse.errors import InputError
from uwfuse.evaluate import (
    associate,
    ate,
    consistency,
    drift,
    evaluate_run,
    interpolate,
    node_errors,
    rpe,
    se3_log,
)
from uwfuse.evaluate.associate import from_poses, poses_se3
from uwfuse.geometry import TRANS, make_T, rpy_to_matrix, world_position_covariance
from uwfuse.io.trajectory import Trajectory


def lawnmower(n: int = 400, dt: float = 0.5) -> Trajectory:
    """A 3-D curvy path: a survey pattern with depth changes and attitude wobble."""
    t = np.arange(n) * dt
    s = t / t[-1]
    x = 40 * s
    y = 10 * np.sin(2 * np.pi * 3 * s)
    z = 5 + 2 * np.sin(2 * np.pi * s)
    p = np.stack([x, y, z], axis=1)
    d = np.gradient(p, axis=0)
    yaw = np.arctan2(d[:, 1], d[:, 0])
    rpy = np.stack([0.05 * np.sin(t), 0.03 * np.cos(0.7 * t), yaw], axis=1)
    return Trajectory(t, p, rpy)


def test_constant_offset_gives_that_ate_unaligned_and_zero_aligned():
    gt = lawnmower()
    off = np.array([1.0, 2.0, 2.0])  # |off| = 3 m
    est = Trajectory(gt.t, gt.positions_xyz + off, gt.orientations_rpy)
    un = ate(est, gt, align_se3=False)["translation_m"]
    assert un["rmse"] == pytest.approx(3.0, abs=1e-12)
    assert un["max"] == pytest.approx(3.0, abs=1e-12)
    assert un["std"] == pytest.approx(0.0, abs=1e-9)
    al = ate(est, gt, align_se3=True)
    assert al["translation_m"]["rmse"] < 1e-9
    np.testing.assert_allclose(al["alignment"]["translation_m"], -off, atol=1e-9)
    # translation only: RPE is zero, rotation errors zero
    r = rpe(est, gt, 5.0)
    assert r["translation_m"]["max"] < 1e-9 and r["n_pairs"] > 5


def test_rigidly_moved_and_scaled_trajectory_aligns_to_zero():
    gt = lawnmower()
    R = rpy_to_matrix(0.1, -0.2, 1.0)
    tr = np.array([5.0, -3.0, 1.0])
    T = make_T(R, tr)
    P = T[None] @ poses_se3(gt)
    est = from_poses(gt.t, P)
    assert ate(est, gt, align_se3=False)["translation_m"]["rmse"] > 5.0
    a = ate(est, gt, align_se3=True)
    assert a["translation_m"]["rmse"] < 1e-9
    assert a["rotation_deg"]["max"] < 1e-6
    assert a["alignment"]["rotation_deg"] == pytest.approx(
        np.degrees(np.arccos((np.trace(R) - 1) / 2)), abs=1e-9
    )
    # a scale error is left by SE(3) and removed by Sim(3)
    scaled = Trajectory(gt.t, 1.1 * est.positions_xyz, est.orientations_rpy)
    assert ate(scaled, gt, align_se3=True)["translation_m"]["rmse"] > 0.5
    s = ate(scaled, gt, align_se3=True, with_scale=True)
    assert s["translation_m"]["rmse"] < 1e-9
    assert s["alignment"]["scale"] == pytest.approx(1 / 1.1, rel=1e-12)


def test_umeyama_degenerate_raises():
    t = np.arange(10.0)
    p = np.zeros((10, 3))
    traj = Trajectory(t, p, np.zeros((10, 3)))
    with pytest.raises(InputError, match="degenerate"):
        ate(traj, traj, align_se3=True)


def test_drift_on_a_known_path():
    # a straight 100 m run at 1 m/s; the estimate is 1 % too long (scale error)
    t = np.arange(101.0)
    gt = Trajectory(t, np.stack([t, 0 * t, 0 * t + 3], 1), np.zeros((101, 3)))
    est = Trajectory(t, gt.positions_xyz * [1.01, 1, 1], gt.orientations_rpy)
    d = drift(est, gt)
    assert d["path_length_m"] == pytest.approx(100.0)
    assert d["final_error_m"] == pytest.approx(1.0)
    assert d["final_pct"] == pytest.approx(1.0)
    for delta in (1.0, 5.0, 10.0):
        r = rpe(est, gt, delta, "m")
        assert r["drift_pct"] == pytest.approx(1.0, rel=1e-9)
        assert r["translation_m"]["mean"] == pytest.approx(0.01 * delta, rel=1e-6)
        assert r["n_pairs"] == int(100 // delta)
    rt = rpe(est, gt, 10.0, "s")
    assert rt["n_pairs"] == 10 and rt["translation_m"]["mean"] == pytest.approx(0.1)
    # a square loop of 40 m, the estimate ending 0.4 m off: 1 % of distance travelled
    side = np.linspace(0, 10, 11)[:-1]
    sq = np.concatenate(
        [
            np.stack([side, 0 * side], 1),
            np.stack([10 + 0 * side, side], 1),
            np.stack([10 - side, 10 + 0 * side], 1),
            np.stack([0 * side, 10 - side], 1),
            [[0.0, 0.0]],
        ]
    )
    n = len(sq)
    p = np.column_stack([sq, np.full(n, 2.0)])
    g2 = Trajectory(np.arange(n, dtype=float), p, np.zeros((n, 3)))
    e2 = Trajectory(g2.t, p + np.linspace(0, 1, n)[:, None] * [0.0, 0.4, 0.0], g2.orientations_rpy)
    d2 = drift(e2, g2)
    assert d2["path_length_m"] == pytest.approx(40.0)
    assert d2["final_pct"] == pytest.approx(1.0)


def test_rpe_shorter_than_delta_has_no_pairs():
    gt = lawnmower(20)
    r = rpe(gt, gt, 1e6)
    assert r["n_pairs"] == 0 and np.isnan(r["translation_m"]["rmse"])


def test_association_offsets_and_gaps():
    gt = lawnmower(200, dt=0.1)
    keep = np.r_[0:50, 80:200]  # a gap in the estimate
    est = Trajectory(gt.t[keep] + 0.004, gt.positions_xyz[keep], gt.orientations_rpy[keep])
    e, g = associate(est, gt, max_dt=0.01)
    assert len(e) == len(keep)
    np.testing.assert_allclose(e.t - g.t, 0.004, atol=1e-12)
    with pytest.raises(InputError, match="no estimate/ground-truth timestamps match"):
        associate(est, gt, max_dt=0.003)
    # interpolation: halfway positions
    p, R = interpolate(gt, gt.t[:-1] + 0.05)
    np.testing.assert_allclose(p, 0.5 * (gt.positions_xyz[:-1] + gt.positions_xyz[1:]), atol=1e-9)
    assert R.shape == (199, 3, 3)


def test_se3_log_equals_gtsam_logmap():
    rng = np.random.default_rng(1)
    T = []
    for _ in range(50):
        xi = rng.normal(size=6) * [1, 1, 1, 3, 3, 3]
        T.append(gtsam.Pose3.Expmap(xi).matrix())
    T.append(np.eye(4))
    T.append(gtsam.Pose3.Expmap(np.array([1e-9, 0, 0, 1, 2, 3])).matrix())
    ours = se3_log(np.array(T))
    ref = np.array([gtsam.Pose3.Logmap(gtsam.Pose3(m)) for m in T])
    np.testing.assert_allclose(ours, ref, atol=1e-9)


def _random_spd(rng, n, scales):
    A = rng.normal(size=(n, len(scales), len(scales))) * np.asarray(scales)[None, :, None]
    return A @ np.swapaxes(A, 1, 2) / len(scales) + np.eye(len(scales)) * 1e-6


def _sampled_estimate(rng, gt: Trajectory, cov6: np.ndarray) -> Trajectory:
    """Estimate with T_gt = T_est · Exp(ξ), ξ ~ N(0, cov6) in GTSAM order (right perturbation)."""
    L = np.linalg.cholesky(cov6)
    xi = np.einsum("nij,nj->ni", L, rng.normal(size=(len(gt), 6)))
    Tg = poses_se3(gt)
    Te = np.array([Tg[k] @ gtsam.Pose3.Expmap(-xi[k]).matrix() for k in range(len(gt))])
    return from_poses(gt.t, Te, cov6)


def test_nees_of_samples_from_the_covariance_is_chi2():
    rng = np.random.default_rng(42)
    gt = lawnmower(4000, dt=0.1)
    n = len(gt)
    cov6 = _random_spd(rng, n, [0.02, 0.02, 0.05, 0.5, 0.5, 0.2])
    est = _sampled_estimate(rng, gt, cov6)
    c = consistency(est, gt)
    # 6-DOF pose NEES is exactly χ²₆ by construction; mean 6, sd of the mean sqrt(12/n)
    assert c["pose"]["anees"] == pytest.approx(6.0, abs=4 * np.sqrt(12 / n))
    lo, hi = c["pose"]["anees_95_interval"]
    assert lo < 6.0 < hi and hi - lo < 0.3
    sd_share = np.sqrt(0.0027 * 0.9973 / n)
    assert c["pose"]["inside_3sigma_share"] == pytest.approx(0.9973, abs=4 * sd_share + 1e-3)
    assert c["pose"]["threshold_3sigma"] == pytest.approx(chi2.ppf(0.9973, 6), rel=1e-4)
    # 3-DOF position: the world error is R V(ω) v ≈ R v (small rotations), so ≈ χ²₃
    assert c["position"]["anees"] == pytest.approx(3.0, abs=0.15)
    assert c["position"]["threshold_3sigma"] == pytest.approx(14.16, abs=0.01)
    assert c["position"]["inside_3sigma_share"] > 0.99
    # Mahalanobis ≤ 3 ⇔ NEES ≤ 9: P = 0.9707 for 3 DOF
    assert c["position"]["inside_mahalanobis3_share"] == pytest.approx(0.9707, abs=0.015)

    # overconfident by 4× in variance → NEES 4× larger, far outside the interval
    over = Trajectory(est.t, est.positions_xyz, est.orientations_rpy, est.cov6 / 4)
    co = consistency(over, gt)
    assert co["pose"]["anees"] == pytest.approx(24.0, rel=0.05)
    assert co["position"]["inside_3sigma_share"] < 0.9


def test_position_nees_exact_with_world_errors():
    rng = np.random.default_rng(7)
    gt = lawnmower(5000, dt=0.1)
    n = len(gt)
    cov6 = _random_spd(rng, n, [0.01, 0.01, 0.01, 1.0, 0.3, 0.1])
    Pw = world_position_covariance(gt.rotations, cov6)
    e = np.einsum("nij,nj->ni", np.linalg.cholesky(Pw), rng.normal(size=(n, 3)))
    est = Trajectory(gt.t, gt.positions_xyz + e, gt.orientations_rpy, cov6)
    ne = node_errors(est, gt)["position_nees"]
    assert np.mean(ne) == pytest.approx(3.0, abs=4 * np.sqrt(6 / n))
    # every quantile where a χ²₃ sample puts it (Kolmogorov–Smirnov, α = 0.001)
    from scipy.stats import kstest

    assert kstest(ne, chi2(3).cdf).pvalue > 1e-3


def test_nees_singular_covariance_is_nan_not_crash():
    gt = lawnmower(10)
    cov6 = np.tile(np.eye(6) * 0.01, (10, 1, 1))
    cov6[3, TRANS, TRANS] = 0.0
    est = Trajectory(gt.t, gt.positions_xyz + 0.01, gt.orientations_rpy, cov6)
    c = consistency(est, gt)
    assert c["position"]["n_invalid"] == 1 and c["pose"]["n_invalid"] == 1
    assert c["position"]["nees"]["n"] == 9


def test_evaluate_run_side_by_side_and_json_safe():
    rng = np.random.default_rng(3)
    gt = lawnmower(600, dt=0.2)
    n = len(gt)
    cov6 = np.tile(np.diag([1e-4, 1e-4, 1e-4, 0.04, 0.04, 0.01]), (n, 1, 1))
    fused = _sampled_estimate(rng, gt, cov6)
    drift_xy = np.linspace(0, 1, n)[:, None] * [2.0, -1.0, 0.0]
    sonar = Trajectory(gt.t, gt.positions_xyz + drift_xy, gt.orientations_rpy, cov6 * 4)
    camera = Trajectory(gt.t, gt.positions_xyz * 1.05, gt.orientations_rpy)  # no covariance
    m = evaluate_run(fused, {"sonar": sonar, "camera": camera}, gt)
    json.dumps(m, allow_nan=False)
    assert m["ground_truth"] is True and set(m["trajectories"]) == {"fused", "sonar", "camera"}
    ev = {k: v["evaluation"] for k, v in m["trajectories"].items()}
    ate_u = {k: v["ate"]["unaligned"]["translation_m"]["rmse"] for k, v in ev.items()}
    assert ate_u["fused"] < ate_u["sonar"] and ate_u["fused"] < ate_u["camera"]
    assert ev["sonar"]["drift"]["final_error_m"] == pytest.approx(np.sqrt(5.0))
    assert ev["camera"]["consistency"] is None
    assert [r["delta"] for r in ev["fused"]["rpe"]["distance"]] == [1.0, 5.0, 10.0]
    assert ev["fused"]["consistency"]["pose"]["anees"] == pytest.approx(6.0, abs=0.7)

    # no ground truth: facts only, and a note
    m0 = evaluate_run(fused, {}, None)
    assert m0["ground_truth"] is False and "evaluation" not in m0["trajectories"]["fused"]
    assert any("no ground truth" in s for s in m0["notes"])
    assert m0["trajectories"]["fused"]["path_length_m"] > 40
    # ground truth from another time span: not evaluated, noted, no crash
    far = Trajectory(gt.t + 1e4, gt.positions_xyz, gt.orientations_rpy)
    m1 = evaluate_run(fused, {}, far)
    assert m1["trajectories"]["fused"]["evaluation"] is None and m1["notes"]


def test_ground_truth_at_other_instants_is_interpolated():
    gt = lawnmower(400, dt=0.5)
    # estimate at 10 Hz, between ground-truth stamps: nearest within 10 ms would match 1 in 5
    t = np.arange(gt.t[0], gt.t[-1], 0.1) + 0.03
    t = t[t <= gt.t[-1]]
    from uwfuse.evaluate.associate import resample

    exact = resample(gt, t)
    m = evaluate_run(exact, {}, gt)
    ev = m["trajectories"]["fused"]["evaluation"]
    assert ev["association"] == "interpolated" and ev["n_associated"] == len(t)
    assert ev["ate"]["unaligned"]["translation_m"]["max"] < 1e-9
    # same stamps: nearest, as evo
    assert evaluate_run(gt, {}, gt)["trajectories"]["fused"]["evaluation"]["association"] == (
        "nearest"
    )
