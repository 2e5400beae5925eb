"""Per-pair errors of estimate CSVs against a simulated mission's ground truth (test helper)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from uwfuse.geometry import make_T, matrix_to_rpy_batch, rpy_to_matrix_batch
from uwfuse.io.estimates import read_camera_estimates, read_sonar_estimates
from uwfuse.io.trajectory import read_ground_truth


def _poses_at(gt, t: np.ndarray) -> np.ndarray:
    """(N, 4, 4) ground-truth body poses at times t (s): linear position, slerp rotation."""
    R = Rotation.from_matrix(rpy_to_matrix_batch(gt.orientations_rpy))
    Rt = Slerp(gt.t, R)(np.clip(t, gt.t[0], gt.t[-1])).as_matrix()
    p = np.stack([np.interp(t, gt.t, gt.positions_xyz[:, i]) for i in range(3)], axis=1)
    return np.array([make_T(Rt[i], p[i]) for i in range(len(t))])


def relative_truth(gt, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
    A, B = _poses_at(gt, t0), _poses_at(gt, t1)
    return np.linalg.inv(A) @ B


def sim_errors(mission: Path, est_dir: Path) -> dict[str, np.ndarray]:
    gt = read_ground_truth(mission / "ground_truth.csv")
    son = read_sonar_estimates(est_dir / "sonar_estimates.csv")
    cam = read_camera_estimates(est_dir / "camera_estimates.csv")
    out: dict[str, np.ndarray] = {}
    ok = son.inliers > 0
    Ts = relative_truth(gt, son.t0[ok], son.t1[ok])
    step = np.linalg.norm(Ts[:, :2, 3], axis=1)
    out["sonar_step_m"] = step
    out["sonar_trans_err_frac"] = np.linalg.norm(son.dxy_m[ok] - Ts[:, :2, 3], axis=1) / step
    yaw_true = matrix_to_rpy_batch(Ts[:, :3, :3])[:, 2]
    out["sonar_yaw_err_deg"] = np.degrees(
        np.abs(np.angle(np.exp(1j * (son.dyaw_rad[ok] - yaw_true))))
    )
    out["sonar_ok_frac"] = np.array([ok.mean()])
    ok = cam.inliers > 0
    Tc = relative_truth(gt, cam.t0[ok], cam.t1[ok])
    R_est = rpy_to_matrix_batch(cam.drpy_rad[ok])
    dR = np.swapaxes(R_est, 1, 2) @ Tc[:, :3, :3]
    out["camera_rot_err_deg"] = np.degrees(Rotation.from_matrix(dR).magnitude())
    # signed per-axis errors (estimate − truth) of roll, pitch, yaw: a bias shows in the mean
    out["camera_rpy_signed_err_deg"] = np.degrees(
        cam.drpy_rad[ok] - matrix_to_rpy_batch(Tc[:, :3, :3])
    )
    tt = Tc[:, :3, 3] / np.linalg.norm(Tc[:, :3, 3], axis=1, keepdims=True)
    out["camera_dir_err_deg"] = np.degrees(np.arccos(np.clip((cam.u[ok] * tt).sum(axis=1), -1, 1)))
    out["camera_ok_frac"] = np.array([ok.mean()])
    return out


def summary(errs: dict[str, np.ndarray]) -> str:
    lines = []
    for k, v in errs.items():
        if v.ndim == 2:
            lines.append(
                f"{k:24s} mean {np.round(v.mean(axis=0), 4)}  median|e| "
                f"{np.round(np.median(np.abs(v), axis=0), 4)}  n {len(v)}"
            )
        else:
            lines.append(
                f"{k:24s} median {np.median(v):9.4f}  p90 {np.percentile(v, 90):9.4f}  n {len(v)}"
            )
    return "\n".join(lines)
