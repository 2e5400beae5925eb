"""``uwfuse fuse``: the paper's factor-graph fusion of sonar and camera estimates.

Stages (each a plain function): :mod:`~uwfuse.fuse.timing` (Eq. 6–7) and
:mod:`~uwfuse.fuse.noise` (Eq. 11–14) feed :mod:`~uwfuse.fuse.measurements`; then
:mod:`~uwfuse.fuse.graph` (Fig. 3, Levenberg–Marquardt) and :mod:`~uwfuse.fuse.covariance`
(marginals of every node).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING

import numpy as np

from uwfuse.errors import InputError, RunError
from uwfuse.fuse.config import FuseConfig, motion_sensors, sensor_order
from uwfuse.io.estimates import CameraEstimates, SonarEstimates

if TYPE_CHECKING:
    from uwfuse.io.nav_inputs import NavInputs
    from uwfuse.io.trajectory import Trajectory


@dataclass(frozen=True)
class FuseResult:
    """A fused (or single-sensor) trajectory and what it took to get it."""

    trajectory: Trajectory
    sensors: tuple[str, ...]
    nodes: int
    factors: int
    iterations: int
    initial_error: float
    final_error: float
    seconds: dict[str, float] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)

    def summary(self) -> dict:
        """Plain dict for logs and manifest.json."""
        return {
            "sensors": list(self.sensors),
            "nodes": self.nodes,
            "factors": self.factors,
            "iterations": self.iterations,
            "initial_error": self.initial_error,
            "final_error": self.final_error,
            "seconds": {k: round(v, 4) for k, v in self.seconds.items()},
            "counts": dict(self.counts),
        }


def fuse_estimates(
    sonar: SonarEstimates,
    camera: CameraEstimates,
    config: FuseConfig | None = None,
    sensors: tuple[str, ...] | None = None,
    nav: NavInputs | None = None,
) -> FuseResult:
    """Fuse the estimate tables into a trajectory with per-node marginal covariances.

    ``sensors`` overrides ``config.sensors`` (("sonar",) / ("camera",) give the paper's
    single-sensor baselines). "depth" / "attitude" among them add ``nav``'s samples as
    absolute factors where ``nav`` has them (:mod:`uwfuse.fuse.nav_factors`); the result's
    ``sensors`` are those that had measurements. The first node takes the prior's pose;
    times are the camera frames' (their stamps, int ns, in ``trajectory.t_ns``).
    """
    from uwfuse.fuse.covariance import marginal_covariances, run_with_stack
    from uwfuse.fuse.graph import build_graph, extract_poses, key, optimize
    from uwfuse.fuse.measurements import compute_measurements
    from uwfuse.geometry import matrix_to_rpy_batch
    from uwfuse.io.trajectory import Trajectory

    cfg = config or FuseConfig()
    use = sensor_order(sensors or cfg.sensors)
    have = nav.sensors() if nav is not None else ()
    use = tuple(s for s in use if s in motion_sensors(use) or s in have)
    if not motion_sensors(use):
        raise InputError("no sensors selected (choose sonar and/or camera)")
    timings: dict[str, float] = {}
    t = time.perf_counter()
    scale_velocity = None
    if "dvl" in use:  # the best robust velocity: the DVL's in lock (Eq. 8), its scale outside
        from uwfuse.fuse.nav_factors import dvl_displacement_xy, sonar_scaled_outside_lock

        if cfg.dvl.scale_sonar:
            sonar = sonar_scaled_outside_lock(sonar, nav, cfg)
        scale_velocity = partial(dvl_displacement_xy, nav=nav, cfg=cfg)
    off_attitude = None
    checked = "attitude" in use and "camera" in use and cfg.attitude.check_camera
    if checked and nav is not None and nav.attitude is not None:
        from uwfuse.fuse.attitude_check import check_camera_attitude

        off_attitude = check_camera_attitude(camera, nav.attitude, cfg).set_aside
    meas = compute_measurements(
        sonar,
        camera,
        cfg,
        in_graph=motion_sensors(use),
        scale_velocity=scale_velocity,
        camera_off_attitude=off_attitude,
    )
    n = len(meas.t)
    if n == 0:
        raise InputError("no frame pairs in the estimates: nothing to fuse")
    timings["measurements"] = time.perf_counter() - t

    def solve():
        t1 = time.perf_counter()
        built = build_graph(meas, cfg, use, nav)
        timings["build"] = time.perf_counter() - t1
        values, info = optimize(built, cfg)
        timings["optimize"] = info.seconds
        t2 = time.perf_counter()
        cov = marginal_covariances(
            built.graph,
            values,
            built.ordering,
            [key(k) for k in range(n)],
            method=cfg.optimizer.marginals,
        )
        timings["marginals"] = time.perf_counter() - t2
        R, p = extract_poses(values, n)
        return built, info, R, p, cov

    try:
        built, info, R, p, cov = run_with_stack(solve, cfg.optimizer.stack_mib)
    except RuntimeError as e:  # GTSAM's errors arrive as RuntimeError
        raise RunError(f"GTSAM failed: {e}") from e
    if not np.isfinite(cov).all():
        bad = int(np.nonzero(~np.isfinite(cov).all(axis=(1, 2)))[0][0])
        raise RunError(f"marginal covariance not finite at node {bad} (t={meas.t[bad]:.9f})")
    traj = Trajectory(meas.t.copy(), p, matrix_to_rpy_batch(R), cov, meas.t_ns)
    thr = cfg.noise.inlier_threshold
    counts = {
        "camera_intervals": int(n - 1),
        "camera_missing": int((~meas.camera_present).sum()),
        "camera_below_threshold": int((meas.camera_inliers < thr).sum()),
        "sonar_uncovered": int((meas.sonar_coverage < 1.0 - 1e-9).sum()),
        "sonar_below_threshold": int((meas.sonar_inliers_eff < thr - 1e-9).sum()),
        "sonar_pairs_set_aside": meas.sonar_set_aside,
        "camera_pairs_off_attitude": int(meas.camera_off_attitude.sum()),
        **built.nav_counts,
    }
    timings["total"] = sum(timings.values())
    return FuseResult(
        trajectory=traj,
        sensors=use,
        nodes=n,
        factors=built.n_factors,
        iterations=info.iterations,
        initial_error=info.initial_error,
        final_error=info.final_error,
        seconds=timings,
        counts=counts,
    )
