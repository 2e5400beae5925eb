"""Synthetic estimate tables for the paper's Sec. VI cases, tests and benchmarks.

These produce the public estimate tables directly (no images): constant motion with chosen
inlier counts (Table III, Fig. 7, Fig. 8), and long noisy missions with unsynchronised sonar
and the vehicle's own navigation sensors on them (benchmarks).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from uwfuse.io.estimates import CameraEstimates, SonarEstimates

if TYPE_CHECKING:
    from uwfuse.io.nav_inputs import NavInputs


def constant_motion(
    sonar_inliers: np.ndarray,
    camera_inliers: np.ndarray,
    dt: float = 1.0,
    step_m: tuple[float, float, float] = (0.1, 0.0, 0.0),
    dyaw_rad: float = 0.0,
    t_start: float = 0.0,
    sonar_failed: np.ndarray | None = None,
) -> tuple[SonarEstimates, CameraEstimates]:
    """Sonar and camera pairs on the same timestamps, each step the same body-frame motion.

    ``sonar_inliers``/``camera_inliers`` (K,) per pair; ``sonar_failed`` (K,) bool marks
    pairs written without motion (a failed estimate: 0 inliers, empty fields).
    """
    k = len(sonar_inliers)
    t0 = t_start + dt * np.arange(k)
    t1 = t0 + dt
    step = np.asarray(step_m, dtype=float)
    dxy = np.tile(step[:2], (k, 1))
    dyaw = np.full(k, dyaw_rad)
    drpy = np.column_stack([np.zeros((k, 2)), dyaw])
    n_son = np.asarray(sonar_inliers, dtype=np.int64).copy()
    if sonar_failed is not None:
        dxy[sonar_failed] = np.nan
        dyaw[sonar_failed] = np.nan
        n_son[sonar_failed] = 0
    u = np.tile(step / np.linalg.norm(step), (k, 1))
    return (
        SonarEstimates(t0, t1, dxy, dyaw, n_son),
        CameraEstimates(t0.copy(), t1.copy(), u, drpy, np.asarray(camera_inliers, np.int64)),
    )


def fig8_inliers(n_pairs: int = 30, good: int = 300) -> tuple[np.ndarray, np.ndarray]:
    """Inlier counts of the paper's Fig. 8: camera out at frames 6–10 and 16–20, sonar out at
    11–15 and 21–25 (frame f is the pair ending at node f, 1-based), both good elsewhere."""
    frames = np.arange(1, n_pairs + 1)
    cam = np.where(((frames >= 6) & (frames <= 10)) | ((frames >= 16) & (frames <= 20)), 0, good)
    son = np.where(((frames >= 11) & (frames <= 15)) | ((frames >= 21) & (frames <= 25)), 0, good)
    return son.astype(np.int64), cam.astype(np.int64)


def survey_path(
    n_camera: int, camera_fps: float = 30.0, speed_m_s: float = 1.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The long missions' path: times (n_camera + 1,) s at ``camera_fps``, R_world_body
    (…, 3, 3), positions (…, 3) m (NED) and body velocities (…, 3) m/s; gentle turns, roll and
    pitch of ~1°, ``speed_m_s`` forward."""
    from uwfuse.geometry import rpy_to_matrix_batch

    dt = 1.0 / camera_fps
    t = np.arange(n_camera + 1) * dt
    yaw_rate = 0.05 * np.sin(2 * np.pi * t / 120.0)  # rad/s
    yaw = np.cumsum(np.concatenate([[0.0], yaw_rate[:-1] * dt]))
    pitch = 0.02 * np.sin(2 * np.pi * t / 17.0)
    roll = 0.02 * np.sin(2 * np.pi * t / 11.0)
    R = rpy_to_matrix_batch(np.column_stack([roll, pitch, yaw]))
    v_body = np.column_stack(
        [np.full(len(t), speed_m_s), 0.05 * np.sin(t / 7.0), 0.05 * np.sin(t / 13.0)]
    )
    steps = np.einsum("nij,nj->ni", R[:-1], v_body[:-1]) * dt
    p = np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
    return t, R, p, v_body


def survey_mission(
    n_camera: int,
    seed: int = 0,
    camera_fps: float = 30.0,
    speed_m_s: float = 1.0,
    sonar_period_s: tuple[float, float] = (0.067, 1.0),
) -> tuple[SonarEstimates, CameraEstimates]:
    """A long noisy mission on :func:`survey_path`: camera at ``camera_fps``, sonar pings at
    random periods in ``sonar_period_s`` (not synchronised), realistic noise and inlier counts
    with occasional dropouts. Deterministic for a seed."""
    from uwfuse.geometry import matrix_to_rpy_batch

    rng = np.random.default_rng(seed)
    dt = 1.0 / camera_fps
    t, R, p, _ = survey_path(n_camera, camera_fps, speed_m_s)

    def rel(i0: np.ndarray, i1: np.ndarray):
        Rr = np.swapaxes(R[i0], 1, 2) @ R[i1]
        tr = np.einsum("nji,nj->ni", R[i0], p[i1] - p[i0])
        return Rr, tr

    # camera pairs
    i0 = np.arange(n_camera)
    Rr, tr = rel(i0, i0 + 1)
    rpy = matrix_to_rpy_batch(Rr) + rng.normal(0, 3e-4, (n_camera, 3))
    u = tr / np.linalg.norm(tr, axis=1)[:, None] + rng.normal(0, 0.01, (n_camera, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    cam_in = rng.integers(150, 400, n_camera)
    cam_in[rng.random(n_camera) < 0.02] = 0
    camera = CameraEstimates(t[:-1].copy(), t[1:].copy(), u, rpy, cam_in)

    # sonar pings: random periods, times interpolated on the camera clock's truth
    periods = rng.uniform(*sonar_period_s, size=int(t[-1] / sonar_period_s[0]) + 2)
    tp = np.concatenate([[0.013], 0.013 + np.cumsum(periods)])
    tp = tp[tp < t[-1]]
    j = np.minimum((tp / dt).astype(int), n_camera - 1)
    Rs, ts = rel(j[:-1], j[1:])
    syaw = matrix_to_rpy_batch(Rs)[:, 2] + rng.normal(0, 2e-3, len(j) - 1)
    sxy = ts[:, :2] * (1 + rng.normal(0, 0.01, (len(j) - 1, 1)))
    son_in = rng.integers(150, 400, len(j) - 1)
    son_in[rng.random(len(j) - 1) < 0.02] = 0
    sonar = SonarEstimates(tp[:-1], tp[1:], sxy, syaw, son_in)
    return sonar, camera


def survey_navigation(
    n_camera: int,
    seed: int = 0,
    camera_fps: float = 30.0,
    speed_m_s: float = 1.0,
    outage_every_s: float = 300.0,
    outage_s: float = 60.0,
) -> NavInputs:
    """The vehicle's own sensors on :func:`survey_path`: depth at 10 Hz (σ 3 cm), roll and
    pitch at 20 Hz (σ 0.25°), DVL at 5 Hz (3 mm/s noise, no lock for ``outage_s`` in every
    ``outage_every_s``) and an INS solution at 10 Hz (the path with a heading drifting
    10°/h and the DVL's noise integrated). Deterministic for a seed."""
    from uwfuse.geometry import matrix_to_rpy_batch
    from uwfuse.io.nav_inputs import (
        AttitudeSamples,
        DepthSamples,
        DvlSamples,
        InsSamples,
        NavInputs,
    )

    rng = np.random.default_rng(seed + 1000)
    t, R, p, v_body = survey_path(n_camera, camera_fps, speed_m_s)
    rpy = matrix_to_rpy_batch(R)

    def at(hz: float) -> tuple[np.ndarray, np.ndarray]:
        ts = np.arange(0.0, t[-1], 1.0 / hz)
        return ts, np.round(ts * 1e9).astype(np.int64)

    def interp(ts: np.ndarray, x: np.ndarray) -> np.ndarray:
        return np.column_stack([np.interp(ts, t, x[:, i]) for i in range(x.shape[1])])

    td, td_ns = at(10.0)
    depth = DepthSamples(td_ns, np.interp(td, t, p[:, 2]) + rng.normal(0, 0.03, len(td)))
    ta, ta_ns = at(20.0)
    ra = interp(ta, rpy[:, :2]) + rng.normal(0, np.radians(0.25), (len(ta), 2))
    attitude = AttitudeSamples(ta_ns, ra[:, 0], ra[:, 1])
    tv, tv_ns = at(5.0)
    lock = (tv % outage_every_s) < outage_every_s - outage_s
    v = interp(tv, v_body) + rng.normal(0, 0.003, (len(tv), 3))
    dvl = DvlSamples(tv_ns, np.where(lock[:, None], v, np.nan), lock)
    ti, ti_ns = at(10.0)
    ins_rpy = interp(ti, np.unwrap(rpy, axis=0))
    ins_rpy[:, 2] += np.radians(10.0 / 3600.0) * ti  # the gyro's heading drift
    walk = np.cumsum(rng.normal(0, 0.003 * 0.1, (len(ti), 3)), axis=0)
    ins = InsSamples(ti_ns, interp(ti, p) + walk, ins_rpy)
    return NavInputs(depth, attitude, dvl, ins)


def write_fig8_sample(out_dir: str) -> None:
    """Write the Fig. 8 mission's estimate CSVs (30 pairs, 0.5 s apart, 0.1 m forward each;
    camera out at frames 6–10 and 16–20, sonar failed at 11–15 and 21–25) into ``out_dir``."""
    from pathlib import Path

    from uwfuse.io.estimates import write_camera_estimates, write_sonar_estimates

    son_in, cam_in = fig8_inliers(30, good=300)
    sonar, camera = constant_motion(son_in, cam_in, dt=0.5, sonar_failed=son_in == 0)
    write_sonar_estimates(Path(out_dir) / "sonar_estimates.csv", sonar)
    write_camera_estimates(Path(out_dir) / "camera_estimates.csv", camera)


if __name__ == "__main__":  # python -m uwfuse.fuse.synthetic fig8 OUT_DIR
    import sys

    if len(sys.argv) != 3 or sys.argv[1] != "fig8":
        sys.exit("usage: python -m uwfuse.fuse.synthetic fig8 OUT_DIR")
    write_fig8_sample(sys.argv[2])
