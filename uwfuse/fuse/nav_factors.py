"""Factors of the vehicle's own navigation sensors, GTSAM's own: absolute depth and absolute
roll/pitch on the graph's nodes.

- depth: ``gtsam.GPSFactor`` (``GPSFactorArm`` with a sensor lever arm), a world-position
  prior on the node, with σ = the samples' (or ``[fuse.depth] sigma_m``) on z and
  √``unobserved_var`` on x and y, whose measured x, y are the node's initial position (so
  they pull on nothing). GTSAM 4.3 has no one-axis position prior; this is the usual way to
  leave x and y free.
- roll/pitch: ``gtsam.AttitudeFactorPose3(key, nRef, model, bMeasured)``, zero where
  ``R_world_body · bMeasured = nRef``: ``nRef`` = world down (0, 0, 1) NED and ``bMeasured``
  the gravity direction in the body the roll and pitch give
  (:meth:`~uwfuse.io.nav_inputs.AttitudeSamples.gravity_body`), so it holds roll and pitch
  and not yaw; isotropic σ = ``[fuse.attitude] sigma_deg`` on its 2-D error.

One factor per node, the samples linearly interpolated to its time, where two samples at
most ``max_gap_s`` apart bracket it (before the first and after the last sample, that sample
within ``max_gap_s``; a node in a gap gets none), σ the larger of the two samples'. Every
node needs its own: the sonar's factor does not observe z, roll or pitch, so a node without
one would leave them free. With the camera in the graph, which ties consecutive nodes' z,
roll and pitch together, a sample interpolated onto several nodes would count several times:
where the nodes outnumber the samples (a 10 Hz depth sensor, 30 Hz camera nodes), each
factor's variance is then multiplied by nodes / samples over the span, so the samples'
information enters once in total. Without the camera the nodes' z, roll and pitch are
independent and each factor is that node's own measurement (no factor). Where the samples
outnumber the nodes, the two around a node are used and the rest left out (conservative).
"""

from __future__ import annotations

import numpy as np

from uwfuse.fuse.config import FuseConfig
from uwfuse.io.nav_inputs import AttitudeSamples, NavInputs


def interpolation(
    node_t: np.ndarray, t: np.ndarray, max_gap_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Where samples at times ``t`` (s, increasing) interpolate nodes at ``node_t`` (s):
    (node indices (M,), earlier sample of each (M,), weight of the later one (M,), the
    variance factor max(1, nodes / samples over the nodes' span))."""
    node_t = np.asarray(node_t, float)
    t = np.asarray(t, float)
    none = np.zeros(0, dtype=int)
    if len(t) < 2 or len(node_t) == 0:
        return none, none, np.zeros(0), 1.0
    i0 = np.clip(np.searchsorted(t, node_t, side="right") - 1, 0, len(t) - 2)
    gap = t[i0 + 1] - t[i0]
    # before the first or after the last sample: that sample held, within max_gap_s of it
    ok = (node_t >= t[0] - max_gap_s) & (node_t <= t[-1] + max_gap_s) & (gap <= max_gap_s)
    nodes = np.nonzero(ok)[0]
    if len(nodes) == 0:
        return none, none, np.zeros(0), 1.0
    i0 = i0[nodes]
    w = np.clip((node_t[nodes] - t[i0]) / gap[nodes], 0.0, 1.0)
    lo, hi = node_t[nodes[0]], node_t[nodes[-1]]
    n_samples = max(int(((t >= lo) & (t <= hi)).sum()), 1)
    return nodes, i0, w, max(1.0, len(nodes) / n_samples)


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
    coupled = "camera" in sensors  # consecutive nodes' z, roll, pitch tied (module doc)
    d = nav.depth
    if "depth" in sensors and d is not None and len(d):
        dc = cfg.depth
        nodes, i0, w, inflate = interpolation(node_t, d.t_ns * 1e-9, dc.max_gap_s)
        depth = (1 - w) * d.depth_m[i0] + w * d.depth_m[i0 + 1]
        sig = d.sigma_m if d.sigma_m is not None else np.full(len(d), dc.sigma_m)
        sig = np.maximum(sig[i0], sig[i0 + 1]) * np.sqrt(inflate if coupled else 1.0)
        arm = np.asarray(dc.lever_arm_m, float)
        models: dict[float, gtsam.noiseModel.Diagonal] = {}
        for node, z, s in zip(nodes.tolist(), depth.tolist(), sig.tolist(), strict=True):
            nm = models.get(s)
            if nm is None:
                nm = models[s] = gtsam.noiseModel.Diagonal.Sigmas(np.array([free, free, s]))
            meas = np.array([p_init[node, 0], p_init[node, 1], z])
            if arm.any():
                graph.add(gtsam.GPSFactorArm(key(node), meas, arm, nm))
            else:
                graph.add(gtsam.GPSFactor(key(node), meas, nm))
        counts["depth_factors"] = len(nodes)
    a = nav.attitude
    if "attitude" in sensors and a is not None and len(a):
        ac = cfg.attitude
        nodes, i0, w, inflate = interpolation(node_t, a.t_ns * 1e-9, ac.max_gap_s)
        sigma = float(np.radians(ac.sigma_deg)) * np.sqrt(inflate if coupled else 1.0)
        nm = gtsam.noiseModel.Isotropic.Sigma(2, sigma)
        roll = (1 - w) * a.roll_rad[i0] + w * a.roll_rad[i0 + 1]
        pitch = (1 - w) * a.pitch_rad[i0] + w * a.pitch_rad[i0 + 1]
        g_b = AttitudeSamples(nodes, roll, pitch).gravity_body()
        down = gtsam.Unit3(np.array([0.0, 0.0, 1.0]))
        for j, node in enumerate(nodes.tolist()):
            graph.add(gtsam.AttitudeFactorPose3(key(node), down, nm, gtsam.Unit3(g_b[j])))
        counts["attitude_factors"] = len(nodes)
    return counts
