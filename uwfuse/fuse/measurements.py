"""Per-camera-interval factor measurements and noise (paper Sec. V, Eq. 6–14).

Plain numpy in, plain numpy out: :func:`compute_measurements` turns the two estimate tables into
one row per camera interval (node k → k+1) with the sonar and camera relative motions and their
variances, ready to become ``BetweenFactorPose3`` factors.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

import uwfuse.fuse.noise as noise
from uwfuse.fuse.config import FuseConfig, NoiseConfig
from uwfuse.fuse.keyframes import SonarSpans, keyframe_chain, sonar_spans
from uwfuse.fuse.timing import camera_index, forward_fill, node_times_ns, sonar_per_interval
from uwfuse.io.estimates import CameraEstimates, SonarEstimates
from uwfuse.io.stamps import ns_to_seconds, seconds_to_ns_array


@dataclass(frozen=True)
class Measurements:
    """Everything the graph needs, per node and per camera interval.

    Nodes: ``t`` (N,) s and ``t_ns`` (N,) int64 ns, the camera frames' stamps. Intervals
    k = 0..N-2, each in the body frame at ``t[k]``:
    ``sonar_delta`` (K, 3) [dx m, dy m, dyaw rad] (Eq. 7); ``sonar_var_t`` (K,) m²,
    ``sonar_var_r`` (K,) rad² (Table I); ``camera_rpy`` (K, 3) rad; ``camera_t`` (K, 3) m
    (Eq. 8–10: scale · unit direction, plus the lens's swing ``(I − R)·p`` in a turn);
    ``camera_var_t`` (K,) m² (Eq. 12–14) along the camera's direction, ``camera_var_across``
    (K,) m² across it (equal where isotropic, :func:`~uwfuse.fuse.noise.camera_across_var`),
    ``camera_var_vertical`` (K,) m² on its vertical across axis where the direction's
    elevation bias is modelled (:func:`~uwfuse.fuse.noise.camera_vertical_var`; else None);
    ``camera_var_r`` (K,) rad², or (K, 3) per body axis with a shared rate bias
    (:func:`camera_rotation_var`); ``camera_inliers`` (K,)
    (0 where the camera pair is missing); ``sonar_inliers_eff`` (K,) time-weighted effective
    sonar inliers; ``sonar_coverage`` (K,) share of the interval inside a sonar pair;
    ``camera_present`` (K,) bool; ``camera_scale_known`` (K,) bool: a robust sonar velocity
    gave the camera its scale (where not, the camera factor carries rotation only: its
    translation variance is ``unobserved_var``); ``sonar_set_aside``: weak sonar pairs whose
    translation was held under a robust camera (:func:`weak_sonar_pairs`); ``sonar_spans``:
    with keyframe sonar pairs, their factors (:mod:`uwfuse.fuse.keyframes`), which replace the
    per-interval sonar factors of the intervals they span (None: no keyframe pairs);
    ``camera_off_attitude`` (K,) bool: robust camera pairs whose tilt the AHRS contradicts
    (:mod:`uwfuse.fuse.attitude_check`), their roll, pitch and vertical direction set aside.
    """

    t: np.ndarray
    sonar_delta: np.ndarray
    sonar_var_t: np.ndarray
    sonar_var_r: np.ndarray
    camera_rpy: np.ndarray
    camera_t: np.ndarray
    camera_var_t: np.ndarray
    camera_var_r: np.ndarray
    camera_inliers: np.ndarray
    sonar_inliers_eff: np.ndarray
    sonar_coverage: np.ndarray
    camera_present: np.ndarray
    camera_scale_known: np.ndarray
    sonar_set_aside: int = 0
    camera_var_across: np.ndarray | None = None
    sonar_spans: SonarSpans | None = None
    camera_var_vertical: np.ndarray | None = None
    camera_off_attitude: np.ndarray = None  # type: ignore[assignment]  # filled in __post_init__
    t_ns: np.ndarray = None  # type: ignore[assignment]  # filled in __post_init__

    def __post_init__(self) -> None:
        if self.t_ns is None:
            object.__setattr__(self, "t_ns", seconds_to_ns_array(self.t))
        if self.camera_off_attitude is None:
            k = max(len(self.t) - 1, 0)
            object.__setattr__(self, "camera_off_attitude", np.zeros(k, dtype=bool))


def _rotvec_from_rpy(rpy: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    from uwfuse.geometry import rpy_to_matrix_batch

    return Rotation.from_matrix(rpy_to_matrix_batch(rpy)).as_rotvec()


def _rpy_from_rotvec(rv: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    from uwfuse.geometry import matrix_to_rpy_batch

    return matrix_to_rpy_batch(Rotation.from_rotvec(rv).as_matrix())


def camera_scale(
    u: np.ndarray,
    robust_dxy: np.ndarray,
    dt: np.ndarray,
    guard: float,
    heave_xy: np.ndarray | None = None,
    offset_z: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Camera translation magnitude per interval (Eq. 8–10), m.

    Least-squares scale ``s = (u_xy · d_xy) / (u_xy · u_xy)`` of the unit direction against the
    robust sonar displacement ``d_xy`` over the interval: equal to Eq. 8's first two cases, and
    the intended average in its third (whose printed denominators are swapped). Where
    ``|u_xy| < guard`` (heave-only motion: nothing to divide by) the last valid speed (m/s) is
    held; before any, the scale is 0. Before the first robust sonar estimate ``d_xy`` is 0 and
    so is the camera translation (the paper's rule). Returns (scale m, valid) where ``valid``
    marks the intervals whose scale came from a direction (not a 0 for want of one).

    ``heave_xy`` (K, 2): the sonar's apparent dx, dy per metre of body heave (the sonar read
    ``d_xy = s·u_xy + heave_xy·(s·u_z + offset_z)``, which is solved for s); ``offset_z``
    (K,) m: heave besides s·u_z (the lens's swing). None: the paper's Eq. 8.
    """
    u_xy = u[:, :2]
    n2 = np.einsum("ij,ij->i", u_xy, u_xy)
    ok = np.isfinite(n2) & (np.sqrt(np.where(np.isfinite(n2), n2, 0.0)) >= guard)
    s = np.zeros(len(u))
    num_xy, den = robust_dxy, n2
    if heave_xy is not None:
        oz = np.zeros(len(u)) if offset_z is None else offset_z
        den_h = n2 + np.einsum("ij,ij->i", u_xy, heave_xy) * u[:, 2]
        # a direction steep enough for the heave term to halve the denominator is not
        # trusted with it (the scale would run away): the paper's Eq. 8 there
        use = np.isfinite(den_h) & (den_h >= 0.5 * n2)
        num_xy = np.where(use[:, None], robust_dxy - heave_xy * oz[:, None], robust_dxy)
        den = np.where(use, den_h, n2)
    with np.errstate(invalid="ignore", divide="ignore"):
        s_ok = np.einsum("ij,ij->i", u_xy, num_xy) / den
    s[ok] = s_ok[ok]
    speed = np.where(ok, s / dt, 0.0)
    last = forward_fill(ok)
    held = ~ok & (last >= 0) & np.isfinite(n2)
    s[held] = speed[last[held]] * dt[held]
    return s, ok | held


def lever_arm_swing(rpy: np.ndarray, lever_arm_m) -> np.ndarray:
    """(K, 3) m: ``(I − R_k)·p``, how far the lens at ``p`` (body frame, m) moves about the body
    origin when the body turns by ``R_k`` (from ``rpy`` (K, 3) rad); zeros for no lever arm."""
    from uwfuse.geometry import rpy_to_matrix_batch

    if lever_arm_m is None or not np.any(lever_arm_m):
        return np.zeros((len(rpy), 3))
    p = np.asarray(lever_arm_m, dtype=float)
    return p - rpy_to_matrix_batch(rpy) @ p


def latest_robust_pair(sonar: SonarEstimates, threshold: int) -> np.ndarray:
    """(M,) int: for each sonar pair, the index of the latest pair up to it with a finite
    motion and at least ``threshold`` inliers (Eq. 8's robust rule); -1 before the first."""
    finite = np.isfinite(sonar.dxy_m).all(axis=1) & np.isfinite(sonar.dyaw_rad)
    return forward_fill(finite & (sonar.inliers >= threshold))


def weak_sonar_pairs(
    sonar: SonarEstimates, t_ns: np.ndarray, camera_inliers: np.ndarray, min_inliers: int,
    threshold: int,
) -> np.ndarray:  # fmt: skip
    """(M,) bool: sonar pairs with a motion but fewer than ``min_inliers`` inliers whose whole
    interval [t0, t1] lies in camera intervals (node stamps ``t_ns``, int ns) whose camera inliers
    (K,) (0 where the camera has no motion) average at least ``threshold`` (robust), and
    after a robust sonar pair (≥ ``threshold`` inliers): a weak pair is only set aside for a
    robust velocity that exists to hold; before the first one it is used as measured (the
    paper's rule), since the camera has no scale then either."""
    k = len(camera_inliers)
    finite = np.isfinite(sonar.dxy_m).all(axis=1) & np.isfinite(sonar.dyaw_rad)
    robust_before = latest_robust_pair(sonar, threshold) >= 0
    weak = finite & (sonar.inliers < min_inliers) & robust_before
    if k == 0 or not weak.any():
        return np.zeros(len(sonar), dtype=bool)
    lo = np.searchsorted(t_ns, sonar.t0_ns, side="right") - 1  # interval holding t0
    hi = np.searchsorted(t_ns, sonar.t1_ns, side="left") - 1  # interval holding t1
    inside = (lo >= 0) & (hi < k) & (hi >= lo)
    cum = np.concatenate([[0.0], np.cumsum(camera_inliers)])
    a, b = np.clip(lo, 0, k - 1), np.clip(hi, 0, k - 1)
    mean = (cum[b + 1] - cum[a]) / (b - a + 1)
    return weak & inside & (mean >= threshold)


def _translation_held(sonar: SonarEstimates, rows: np.ndarray, threshold: int) -> SonarEstimates:
    """``sonar`` with ``rows`` (weak pairs after a robust one) moving at the latest robust
    pair's translation velocity (and its heave columns), their own yaw kept, and 0 inliers
    (the largest variance): a weak pair's steps are off by tens of percent, but its yaw rate
    is still the turn's, where a robust rate from before the turn would hold the heading
    straight."""
    dt = sonar.t1 - sonar.t0
    r = latest_robust_pair(sonar, threshold)[rows]
    dxy, inl = sonar.dxy_m.copy(), sonar.inliers.copy()
    dxy[rows] = sonar.dxy_m[r] * (dt[rows] / dt[r])[:, None]
    inl[rows] = 0
    heave = None
    if sonar.heave is not None:
        heave = sonar.heave.copy()
        heave[rows, :2] = sonar.heave[r, :2]  # x, y's heave with the held translation
    return replace(sonar, dxy_m=dxy, inliers=inl, heave=heave)


def camera_rotation_var(n_cam: np.ndarray, t: np.ndarray, cfg: NoiseConfig) -> np.ndarray:
    """Camera rotation variance per interval, rad² (Table I at its inliers): (K,), or (K, 3)
    on the body's x, y, z with the shared rate bias added
    (:func:`~uwfuse.fuse.noise.rate_bias_var`)."""
    var = noise.camera_rot_var(n_cam, cfg)
    if not any(b > 0 for b in cfg.camera_rot_bias_deg_per_s):
        return var
    bias = noise.rate_bias_var(t, cfg.camera_rot_bias_deg_per_s, cfg.camera_bias_time_s)
    return var[:, None] + bias


def compute_measurements(
    sonar: SonarEstimates,
    camera: CameraEstimates,
    cfg: FuseConfig,
    in_graph: tuple[str, ...] = (),
    scale_velocity: Callable[[np.ndarray], np.ndarray | None] | None = None,
    camera_off_attitude: np.ndarray | None = None,
) -> Measurements:
    """Both sensors' relative motions and variances per camera interval (Eq. 6–14).

    Nodes are the camera frames; with no camera estimates at all, the sonar frames. Camera
    pairs that are missing (a gap in the camera stream) or failed (no motion) move with
    the latest robust camera estimate (rotation rate and direction, ≥ threshold inliers) at the
    maximal camera variance; before any robust one they rotate by nothing and their direction is
    unknown (translation 0). Estimates with motion but few inliers are used as measured, with
    the variance their inlier count gives (Table I), except weak sonar pairs under a robust
    camera (below).

    ``in_graph``: the sensors whose factors the graph gets (() = neither rule below). With the
    camera (not in a sonar-only run), and with ``cfg.sonar_heave_correction`` and sonar heave
    columns, the sonar's reading of the body's heave is taken out with the camera's heave,
    s·u_z (plus the lens's swing), in Eq. 8's scale and in the sonar factor. With both, sonar
    pairs below ``cfg.sonar_min_inliers`` where the camera is robust on average move at the
    held robust translation with their own yaw (:func:`weak_sonar_pairs`,
    :func:`_translation_held`).

    ``scale_velocity(t)``: given the node times (N,) s, a robust displacement (K, 2) m per
    interval in the body frame at its start, NaN where there is none (the locked DVL's,
    :func:`~uwfuse.fuse.nav_factors.dvl_displacement_xy`), which sets Eq. 8's scale where
    it has one in place of the sonar's ("the best robust velocity available").

    ``camera_off_attitude`` (N,) bool per camera estimate: pairs the AHRS contradicts
    (:func:`~uwfuse.fuse.attitude_check.check_camera_attitude`), whose roll and pitch take
    Table I's largest variance and whose direction's vertical across-track axis
    ``unobserved_var`` (the depth holds it); their yaw and horizontal direction stay.
    """
    ncfg = cfg.noise
    thr = ncfg.inlier_threshold
    sonar = keyframe_chain(sonar)  # keyframe pairs: the chain of each keyframe's last pair
    if len(camera) == 0 and len(sonar) > 0:
        # no camera at all: nodes at the sonar frames, every camera pair missing
        n = len(sonar)
        camera = CameraEstimates(
            sonar.t0, sonar.t1, np.full((n, 3), np.nan), np.full((n, 3), np.nan),
            np.zeros(n, int), sonar.t0_ns, sonar.t1_ns,
        )  # fmt: skip
    t_ns = node_times_ns(camera)
    t = ns_to_seconds(t_ns)
    k = max(len(t) - 1, 0)
    dt = np.diff(t)

    idx = camera_index(camera, t_ns) if len(t) else np.zeros(0, dtype=np.int64)
    present = idx >= 0
    rpy = np.full((k, 3), np.nan)
    u = np.full((k, 3), np.nan)
    n_cam = np.zeros(k)
    rpy[present] = camera.drpy_rad[idx[present]]
    u[present] = camera.u[idx[present]]
    n_cam[present] = camera.inliers[idx[present]]
    has_motion = np.isfinite(rpy).all(axis=1) & np.isfinite(u).all(axis=1)
    n_cam[~has_motion] = 0.0
    off = np.zeros(k, dtype=bool)
    if camera_off_attitude is not None:
        off[present] = np.asarray(camera_off_attitude, bool)[idx[present]]
        off &= has_motion

    # robust camera hold for intervals without a camera motion
    robust = has_motion & (n_cam >= thr)
    set_aside = 0
    camera_in_graph = "camera" in in_graph
    if camera_in_graph and "sonar" in in_graph and cfg.sonar_min_inliers > 0:
        weak = weak_sonar_pairs(sonar, t_ns, n_cam, cfg.sonar_min_inliers, thr)
        sonar = _translation_held(sonar, weak, thr)
        set_aside = int(weak.sum())
    son = sonar_per_interval(sonar, t, thr)
    last = forward_fill(robust)
    rate = np.zeros((k, 3))
    if robust.any():
        rate[robust] = _rotvec_from_rpy(rpy[robust]) / dt[robust, None]
    fill = ~has_motion
    held = fill & (last >= 0)
    rpy[fill] = 0.0
    if held.any():
        rpy[held] = _rpy_from_rotvec(rate[last[held]] * dt[held, None])
        u[held] = u[last[held]]

    # the lens at p swings by (I − R)·p about the body origin as the body turns by R: body
    # translation = s·u + (I − R)·p with u the lens's direction, so the scale fits the sonar's
    # displacement less that swing
    swing = lever_arm_swing(rpy, cfg.camera_lever_arm_m)
    heave = camera_in_graph and cfg.sonar_heave_correction and sonar.heave is not None
    # only a robust camera pair's own direction is trusted for the heave (a turbid or held
    # one may point anywhere); elsewhere the sonar stands as read
    J_rob = np.where(robust[:, None], son.robust_heave, 0.0) if heave else None
    robust_xy = son.robust_delta[:, :2].copy()
    other = scale_velocity(t) if scale_velocity is not None and k > 0 else None
    known = son.robust_known > 0.0
    if other is not None:  # a better robust velocity: no sonar heave in it
        better = np.isfinite(other).all(axis=1)
        robust_xy[better] = other[better]
        known = known | better
        J_rob = None if J_rob is None else np.where(better[:, None], 0.0, J_rob)
    scale, scale_ok = camera_scale(
        u, robust_xy - swing[:, :2], dt, cfg.scale_guard,
        None if J_rob is None else J_rob[:, :2], swing[:, 2],
    )  # fmt: skip
    cam_t = np.where(np.isfinite(u), u, 0.0) * scale[:, None]
    # Before the first robust sonar velocity the camera translation is 0 (the paper's rule)
    # and, having no scale, says nothing about translation: "relies only on the camera inputs
    # for rotational information" (Sec. V). It gets the unobserved variance, not a confident 0.
    scale_known = scale_ok & known & np.isfinite(u).all(axis=1)
    cam_t[scale_known] += swing[scale_known]
    sonar_delta = son.delta
    dz = np.zeros(k)
    if heave:  # the tilted fan read the body's heave as surge: take the camera's heave out
        dz = np.where(scale_known & robust, cam_t[:, 2], 0.0)
        sonar_delta = son.delta - son.heave * dz[:, None]
    spans = None
    if sonar.keyframe is not None and sonar.keyframe.any():
        spans = sonar_spans(sonar, t, dz, ncfg)

    n_son = son.fraction * thr
    son_var_t = noise.sonar_trans_var(n_son, ncfg)
    son_var_r = noise.sonar_rot_var(n_son, ncfg)
    cam_var_t = np.where(
        scale_known, noise.camera_trans_var(n_cam, son_var_t, ncfg), ncfg.unobserved_var
    )
    # across the direction: the direction's error, for robust pairs with a scale
    # each interval's rotation, rad: only where the turn term weighs it
    turn = (
        np.linalg.norm(_rotvec_from_rpy(rpy), axis=1)
        if ncfg.camera_across_sd_per_rad_m > 0
        else None
    )
    across = np.where(
        scale_known & robust, noise.camera_across_var(cam_t, cam_var_t, ncfg, turn), cam_var_t
    )
    vertical = noise.camera_vertical_var(cam_t, across, t, ncfg)
    if vertical is not None:
        vertical = np.where(scale_known & robust, vertical, across)
    var_r = camera_rotation_var(n_cam, t, ncfg)
    if off.any():  # off the AHRS: its tilt and the direction's vertical not trusted
        var_r = np.repeat(var_r[:, None], 3, axis=1) if var_r.ndim == 1 else var_r.copy()
        var_r[off, :2] = ncfg.camera_rot_var_max
        vertical = np.where(off, ncfg.unobserved_var, across if vertical is None else vertical)
    return Measurements(
        t=t,
        t_ns=t_ns,
        sonar_delta=sonar_delta,
        sonar_var_t=son_var_t,
        sonar_var_r=son_var_r,
        camera_rpy=rpy,
        camera_t=cam_t,
        camera_var_t=cam_var_t,
        camera_var_across=across,
        camera_var_r=var_r,
        camera_inliers=n_cam.astype(np.int64),
        sonar_inliers_eff=n_son,
        sonar_coverage=son.coverage,
        camera_present=present,
        camera_scale_known=scale_known,
        sonar_set_aside=set_aside,
        sonar_spans=spans,
        camera_var_vertical=vertical,
        camera_off_attitude=off,
    )
