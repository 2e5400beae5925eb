"""A short dive's estimate tables made from the simulator's ground-truth path (no images), and
the navigation sensors' samples of the same path: fusion tests of depth and attitude that run
in seconds."""

from __future__ import annotations

import numpy as np

from uwfuse.geometry import matrix_to_rpy_batch, rpy_to_matrix_batch
from uwfuse.io.estimates import CameraEstimates, SonarEstimates
from uwfuse.io.nav_inputs import NavInputs
from uwfuse.sim.config import SimConfig
from uwfuse.sim.navsensors import nav_samples
from uwfuse.sim.scenarios import outage_windows
from uwfuse.sim.vehicle import VehiclePath

#: σ of the simulator's depth sensor, m: noise_fs of its full scale (0.03 m)
DEPTH_SD = SimConfig().depth.noise_fs * SimConfig().depth.full_scale_m
#: the sonar's steps read short by this much (the issue: 3–10 %), and its scatter
SONAR_SCALE, SONAR_SCALE_SD = 0.95, 0.02


def path_dive(cfg: SimConfig, fps: float = 30.0, sonar_period_s: float = 0.18):
    """(sonar, camera, nav, t (N,) s, positions (N, 3), rpy (N, 3)) of the dive of ``cfg``:
    camera pairs between frames at ``fps`` (rotation noise 3e-4 rad, direction noise 0.01,
    300 inliers), sonar pairs every ``sonar_period_s`` on the frame clock (x, y scaled by
    :data:`SONAR_SCALE`, yaw noise 2 mrad, 300 inliers), and the simulator's depth and AHRS
    samples. Seeded by ``cfg.seed``."""
    path = VehiclePath(cfg)
    rng = np.random.default_rng([cfg.seed, 99])
    n = int(cfg.duration_s * fps)
    t_rel = np.arange(n) / fps
    pos, rpy = path.pose(t_rel)
    R = rpy_to_matrix_batch(rpy)
    t = cfg.start_time_s + t_rel

    def rel(i0: np.ndarray, i1: np.ndarray):
        Rr = np.swapaxes(R[i0], 1, 2) @ R[i1]
        tr = np.einsum("nji,nj->ni", R[i0], pos[i1] - pos[i0])
        return Rr, tr

    i0 = np.arange(n - 1)
    Rr, tr = rel(i0, i0 + 1)
    drpy = matrix_to_rpy_batch(Rr) + rng.normal(0, 3e-4, (n - 1, 3))
    u = tr / np.linalg.norm(tr, axis=1)[:, None] + rng.normal(0, 0.01, (n - 1, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    camera = CameraEstimates(t[:-1].copy(), t[1:].copy(), u, drpy, np.full(n - 1, 300))

    step = max(int(round(sonar_period_s * fps)), 1)
    j = np.arange(0, n, step)
    Rs, ts = rel(j[:-1], j[1:])
    m = len(j) - 1
    dyaw = matrix_to_rpy_batch(Rs)[:, 2] + rng.normal(0, 2e-3, m)
    scale = SONAR_SCALE + SONAR_SCALE_SD * rng.standard_normal((m, 1))
    sonar = SonarEstimates(t[j[:-1]], t[j[1:]], ts[:, :2] * scale, dyaw, np.full(m, 300))
    nav: NavInputs = nav_samples(cfg, path, windows=outage_windows(cfg))
    return sonar, camera, nav, t, pos, rpy
