"""Factors of the vehicle's own navigation sensors, GTSAM's own: absolute depth and absolute
roll/pitch, each sample on the graph node nearest to it in time.

- depth: ``gtsam.GPSFactor`` (``GPSFactorArm`` with a sensor lever arm), a world-position
  prior on the node, with σ = the sample's (or ``[fuse.depth] sigma_m``) on z and
  √``unobserved_var`` on x and y, whose measured x, y are the node's initial position (so
  they pull on nothing). GTSAM 4.3 has no one-axis position prior; this is the usual way to
  leave x and y free.
- roll/pitch: ``gtsam.AttitudeFactorPose3(key, nRef, model, bMeasured)``, zero where
  ``R_world_body · bMeasured = nRef``: ``nRef`` = world down (0, 0, 1) NED and ``bMeasured``
  the gravity direction in the body the sample's roll and pitch give
  (:meth:`~uwfuse.io.nav_inputs.AttitudeSamples.gravity_body`), so it holds roll and pitch
  and not yaw; isotropic σ = ``[fuse.attitude] sigma_deg`` on its 2-D error.

Nearest node, not interpolation: a sample enters once, on the node within ``max_dt_s`` of it
(none: left out); between a sample and its node (≤ half a camera interval) the vehicle moves
a few mm in depth and a few hundredths of a degree in attitude, below the sensors' σ. Several
samples on one node are each a factor (independent noise).
"""

from __future__ import annotations

import numpy as np

from uwfuse.fuse.config import FuseConfig
from uwfuse.io.nav_inputs import NavInputs


def nearest_nodes(node_t: np.ndarray, t: np.ndarray, max_dt_s: float) -> np.ndarray:
    """(M,) index of the node (times ``node_t`` s, increasing) nearest each time ``t`` (s),
    −1 where the nearest is further than ``max_dt_s``."""
    node_t = np.asarray(node_t, float)
    if len(node_t) == 0:
        return np.full(len(t), -1)
    j = np.clip(np.searchsorted(node_t, t), 1, max(len(node_t) - 1, 1))
    if len(node_t) == 1:
        k = np.zeros(len(t), dtype=int)
    else:
        k = np.where(np.abs(t - node_t[j - 1]) <= np.abs(node_t[j] - t), j - 1, j)
    return np.where(np.abs(node_t[k] - t) <= max_dt_s, k, -1)


def add_nav_factors(
    graph, key, node_t: np.ndarray, p_init: np.ndarray, nav: NavInputs | None,
    cfg: FuseConfig, sensors: tuple[str, ...],
) -> dict[str, int]:  # fmt: skip
    """Add the depth and attitude factors of ``nav`` for the ``sensors`` chosen to ``graph``
    (nodes ``key(k)`` at ``node_t`` s, initial positions ``p_init`` (N, 3)); returns the
    counts of factors added (``depth_factors``, ``attitude_factors``)."""
    import gtsam

    counts: dict[str, int] = {}
    if nav is None:
        return counts
    free = float(np.sqrt(cfg.noise.unobserved_var))
    d = nav.depth
    if "depth" in sensors and d is not None and len(d):
        dc = cfg.depth
        k = nearest_nodes(node_t, d.t_ns * 1e-9, dc.max_dt_s)
        sig = d.sigma_m if d.sigma_m is not None else np.full(len(d), dc.sigma_m)
        arm = np.asarray(dc.lever_arm_m, float)
        models: dict[float, object] = {}
        for i in np.nonzero(k >= 0)[0]:
            s = float(sig[i])
            nm = models.get(s)
            if nm is None:
                nm = models[s] = gtsam.noiseModel.Diagonal.Sigmas(np.array([free, free, s]))
            node = int(k[i])
            z = np.array([p_init[node, 0], p_init[node, 1], float(d.depth_m[i])])
            if arm.any():
                graph.add(gtsam.GPSFactorArm(key(node), z, arm, nm))
            else:
                graph.add(gtsam.GPSFactor(key(node), z, nm))
        counts["depth_factors"] = int((k >= 0).sum())
    a = nav.attitude
    if "attitude" in sensors and a is not None and len(a):
        ac = cfg.attitude
        k = nearest_nodes(node_t, a.t_ns * 1e-9, ac.max_dt_s)
        nm = gtsam.noiseModel.Isotropic.Sigma(2, float(np.radians(ac.sigma_deg)))
        down = gtsam.Unit3(np.array([0.0, 0.0, 1.0]))
        g_b = a.gravity_body()
        for i in np.nonzero(k >= 0)[0]:
            graph.add(gtsam.AttitudeFactorPose3(key(int(k[i])), down, nm, gtsam.Unit3(g_b[i])))
        counts["attitude_factors"] = int((k >= 0).sum())
    return counts
