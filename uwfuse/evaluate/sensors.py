"""Per-sensor health: outage windows and per-pair disagreement with the fused motion.

Both work from the public estimates CSVs (``uwfuse.io.estimates``) and a fused trajectory; no
ground truth is needed, so they tell where a sensor was weak or wrong on any dive.
"""

from __future__ import annotations

import numpy as np

from uwfuse.evaluate.associate import poses_at
from uwfuse.evaluate.metrics import _rel
from uwfuse.geometry import rotation_angles, rpy_to_matrix_batch
from uwfuse.io.trajectory import Trajectory


def outage_windows(
    t0: np.ndarray, t1: np.ndarray, inliers: np.ndarray, threshold: int = 200
) -> list[tuple[float, float]]:
    """Runs of consecutive pairs with fewer than ``threshold`` inliers, as (start, end) s:
    from the ``t0`` of the first weak pair to the ``t1`` of the last (paper Sec. V: 200)."""
    weak = np.asarray(inliers) < threshold
    if not weak.any():
        return []
    d = np.diff(np.concatenate([[0], weak.astype(np.int8), [0]]))
    starts = np.nonzero(d == 1)[0]
    ends = np.nonzero(d == -1)[0] - 1
    return [(float(t0[a]), float(t1[b])) for a, b in zip(starts, ends, strict=True)]


def fused_relative_motion(fused: Trajectory, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
    """Fused motion of each pair, ``T_t0_t1 = T_w_t0⁻¹ T_w_t1`` (``geometry.relative_T``,
    batched), the fused poses interpolated at the pair times. (M, 4, 4); pairs outside the
    fused time span are NaN."""
    t0 = np.asarray(t0, dtype=float)
    t1 = np.asarray(t1, dtype=float)
    if len(t0) == 0 or len(fused) == 0:
        return np.full((len(t0), 4, 4), np.nan)
    T = poses_at(fused, np.concatenate([t0, t1]))  # one interpolation for both ends
    out = _rel(T[: len(t0)], T[len(t0) :])
    tol = 1e-6
    outside = (t0 < fused.t[0] - tol) | (t1 > fused.t[-1] + tol)
    out[outside] = np.nan
    return out


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


def sonar_disagreement(fused: Trajectory, sonar) -> dict[str, np.ndarray]:
    """Sonar estimate (x, y, yaw in the body frame at t0) minus the fused motion per pair.

    Returns ``t`` (pair mid-time, s), ``translation_m`` (‖Δ(dx, dy)‖), ``yaw_deg`` (wrapped
    difference, sonar − fused) and ``inliers``; failed pairs are NaN.
    """
    T = fused_relative_motion(fused, sonar.t0, sonar.t1)
    fyaw = np.degrees(np.arctan2(T[:, 1, 0], T[:, 0, 0]))
    dxy = np.asarray(sonar.dxy_m) - T[:, :2, 3]
    return {
        "t": 0.5 * (np.asarray(sonar.t0) + np.asarray(sonar.t1)),
        "translation_m": np.linalg.norm(dxy, axis=1),
        "yaw_deg": _wrap_deg(np.degrees(sonar.dyaw_rad) - fyaw),
        "inliers": np.asarray(sonar.inliers),
    }


def lens_translation(T: np.ndarray, lever_arm_m=None) -> np.ndarray:
    """(M, 3) m: how far the lens at ``lever_arm_m`` (body frame, m) moves over each relative
    body motion ``T`` (M, 4, 4), in the body frame at t0: ``t + R·p − p``. This is the body
    translation less the lens's swing ``(I − R)·p``, the same lever arm ``fuse`` applies
    (``uwfuse.fuse.measurements.lever_arm_swing``); with no lever arm, ``t``."""
    t = T[:, :3, 3]
    if lever_arm_m is None or not np.any(lever_arm_m):
        return t.copy()
    p = np.asarray(lever_arm_m, dtype=float)
    return t + T[:, :3, :3] @ p - p


def camera_disagreement(fused: Trajectory, camera, lever_arm_m=None) -> dict[str, np.ndarray]:
    """Camera estimate vs the fused motion per pair. The camera gives only the lens's
    translation direction, so ``direction_deg`` is the angle between ``u`` and the direction
    of the lens's fused translation (:func:`lens_translation`, the lens at ``lever_arm_m`` m in
    the body frame; NaN where that translation is below 1 mm); ``rotation_deg`` is the angle
    of ``R_camᵀ R_fused`` and ``yaw_deg`` the wrapped yaw difference (camera − fused)."""
    T = fused_relative_motion(fused, camera.t0, camera.t1)
    tf = lens_translation(T, lever_arm_m)
    nf = np.linalg.norm(tf, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        f = tf / nf[:, None]
        cosang = np.clip(np.sum(np.asarray(camera.u) * f, axis=1), -1.0, 1.0)
    direction = np.degrees(np.arccos(cosang))
    direction[~(nf > 1e-3)] = np.nan
    drpy = np.asarray(camera.drpy_rad)
    ok = np.isfinite(drpy).all(axis=1) & np.isfinite(T).all(axis=(1, 2))
    rot = np.full(len(drpy), np.nan)
    if ok.any():
        Rc = rpy_to_matrix_batch(drpy[ok])
        rot[ok] = np.degrees(rotation_angles(np.swapaxes(Rc, 1, 2) @ T[ok, :3, :3]))
    fyaw = np.degrees(np.arctan2(T[:, 1, 0], T[:, 0, 0]))
    return {
        "t": 0.5 * (np.asarray(camera.t0) + np.asarray(camera.t1)),
        "direction_deg": direction,
        "rotation_deg": rot,
        "yaw_deg": _wrap_deg(np.degrees(drpy[:, 2]) - fyaw),
        "inliers": np.asarray(camera.inliers),
    }


def stream_summary(
    t0: np.ndarray, t1: np.ndarray, inliers: np.ndarray, threshold: int = 200
) -> dict:
    """Frames, rate, gaps and weak pairs of one sensor's estimate table (times s)."""
    t0 = np.asarray(t0, dtype=float)
    t1 = np.asarray(t1, dtype=float)
    n = len(t0)
    if n == 0:
        return {"pairs": 0, "frames": 0}
    dt = t1 - t0
    med = float(np.median(dt))
    win = outage_windows(t0, t1, inliers, threshold)
    inl = np.asarray(inliers)
    return {
        "pairs": n,
        "frames": n + 1,
        "duration_s": float(t1[-1] - t0[0]),
        "rate_hz": 1.0 / med if med > 0 else float("nan"),
        "median_interval_s": med,
        "max_interval_s": float(np.max(dt)),
        "gaps": int(np.sum(dt > 1.5 * med)),
        "failed_pairs": int(np.sum(inl == 0)),
        "weak_pairs": int(np.sum(inl < threshold)),
        "median_inliers": float(np.median(inl)),
        "outage_windows": len(win),
        "outage_total_s": float(sum(b - a for a, b in win)),
        "longest_outage_s": float(max((b - a for a, b in win), default=0.0)),
    }
