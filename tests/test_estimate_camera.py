"""Camera estimator on rendered pairs with known relative pose: signs and the extrinsic."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from tests.helpers.camera_scene import R_BC, D, H, K, W, render, scene
from uwfuse.estimate.camera import CameraTracker
from uwfuse.estimate.config import CameraConfig
from uwfuse.estimate.essential import camera_to_body, follow_direction, refine_sampson, sampson
from uwfuse.geometry import make_T, matrix_to_rpy, rpy_to_matrix
from uwfuse.io.frames import CameraFrame, CameraInfo


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(
        math.acos(np.clip(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))
    )


@pytest.mark.parametrize(
    ("mount_rpy_deg", "motion"),
    [
        ((90.0, 0.0, 90.0), (0.25, 0.02, 0.01, 0.3, -0.2, 1.0)),
        ((90.0, -15.0, 90.0), (0.2, -0.08, 0.03, -0.5, 0.4, -2.0)),  # camera pitched up 15°
        ((90.0, 0.0, 120.0), (0.1, 0.15, -0.05, 0.0, 0.0, 0.5)),  # camera yawed 30° to starboard
    ],
)
def test_rendered_pairs_recover_body_motion(mount_rpy_deg, motion) -> None:
    mount = rpy_to_matrix(*np.radians(mount_rpy_deg))
    T_bc = make_T(mount, np.zeros(3))
    X, vals = scene()
    dx, dy, dz, r, p, y = motion
    T1 = make_T(rpy_to_matrix(*np.radians([r, p, y])), np.array([dx, dy, dz]))
    info = CameraInfo(W, H, K, D, T_bc)
    tr = CameraTracker(CameraConfig(), info)
    assert tr.step(CameraFrame(0, 0, render(X, vals, T_bc, np.eye(4)))) == []
    (m,) = tr.step(CameraFrame(1, 33_000_000, render(X, vals, T_bc, T1))) + tr.flush()
    rot_err = np.degrees(np.array(m.drpy)) - np.array([r, p, y])
    dir_err = _angle_deg(np.array(m.u), np.array([dx, dy, dz]))
    print(
        f"mount {mount_rpy_deg} motion {motion}: rpy err {rot_err} dir err {dir_err:.2f}°",
        m.inliers,
    )
    assert m.inliers > 200
    assert np.abs(rot_err).max() < 0.1
    assert dir_err < 3.0


def test_sequence_keeps_tracks_and_resets_on_period() -> None:
    X, vals = scene(seed=1)
    T_bc = make_T(R_BC, np.zeros(3))
    cfg = CameraConfig(reset_period_s=0.1)
    tr = CameraTracker(cfg, CameraInfo(W, H, K, D, T_bc))
    pose = np.eye(4)
    step = make_T(rpy_to_matrix(0.0, 0.0, math.radians(0.3)), np.array([0.05, 0.0, 0.0]))
    results, detections = [], []
    orig = tr._detect
    tr._detect = lambda img: (detections.append(len(tr.pts)), orig(img))
    for i in range(8):
        results += tr.step(CameraFrame(i, i * 33_333_333, render(X, vals, T_bc, pose)))
        pose = pose @ step
    results += tr.flush()
    assert len(results) == 7
    dir_err = [_angle_deg(np.array(m.u), np.array([0.05, 0.0, 0.0])) for m in results]
    print("5 cm steps: direction errors", np.round(dir_err, 2))
    assert np.median(dir_err) < 3.0 and max(dir_err) < 6.0
    for m in results:
        assert math.degrees(m.drpy[2]) == pytest.approx(0.3, abs=0.05)
    # tracks are carried between pairs (≈390 > camera.REDETECT_BELOW); corners are detected only on
    # the first pair and at the first pair whose t0 is past the 0.1 s period (t0 = 0.133 s)
    assert detections == [0, 0]
    assert [m.tracks > 300 for m in results] == [True] * 7


def test_static_camera_is_failure_not_motion() -> None:
    X, vals = scene(seed=2)
    T_bc = make_T(R_BC, np.zeros(3))
    tr = CameraTracker(CameraConfig(), CameraInfo(W, H, K, D, T_bc))
    img = render(X, vals, T_bc, np.eye(4))
    tr.step(CameraFrame(0, 0, img))
    (m,) = tr.step(CameraFrame(1, 1, img))
    assert m.inliers == 0 and all(math.isnan(v) for v in m.u)


def test_camera_to_body_conversion() -> None:
    # camera moves +z (forward along its optical axis): points move −z
    u, R_b = camera_to_body(np.eye(3), np.array([0.0, 0.0, -1.0]), make_T(R_BC, np.zeros(3)))
    np.testing.assert_allclose(u, [1.0, 0.0, 0.0], atol=1e-12)  # body forward
    # body yaws +10° (to starboard): R_b must be Rz(10°)
    Rb_true = rpy_to_matrix(0.0, 0.0, math.radians(10))
    R_c = R_BC.T @ Rb_true @ R_BC  # camera-frame motion
    u, R_b = camera_to_body(R_c.T, np.array([0.0, 0.0, -1.0]), make_T(R_BC, np.array([0.5, 0, 0])))
    np.testing.assert_allclose(matrix_to_rpy(R_b), [0.0, 0.0, math.radians(10)], atol=1e-12)


def _rot_err_deg(A: np.ndarray, B: np.ndarray) -> float:
    return math.degrees(math.acos(np.clip((np.trace(A.T @ B) - 1.0) / 2.0, -1.0, 1.0)))


def test_planar_twin_resolved_by_the_previous_direction() -> None:
    """A 3 cm step under a flat ceiling 4.5 m away: the homography's twin explains the noisy
    flow about as well as the truth but is ~0.4° off in rotation (its translation lies along
    the plane normal). Given the previous (true) direction, the choice is on the truth's side
    in every trial (the rest is the noise of a planar scene); choosing by the Sampson cost
    alone picks the twin in some trials (checked too: the case keeps testing the ambiguity)."""
    rng = np.random.default_rng(7)
    T_bc = make_T(np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]]), np.zeros(3))
    tr = CameraTracker(CameraConfig(), CameraInfo(W, H, K, D, T_bc))
    thr = 1.0 / tr.f
    picked_err, twin_err, cost_only_wrong = [], [], 0
    for _ in range(20):
        n_pts = 250
        Xc0 = np.column_stack(
            [rng.uniform(-3, 3, n_pts), rng.uniform(-2.2, 2.2, n_pts), np.full(n_pts, 4.5)]
        )
        R_cam = rpy_to_matrix(*np.radians(rng.normal(0, 0.05, 3)))  # camera rotation 0 → 1
        t_cam = np.array([0.03, rng.normal(0, 0.003), rng.normal(0, 0.002)])
        R_pts, t_pts = R_cam.T, -R_cam.T @ t_cam  # points move: X1 = R X0 + t
        Xc1 = Xc0 @ R_pts.T + t_pts
        na = Xc0[:, :2] / Xc0[:, 2:] + rng.normal(0, 0.3 / tr.f, (n_pts, 2))
        nb = Xc1[:, :2] / Xc1[:, 2:] + rng.normal(0, 0.3 / tr.f, (n_pts, 2))
        Hm, _ = cv2.findHomography(na, nb, 0)
        _, Rs, ts, _ = cv2.decomposeHomographyMat(Hm, np.eye(3))
        cands = [(Ri, ti.ravel() / np.linalg.norm(ti)) for Ri, ti in zip(Rs, ts, strict=True)]
        R_twin = max(cands, key=lambda c: _rot_err_deg(c[0], R_pts))[0]
        twin_err.append(_rot_err_deg(R_twin, R_pts))
        assert twin_err[-1] > 0.3  # the twin is offered
        prior = t_cam / np.linalg.norm(t_cam)
        fits = [refine_sampson(na, nb, Ri, ti, 8, thr) for Ri, ti in cands]
        rotations = [Ri for Ri, _ in cands]
        its, ratio = tr.cfg.refine_iterations, tr.cfg.direction_prior_cost_ratio
        R_sel, _ = follow_direction(na, nb, fits[0], rotations, thr, prior, its, ratio)
        picked_err.append(_rot_err_deg(R_sel, R_pts))
        assert picked_err[-1] < _rot_err_deg(R_sel, R_twin)  # on the truth's side
        cost = [np.mean(np.minimum((sampson(na, nb, Rr, tt) / thr) ** 2, 1.0)) for Rr, tt in fits]
        cost_only_wrong += _rot_err_deg(fits[int(np.argmin(cost))][0], R_pts) > 0.3
    print(
        f"\npicked rotation error median {np.median(picked_err):.3f}° max "
        f"{max(picked_err):.3f}° (twins {min(twin_err):.2f}–{max(twin_err):.2f}°); by cost "
        f"alone the twin won {cost_only_wrong}/20"
    )
    assert np.median(picked_err) < 0.06
    assert cost_only_wrong >= 1


def test_rotation_with_the_direction_held_loses_the_roll_sway_trade() -> None:
    """A 2 cm step under relief 2.4–3.7 m away: 1–3 px of parallax, so the pair's own
    direction is noisy and its rotation absorbs that noise (a rotation about the step trades
    for a sideways step). Refined with the direction held at a better one (``fix_t``; the
    trailing chord's in the tracker), the rotation error falls several-fold."""
    rng = np.random.default_rng(3)
    f = 381.0
    free, held = [], []
    for _ in range(30):
        n = 400
        xy = rng.uniform(-0.8, 0.8, (n, 2))
        X0 = np.column_stack([xy, np.ones(n)]) * rng.uniform(2.4, 3.7, (n, 1))
        R = rpy_to_matrix(*np.radians(rng.normal(0, 0.3, 3)))
        t_cam = np.array([0.02, 0.004, 0.001])  # camera motion, camera-0 frame (m)
        X1 = (X0 - t_cam) @ R  # points in camera 1: R_10 = Rᵀ
        na = X0[:, :2] / X0[:, 2:]
        nb = X1[:, :2] / X1[:, 2:] + rng.normal(0, 0.3 / f, (n, 2))
        E, m = cv2.findEssentialMat(na, nb, np.eye(3), method=cv2.USAC_ACCURATE, threshold=1 / f)
        _, R_est, t_est, _, _ = cv2.recoverPose(
            E, na, nb, np.eye(3), distanceThresh=1e4, mask=m.copy()
        )
        R_true = R.T  # points move: x1 = R_10 x0 + t
        R1, _ = refine_sampson(na, nb, R_est, t_est.ravel(), 8, 1 / f)
        t_true = -R_true @ t_cam
        R2, _ = refine_sampson(na, nb, R1, t_true, 8, 1 / f, fix_t=True)
        free.append(_rot_err_deg(R1, R_true))
        held.append(_rot_err_deg(R2, R_true))
    rms_free, rms_held = np.sqrt(np.mean(np.square(free))), np.sqrt(np.mean(np.square(held)))
    print(f"rotation error RMS: free {rms_free:.4f}°, direction held {rms_held:.4f}°")
    assert rms_held < 0.4 * rms_free


def _sideslip_run(centred: bool, kept: list[int] | None = None) -> tuple[np.ndarray, list]:
    """A body that does not turn while its direction of travel in the body frame swings from
    straight ahead to 25° to starboard over 30 frames (a growing sideslip, as in a turn's
    entry): the direction errors (deg) of the tracker's pairs, and the motions. ``kept``
    collects how many chords the tracker holds after each frame."""
    X, vals = scene(seed=3)
    T_bc = make_T(R_BC, np.zeros(3))
    cfg = CameraConfig(direction_centred=centred, reset_period_s=100.0)
    tr = CameraTracker(cfg, CameraInfo(W, H, K, D, T_bc))
    pose, truth, out = np.eye(4), [], []
    n = 31
    for i in range(n):
        out += tr.step(CameraFrame(i, i * 33_333_333, render(X, vals, T_bc, pose)))
        if kept is not None:
            kept.append(len(tr._chords))
        a = math.radians(25.0) * i / (n - 2)
        v = 0.06 * np.array([math.cos(a), math.sin(a), 0.0])
        truth.append(v)
        pose = pose @ make_T(np.eye(3), v)
    out += tr.flush()
    err = np.array([_angle_deg(np.array(m.u), t) for m, t in zip(out, truth, strict=False)])
    return err, out


def test_centred_chord_follows_a_changing_direction_of_travel() -> None:
    """The trailing chord (20 frames) averages the last 20 steps, so it lags a direction that
    turns in the body frame by about half its baseline; the chord centred on each pair does
    not (direction and rotation errors on the pairs with a full chord behind them)."""
    trail, out_t = _sideslip_run(False)
    cent, out_c = _sideslip_run(True)
    assert len(out_t) == len(out_c) == 30 and all(m.inliers > 200 for m in out_c)
    assert [m.t0_ns for m in out_c] == [m.t0_ns for m in out_t]  # all of them, in order
    mid = slice(10, 20)  # a full chord behind and the centred one ahead
    print(f"\ndirection error, trailing {np.median(trail[mid]):.2f}°, centred "
          f"{np.median(cent[mid]):.2f}°")  # fmt: skip
    assert np.median(trail[mid]) > 3.0  # the lag (so the test can fail)
    assert np.median(cent[mid]) < 0.25 * np.median(trail[mid])
    # rotation: the body does not turn; held at a lagging direction, it absorbs the lag
    rot_c = max(abs(math.degrees(v)) for m in out_c[mid] for v in m.drpy)
    assert rot_c < 0.03


def test_centred_chords_are_trimmed_without_changing_the_motions(monkeypatch) -> None:
    """Over a long reset period the tracker drops the chords of the pairs it has handed out
    (every TRIM_BLOCK of them), so its memory stays flat; the motions are the same bits."""
    import uwfuse.estimate.camera as camera_module

    full_kept: list[int] = []
    _, full = _sideslip_run(True, full_kept)
    monkeypatch.setattr(camera_module, "TRIM_BLOCK", 3)
    kept: list[int] = []
    _, trimmed = _sideslip_run(True, kept)
    assert trimmed == full  # frozen dataclasses: every field, bit for bit
    assert max(full_kept) == 30  # untrimmed, one chord per pair of the chain
    # trimmed: the pairs waiting for their centred chord (half the 20-frame baseline) + < 3
    assert max(kept) <= 10 + 3
