"""Factors of the vehicle's own navigation sensors, GTSAM's own: absolute depth and absolute
roll/pitch on the graph's nodes, and the DVL's translation between consecutive nodes.

- depth: ``gtsam.GPSFactor`` (``GPSFactorArm`` with a sensor lever arm), a world-position
  prior on the node, with σ = the samples' (or ``[fuse.depth] sigma_m``) on z and
  √``unobserved_var`` on x and y, whose measured x, y are the node's initial position (so
  they pull on nothing). GTSAM 4.3 has no one-axis position prior; this is the usual way to
  leave x and y free.
- roll/pitch: ``gtsam.AttitudeFactorPose3(key, nRef, model, bMeasured)``, zero where
  ``R_world_body · bMeasured = nRef``: ``nRef`` = world down (0, 0, 1) NED and ``bMeasured``
  the gravity direction in the body the roll and pitch give
  (:meth:`~uwfuse.io.nav_inputs.AttitudeSamples.gravity_body`), so it holds roll and pitch
  and not yaw; isotropic σ = ``[fuse.attitude] sigma_deg`` on its 2-D error, with the AHRS's
  slow bias (``bias_sigma_deg``) added once per correlation time
  (:func:`factors_sharing_a_bias`), not once per sample.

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

- DVL: one ``gtsam.BetweenFactorPose3`` per camera interval [t_k, t_k+1] with locked
  samples around its midpoint (interpolated as above, only locked samples, none across a gap
  over ``[fuse.dvl] max_gap_s``: an outage): translation v_mid · Δt in the body frame at
  t_k (the rotation within one camera interval is neglected), rotation the initial values'
  relative rotation with σ = √``unobserved_var`` (translation only). Per axis σ =
  √(``sigma_mps``² + (``scale_sigma`` · |v|)²) · Δt, its variance times max(1, intervals /
  samples) so each sample's information enters once (a 5 Hz DVL, 30 Hz nodes).
- with ``[fuse.dvl] scale_sonar``, the horizontal steps of the sonar pairs outside the
  DVL's lock are multiplied by the factor the sonar reads short by against the locked DVL
  (:func:`sonar_scale_from_dvl`, one number per dive); inside the lock they stay as
  measured, so no DVL sample enters twice. Through the DVL's outages the sonar (and the
  camera's Eq. 8 scale from it) then carries the DVL's scale.
- the camera's Eq. 8 scale takes the best robust velocity there is: the locked DVL's
  displacement over the interval (:func:`dvl_displacement_xy`) where ``dvl`` is in the
  graph, else the sonar's (the paper's).
- INS increments (``ins``): one ``gtsam.BetweenFactorPose3`` per camera interval with the
  INS solution (``nav.csv``) interpolated at both nodes (none across a gap over
  ``[fuse.ins] max_gap_s``). Its yaw increment is the gyro's, which no other factor holds:
  σ_yaw = b · Δt · √n with b = ``[fuse.ins] yaw_drift_deg_per_h`` and n the intervals within
  τ = ``bias_time_s`` (:func:`factors_sharing_a_bias`, at most all): a rate bias the
  increments share, counted once, so over a span T ≤ τ their summed variance is the drift's
  (b·T)², as for the other shared biases (from a dive of τ on, b·√(Δt τ) as before). Roll and
  pitch come from the AHRS and translation from the DVL, so with ``attitude`` / ``dvl`` in
  the graph those parts have σ √``unobserved_var`` (no information twice); without, roll and
  pitch σ √2 · ``[fuse.attitude] sigma_deg`` and translation σ per axis
  (``[fuse.dvl] sigma_mps`` Δt + ``scale_sigma`` |Δp|) · √(intervals / samples).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from uwfuse.fuse.config import FuseConfig
from uwfuse.fuse.noise import factors_sharing_a_bias
from uwfuse.io.nav_inputs import AttitudeSamples, NavInputs

#: sonar pairs inside the DVL's lock needed to scale the sonar to it
MIN_SCALE_PAIRS = 10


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


def gravity_at(
    att: AttitudeSamples, t_s: np.ndarray, max_gap_s: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """The AHRS's gravity direction in the body at times ``t_s`` (s), roll and pitch
    interpolated as :func:`interpolation` takes them: (indices (M,) of the times it reaches,
    the direction there (M, 3), the variance factor)."""
    idx, i0, w, inflate = interpolation(t_s, att.t_ns * 1e-9, max_gap_s)
    roll = (1 - w) * att.roll_rad[i0] + w * att.roll_rad[i0 + 1]
    pitch = (1 - w) * att.pitch_rad[i0] + w * att.pitch_rad[i0 + 1]
    return idx, AttitudeSamples(idx, roll, pitch).gravity_body(), inflate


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
        nodes, g_b, inflate = gravity_at(a, node_t, ac.max_gap_s)
        sigma = float(np.radians(ac.sigma_deg)) * np.sqrt(inflate if coupled else 1.0)
        if ac.bias_sigma_deg > 0:
            n = factors_sharing_a_bias(node_t[nodes], ac.bias_time_s)
            sigma = float(np.hypot(sigma, np.radians(ac.bias_sigma_deg) * np.sqrt(n)))
        nm = gtsam.noiseModel.Isotropic.Sigma(2, sigma)
        down = gtsam.Unit3(np.array([0.0, 0.0, 1.0]))
        for j, node in enumerate(nodes.tolist()):
            graph.add(gtsam.AttitudeFactorPose3(key(node), down, nm, gtsam.Unit3(g_b[j])))
        counts["attitude_factors"] = len(nodes)
    return counts


@dataclass(frozen=True)
class DvlSteps:
    """The locked DVL integrated over camera intervals: interval indices ``k`` (M,) (node k
    → k + 1), translation ``d_m`` (M, 3) m in the body frame at node k (v_mid · Δt), and its
    σ per axis ``sigma_m`` (M,) m (module doc)."""

    k: np.ndarray
    d_m: np.ndarray
    sigma_m: np.ndarray


def dvl_steps(node_t: np.ndarray, nav: NavInputs | None, cfg: FuseConfig) -> DvlSteps | None:
    """:class:`DvlSteps` between nodes at ``node_t`` s; None without a locked DVL."""
    if nav is None or nav.dvl is None:
        return None
    lk = nav.dvl.locked()
    node_t = np.asarray(node_t, float)
    if len(lk) < 2 or len(node_t) < 2:
        return None
    c = cfg.dvl
    mid = 0.5 * (node_t[:-1] + node_t[1:])
    ks, i0, w, inflate = interpolation(mid, lk.t_ns * 1e-9, c.max_gap_s)
    v = (1 - w)[:, None] * lk.v_mps[i0] + w[:, None] * lk.v_mps[i0 + 1]
    dt = node_t[ks + 1] - node_t[ks]
    speed = np.linalg.norm(v, axis=1)
    sig = np.sqrt(c.sigma_mps**2 + (c.scale_sigma * speed) ** 2) * dt * np.sqrt(inflate)
    return DvlSteps(ks, v * dt[:, None], sig)


def dvl_displacement_xy(
    node_t: np.ndarray, nav: NavInputs | None, cfg: FuseConfig
) -> np.ndarray | None:
    """(K, 2) m: the locked DVL's x, y displacement over each camera interval (body frame at
    its start), NaN where it has no lock: the robust velocity of the camera's Eq. 8 scale;
    None without a DVL."""
    steps = dvl_steps(node_t, nav, cfg)
    if steps is None:
        return None
    out = np.full((max(len(node_t) - 1, 0), 2), np.nan)
    out[steps.k] = steps.d_m[:, :2]
    return out


def add_dvl_factors(
    graph, key, node_t: np.ndarray, R_init: np.ndarray, nav: NavInputs | None,
    cfg: FuseConfig, sensors: tuple[str, ...],
) -> dict[str, int]:  # fmt: skip
    """Add the DVL translation factors (module doc) between nodes ``key(k)`` at ``node_t`` s
    with initial rotations ``R_init`` (N, 3, 3); returns ``{"dvl_factors": count}`` (empty
    without a locked DVL)."""
    import gtsam

    steps = dvl_steps(node_t, nav, cfg) if "dvl" in sensors else None
    if steps is None:
        return {}
    free = float(np.sqrt(cfg.noise.unobserved_var))
    for j, k in enumerate(steps.k.tolist()):
        sig = steps.sigma_m[j]
        nm = gtsam.noiseModel.Diagonal.Sigmas(np.array([free, free, free, sig, sig, sig]))
        R_rel = gtsam.Rot3(R_init[k].T @ R_init[k + 1])
        step = gtsam.Pose3(R_rel, steps.d_m[j])
        graph.add(gtsam.BetweenFactorPose3(key(k), key(k + 1), step, nm))
    return {"dvl_factors": len(steps.k)}


def _sonar_in_lock(sonar, nav: NavInputs, cfg: FuseConfig) -> tuple[np.ndarray, np.ndarray]:
    """Sonar pairs whose midpoint the locked DVL brackets: (their indices, the DVL's x, y
    velocity there (M, 2) m/s)."""
    lk = nav.dvl.locked() if nav.dvl is not None else None
    if lk is None or not len(sonar):
        return np.zeros(0, dtype=int), np.zeros((0, 2))
    mid = 0.5 * (np.asarray(sonar.t0, float) + np.asarray(sonar.t1, float))
    ks, i0, w, _ = interpolation(mid, lk.t_ns * 1e-9, cfg.dvl.max_gap_s)
    v = (1 - w)[:, None] * lk.v_mps[i0, :2] + w[:, None] * lk.v_mps[i0 + 1, :2]
    return ks, v


def sonar_scale_from_dvl(sonar, ks: np.ndarray, v_xy: np.ndarray) -> float | None:
    """The factor the sonar's horizontal steps are short by against the DVL: the median over
    the sonar pairs ``ks`` inside the DVL's lock with motion (≥ 1 cm, inliers > 0) of
    |v_xy| Δt / |Δxy_sonar|, ``v_xy`` (M, 2) m/s the DVL's velocity at each pair's midpoint
    (interpolated as the factors); None with fewer than :data:`MIN_SCALE_PAIRS` such pairs."""
    if not len(ks):
        return None
    t0, t1 = np.asarray(sonar.t0, float), np.asarray(sonar.t1, float)
    d_dvl = np.linalg.norm(v_xy, axis=1) * (t1[ks] - t0[ks])
    d_son = np.linalg.norm(np.asarray(sonar.dxy_m, float)[ks], axis=1)
    ok = np.isfinite(d_son) & (d_son >= 0.01) & (np.asarray(sonar.inliers)[ks] > 0)
    if ok.sum() < MIN_SCALE_PAIRS:
        return None
    return float(np.median(d_dvl[ok] / d_son[ok]))


def sonar_scaled_outside_lock(sonar, nav: NavInputs | None, cfg: FuseConfig):
    """``sonar`` with the horizontal steps of its pairs outside the DVL's lock multiplied by
    :func:`sonar_scale_from_dvl` (those inside stay as measured: there the DVL's own factors
    hold its scale); ``sonar`` itself without a DVL or a scale."""
    if nav is None or nav.dvl is None or not len(sonar):
        return sonar
    inside, v_xy = _sonar_in_lock(sonar, nav, cfg)
    k = sonar_scale_from_dvl(sonar, inside, v_xy)
    if k is None:
        return sonar
    mult = np.full(len(sonar), k)
    mult[inside] = 1.0
    return dataclasses.replace(sonar, dxy_m=np.asarray(sonar.dxy_m) * mult[:, None])


def add_ins_factors(
    graph, key, node_t: np.ndarray, nav: NavInputs | None, cfg: FuseConfig,
    sensors: tuple[str, ...],
) -> dict[str, int]:  # fmt: skip
    """Add the INS increment factors (module doc) between nodes ``key(k)`` at ``node_t`` s;
    returns ``{"ins_factors": count}`` (empty without an INS solution)."""
    import gtsam

    from uwfuse.geometry import rpy_to_matrix_batch

    if nav is None or nav.ins is None or "ins" not in sensors or len(nav.ins) < 2:
        return {}
    node_t = np.asarray(node_t, float)
    ins, c = nav.ins, cfg.ins
    nodes, i0, w, inflate = interpolation(node_t, ins.t_ns * 1e-9, c.max_gap_s)
    # an increment needs the solution at both nodes: a held sample would say "no motion"
    t_ins = ins.t_ns * 1e-9
    inside = (node_t[nodes] >= t_ins[0]) & (node_t[nodes] <= t_ins[-1])
    nodes, i0, w = nodes[inside], i0[inside], w[inside]
    if len(nodes) < 2:
        return {}
    ang = np.unwrap(ins.rpy_rad, axis=0)
    rpy = (1 - w)[:, None] * ang[i0] + w[:, None] * ang[i0 + 1]
    pos = (1 - w)[:, None] * ins.positions_xyz[i0] + w[:, None] * ins.positions_xyz[i0 + 1]
    R = rpy_to_matrix_batch(rpy)
    free = float(np.sqrt(cfg.noise.unobserved_var))
    b = np.radians(c.yaw_drift_deg_per_h) / 3600.0
    rp = free if "attitude" in sensors else float(np.sqrt(2.0) * np.radians(cfg.attitude.sigma_deg))
    # the increments share the gyro's bias: counted once per correlation time
    shared = factors_sharing_a_bias(node_t[nodes][:-1], c.bias_time_s)
    count = 0
    for j in np.nonzero(np.diff(nodes) == 1)[0].tolist():
        k = int(nodes[j])
        dt = node_t[k + 1] - node_t[k]
        dp = R[j].T @ (pos[j + 1] - pos[j])
        if "dvl" in sensors:
            st = free
        else:
            st = (cfg.dvl.sigma_mps * dt + cfg.dvl.scale_sigma * np.linalg.norm(dp)) * np.sqrt(
                inflate
            )
        sy = max(b * dt * np.sqrt(shared), 1e-9)
        nm = gtsam.noiseModel.Diagonal.Sigmas(np.array([rp, rp, sy, st, st, st]))
        pose = gtsam.Pose3(gtsam.Rot3(R[j].T @ R[j + 1]), dp)
        graph.add(gtsam.BetweenFactorPose3(key(k), key(k + 1), pose, nm))
        count += 1
    return {"ins_factors": count}
