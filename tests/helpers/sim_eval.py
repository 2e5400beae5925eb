"""Test helpers on simulated missions: per-pair errors of estimate CSVs against the ground
truth, and sonar pings tracked pair by pair beside the renderer's true correspondences."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from uwfuse.estimate.config import EstimateConfig
from uwfuse.estimate.sonar import SonarEstimator
from uwfuse.estimate.sonar_image import pixels_to_metres
from uwfuse.evaluate.associate import poses_at
from uwfuse.geometry import matrix_to_rpy_batch, rpy_to_matrix_batch
from uwfuse.io.estimates import read_camera_estimates, read_sonar_estimates
from uwfuse.io.frames import SonarFrame, SonarGeometry
from uwfuse.io.trajectory import read_ground_truth
from uwfuse.sim.mission import Scene, sonar_times_ns


def relative_truth(gt, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
    """(N, 4, 4) true body motion from t0 to t1 (s), poses interpolated (clamped to the ends)."""
    A, B = poses_at(gt, t0), poses_at(gt, t1)
    return np.linalg.inv(A) @ B


def _camera_lever_arm(est_dir: Path) -> np.ndarray:
    """The camera mount's lever arm (3,) m, body frame, as ``uwfuse estimate`` recorded it."""
    from uwfuse.config import load_config
    from uwfuse.fuse.pipeline import with_camera_lever_arm

    arm = with_camera_lever_arm(load_config(None)["fuse"], est_dir).camera_lever_arm_m
    return np.zeros(3) if arm is None else np.asarray(arm, dtype=float)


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
    # the CSV's direction is the lens's (docs/design.md): the body's step plus the lens's swing
    # (R − I)·p about the body origin (p: the mount's lever arm, from manifest.json); on the
    # simulated turns dive the two differ by up to ~10° (0.4 m arm, 25°/s of yaw)
    arm = _camera_lever_arm(est_dir)
    lens = Tc[:, :3, 3] + (Tc[:, :3, :3] @ arm - arm)
    tt = lens / np.linalg.norm(lens, axis=1, keepdims=True)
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


def range_bearing(P: np.ndarray, z: float, T_bs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sonar (range, bearing) of body points (x, y) of ``P`` on the plane z_body = ``z``."""
    ps = (np.column_stack([P, np.full(len(P), z)]) - T_bs[:3, 3]) @ T_bs[:3, :3]
    return np.linalg.norm(ps, axis=1), np.arctan2(ps[:, 1], ps[:, 0])


def true_world(scene, T_wb, r, b):
    """World points on the simulated surface at sonar range/bearing (r, b): the first crossing
    of the constant-range arc with the height field (the renderer's own geometry)."""
    W, T_bs = scene.world, scene.sonar.T_bs
    T_ws = T_wb @ T_bs
    es = np.radians(np.linspace(-25, 25, 501))
    ce, se = np.cos(es)[None], np.sin(es)[None]
    rr, bb = r[:, None], b[:, None]
    ds = np.stack([rr * ce * np.cos(bb), rr * ce * np.sin(bb), -W.sign * rr * se], -1)
    pw = ds @ T_ws[:3, :3].T + T_ws[:3, 3]
    f = W.sign * (
        pw[..., 2] - W.height(pw[..., 0].astype(np.float32), pw[..., 1].astype(np.float32))
    )
    cross = (f[:, :-1] > 0) & (f[:, 1:] <= 0)
    k = np.argmax(cross, axis=1)
    i = np.arange(len(k))
    t = f[i, k] / (f[i, k] - f[i, k + 1])
    return pw[i, k] + t[:, None] * (pw[i, k + 1] - pw[i, k]), cross.any(axis=1)


@dataclass
class SonarPair:
    """Pings i, i + 1 tracked by the estimator, with the truth for the same tracks."""

    t0: int  # ping times, ns
    t1: int
    T0: np.ndarray  # true body → world poses (4×4) at the pings
    T1: np.ndarray
    z0: float  # the estimator's leading-edge plane heights (body z, m)
    z1: float
    P: np.ndarray  # LK tracks at ping t0 / t1 on the tracking grid, body (x, y) m
    Q: np.ndarray
    rb0: tuple[np.ndarray, np.ndarray]  # (range, bearing) of P on the z0 plane
    rb1: tuple[np.ndarray, np.ndarray]  # true (range, bearing) at t1 of the points seen at rb0
    ok: np.ndarray  # the surface point of the track was found
    pw: np.ndarray  # (N, 3) that surface point, world (the renderer's truth for rb0)


class SonarRig:
    """The sonar of a simulated mission: pings rendered and tracked pair by pair with the
    estimator, each track beside the renderer's true correspondence."""

    def __init__(self, cfg) -> None:
        self.scene = sc = Scene(cfg)
        self.times_ns = sonar_times_ns(cfg)
        sc.calibrate_sonar(self.times_ns[0])
        self.T_bs = sc.sonar.T_bs
        self.geometry = SonarGeometry(
            sc.sonar.ranges.astype(float), sc.sonar.bearings.astype(float), self.T_bs,
            float(np.radians(cfg.sonar.vertical_aperture_deg)),
        )  # fmt: skip
        self.estimator = SonarEstimator(EstimateConfig().sonar)

    def pair(self, i: int) -> SonarPair:
        sc, geo, est, T = self.scene, self.geometry, self.estimator, self.T_bs
        t0, t1 = int(self.times_ns[i]), int(self.times_ns[i + 1])
        T0 = sc.path.T_world_body(sc.t_rel(t0))
        T1 = sc.path.T_world_body(sc.t_rel(t1))
        f0 = SonarFrame(i, t0, sc.render_sonar(i, t0), geo)
        f1 = SonarFrame(i + 1, t1, sc.render_sonar(i + 1, t1), geo)
        v0, v1 = est.view(f0), est.view(f1)
        pre = est.preprocess
        z0 = pre.surface_z(pre.median_filter(f0.image), geo, -1)
        z1 = pre.surface_z(pre.median_filter(f1.image), geo, -1)
        q0, q1 = est.match(v0, v1)
        P, Q = pixels_to_metres(q0, v0), pixels_to_metres(q1, v1)
        rb0 = range_bearing(P, z0, T)
        pw, ok = true_world(sc, T0, *rb0)
        ps1 = ((pw - T1[:3, 3]) @ T1[:3, :3] - T[:3, 3]) @ T[:3, :3]
        rb1 = (np.linalg.norm(ps1, axis=1), np.arctan2(ps1[:, 1], ps1[:, 0]))
        return SonarPair(t0, t1, T0, T1, z0, z1, P, Q, rb0, rb1, ok, pw)
