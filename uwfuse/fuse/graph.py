"""The factor graph of the paper's Fig. 3/6 in GTSAM, and its Levenberg–Marquardt solve.

One ``Pose3`` node per camera frame (key ``X(k)``), a prior on ``X(0)``, and per camera
interval one sonar and one camera ``BetweenFactorPose3(X(k), X(k+1), T_k_k+1)``. Noise models
are in GTSAM's tangent order [rx, ry, rz, tx, ty, tz] (:mod:`uwfuse.geometry`): diagonal,
except, with ``[fuse.noise] camera_direction_sd_deg`` > 0 (the default, 1°), a robust camera
pair's translation, whose variance along its direction (the sonar's scale, Eq. 13) and
across it (the direction's error) then differ. The sonar factor observes x, y and yaw only:
z, roll and pitch get ``unobserved_var``.

The camera's scale counted once (``[fuse] camera_factor = "direction"``, the default): the
camera translation is the unit direction times the robust sonar velocity (Eq. 8–10), so in a
graph that also holds the sonar factor (Eq. 7) its length is no second measurement. The camera
factor is then still a ``BetweenFactorPose3`` on the measured pose (rotation and scaled
translation), with a full 6×6 covariance (:func:`camera_tangent_covariance`): rotation as
Table I; translation ``unobserved_var`` along the unit direction, turned from the body frame
at t0 into the factor's error frame (node k+1's, by ``R_measᵀ``), and across it the variance
Eq. 13 (or the direction's error) gives. The along-track scale is left to the sonar factor;
the across-track fuses both (Eq. 15 per axis). ``camera_factor = "paper"`` and every
camera-only run keep Eq. 13 on all three axes (the paper's "camera with the sonar's scale").
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from uwfuse.fuse.config import FuseConfig, motion_sensors, sensor_order
from uwfuse.fuse.measurements import Measurements
from uwfuse.fuse.nav_factors import add_dvl_factors, add_ins_factors, add_nav_factors
from uwfuse.fuse.noise import across_basis
from uwfuse.geometry import ROT, TRANS, pose_tangent, rpy_to_matrix_batch

if TYPE_CHECKING:
    import gtsam

    from uwfuse.io.nav_inputs import NavInputs


def key(k: int) -> int:
    """GTSAM key of node k (symbol 'x')."""
    import gtsam

    return gtsam.symbol("x", k)


def sonar_tangent_variances(var_t: float, var_r: float, unobserved: float) -> np.ndarray:
    """Sonar factor variances in tangent order: roll, pitch, z unobserved (Table I)."""
    return pose_tangent([unobserved, unobserved, var_r], [var_t, var_t, unobserved])


def camera_tangent_variances(var_t: float, var_r: float | np.ndarray) -> np.ndarray:
    """Camera factor variances in tangent order: all six observed (Table I, Eq. 13); the
    rotation's ``var_r`` one for all axes or one per axis (3,)."""
    return pose_tangent(np.broadcast_to(var_r, 3), [var_t, var_t, var_t])


def camera_tangent_covariance(
    var_along: float,
    var_across: float,
    var_r: float | np.ndarray,
    R_meas: np.ndarray,
    t_meas: np.ndarray,
) -> np.ndarray:
    """6×6 camera factor covariance, tangent order: rotation ``var_r`` rad² on each axis (or
    one per axis, (3,));
    translation ``var_along`` m² along the measured translation's direction and
    ``var_across`` across it. The factor's translation error is ``R_measᵀ (t − t_meas)``
    (the frame of node k+1), so the direction is turned into it."""
    cov = np.zeros((6, 6))
    cov[ROT, ROT] = np.diag(np.broadcast_to(var_r, 3))
    n = float(np.linalg.norm(t_meas))
    d = R_meas.T @ (t_meas / n) if n > 0 else np.zeros(3)
    cov[TRANS, TRANS] = var_across * np.eye(3) + (var_along - var_across) * np.outer(d, d)
    return cov


def camera_directions(R_meas: np.ndarray, t_meas: np.ndarray) -> np.ndarray:
    """Unit directions (K, 3) of camera translations ``t_meas`` (K, 3) in the frame of node
    k+1, ``R_measᵀ t / |t|`` (R_meas (K, 3, 3)); x for a zero step."""
    t = np.asarray(t_meas, dtype=float)
    n = np.linalg.norm(t, axis=-1, keepdims=True)
    d = np.einsum("kji,kj->ki", np.asarray(R_meas, dtype=float), t / np.where(n > 0, n, 1.0))
    return np.where(n > 0, d, [1.0, 0.0, 0.0])


def camera_noise_model(
    var_along: float,
    var_across: float,
    var_r: float | np.ndarray,
    R_meas: np.ndarray,
    t_meas: np.ndarray,
    var_vertical: float | None = None,
    axes: tuple[np.ndarray, np.ndarray, np.ndarray, bool] | None = None,
):
    """GTSAM noise model of :func:`camera_tangent_covariance`, built from its square-root
    information ``diag(σ⁻¹) Qᵀ`` (Q the covariance's eigenvectors, known in closed form),
    upper-triangularised by QR: no ill-conditioned inverse of the covariance, whose along and
    across variances may differ by 10¹³ (``unobserved_var`` along, the direction's error
    across). ``var_vertical``: the across-track variance on the vertical axis
    (:func:`~uwfuse.fuse.noise.across_basis`), the other across axis keeping ``var_across``.
    ``axes``: ``(d, e1, e2, vertical)`` of this factor, when computed for all at once
    (:func:`camera_directions`, :func:`~uwfuse.fuse.noise.across_basis`)."""
    import gtsam

    if axes is None:
        d = camera_directions(R_meas[None], t_meas[None])[0]
        e1, e2, has_vertical = across_basis(d)
        axes = (d, e1, e2, bool(has_vertical))
    d, e1, e2, vertical = axes
    var_1 = var_vertical if var_vertical is not None and vertical else var_across
    W = np.zeros((6, 6))
    W[ROT, ROT] = np.diag(1.0 / np.sqrt(np.broadcast_to(var_r, 3)))
    W[3, TRANS] = d / np.sqrt(var_along)
    W[4, TRANS] = e1 / np.sqrt(var_1)
    W[5, TRANS] = e2 / np.sqrt(var_across)
    R = np.linalg.qr(W, mode="r")
    R *= np.sign(np.diag(R))[:, None]  # positive diagonal
    return gtsam.noiseModel.Gaussian.SqrtInformation(R)


def _sonar_step(meas: Measurements) -> tuple[np.ndarray, np.ndarray]:
    """The sonar's motion per interval as roll-pitch-yaw (K, 3) and translation (K, 3): x, y
    and yaw from the sonar, z, roll and pitch 0 (it does not observe them)."""
    d = meas.sonar_delta
    z = np.zeros(len(d))
    return np.column_stack([z, z, d[:, 2]]), np.column_stack([d[:, :2], z])


def relative_motions(meas: Measurements, sensors: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Per-interval initial relative motion: the average of the sensors used (Fig. 3's
    ``avg(sonarEst, cameraEst)``). Returns rotations (K, 3, 3) and translations (K, 3).

    x, y and yaw are averaged where both sensors are used; z, roll and pitch come from the
    camera alone (the sonar does not observe them). Camera pairs the AHRS contradicts
    (``meas.camera_off_attitude``) start with no change of roll and pitch: chained, their
    tilt could start the graph upside down.
    """
    son_rpy, son_t = _sonar_step(meas)
    motion = motion_sensors(sensors)
    if motion == ("sonar",):
        rpy, t = son_rpy, son_t
    elif motion == ("camera",):
        rpy, t = meas.camera_rpy, meas.camera_t
    else:
        rpy = meas.camera_rpy.copy()
        rpy[:, 2] = 0.5 * (meas.camera_rpy[:, 2] + son_rpy[:, 2])
        t = meas.camera_t.copy()
        t[:, :2] = 0.5 * (meas.camera_t[:, :2] + son_t[:, :2])
        # a camera translation without scale is no estimate: the sonar's alone
        no_scale = ~meas.camera_scale_known
        t[no_scale] = son_t[no_scale]
    off = meas.camera_off_attitude
    if "camera" in motion and off.any():  # its tilt contradicts the AHRS: none, to start from
        rpy = rpy.copy()
        rpy[off, :2] = 0.0
    return rpy_to_matrix_batch(rpy), t


def accumulate(
    T0: np.ndarray, R_rel: np.ndarray, t_rel: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Chain relative motions from the pose ``T0`` (4×4): world rotations (N, 3, 3) and
    positions (N, 3) of every node (the accumulator of Sec. V)."""
    n = len(R_rel) + 1
    R = np.empty((n, 3, 3))
    p = np.empty((n, 3))
    R[0], p[0] = T0[:3, :3], T0[:3, 3]
    for k in range(n - 1):
        p[k + 1] = p[k] + R[k] @ t_rel[k]
        R[k + 1] = R[k] @ R_rel[k]
    return R, p


def prior_pose(cfg: FuseConfig) -> np.ndarray:
    """The prior's 4×4 pose (world NED from body FRD) from the config (degrees → rad here)."""
    from uwfuse.geometry import make_T, rpy_to_matrix

    pr = cfg.prior
    R = rpy_to_matrix(*np.radians([pr.roll_deg, pr.pitch_deg, pr.yaw_deg]))
    return make_T(R, np.array([pr.x_m, pr.y_m, pr.z_m]))


@dataclass
class Graph:
    """A built graph: GTSAM factor graph, initial values and the elimination ordering."""

    graph: gtsam.NonlinearFactorGraph
    initial: gtsam.Values
    ordering: gtsam.Ordering
    n_factors: int
    #: factors of the navigation sensors by kind (``depth_factors``, ``attitude_factors``,
    #: ``dvl_factors``, ``ins_factors``)
    nav_counts: dict[str, int] = field(default_factory=dict)


def _noise_cache():
    import gtsam

    cache: dict[tuple, object] = {}

    def get(v: np.ndarray):
        k = tuple(v.tolist())
        m = cache.get(k)
        if m is None:
            m = gtsam.noiseModel.Diagonal.Variances(v)
            cache[k] = m
        return m

    return get


def _sonar_interval_variances(
    meas: Measurements, cfg: FuseConfig, k: int, in_span: np.ndarray, inner: np.ndarray,
    use_cam: bool,
) -> np.ndarray | None:  # fmt: skip
    """Tangent variances of interval k's own sonar factor, or None for none: Table I's where
    no keyframe span covers it; inside a span only without the camera, on the span's inner
    nodes, at the largest variance (the span's velocity, there to place them)."""
    unobs = cfg.noise.unobserved_var
    if not in_span[k]:
        return sonar_tangent_variances(meas.sonar_var_t[k], meas.sonar_var_r[k], unobs)
    if not use_cam and inner[k]:
        nc = cfg.noise
        return sonar_tangent_variances(nc.sonar_trans_var_max, nc.sonar_rot_var_max, unobs)
    return None


def _add_span_factors(g, spans, unobs: float, noise) -> None:
    """One sonar ``BetweenFactorPose3`` per keyframe span (:mod:`uwfuse.fuse.keyframes`)."""
    import gtsam

    z0 = np.zeros(len(spans.delta))
    R_sp = rpy_to_matrix_batch(np.column_stack([z0, z0, spans.delta[:, 2]]))
    for s, (i, j) in enumerate(spans.nodes):
        var = sonar_tangent_variances(spans.var_t[s], spans.var_r[s], unobs)
        t_sp = np.array([spans.delta[s, 0], spans.delta[s, 1], 0.0])
        pose = gtsam.Pose3(gtsam.Rot3(R_sp[s]), t_sp)
        g.add(gtsam.BetweenFactorPose3(key(int(i)), key(int(j)), pose, noise(var)))


def build_graph(
    meas: Measurements,
    cfg: FuseConfig,
    sensors: tuple[str, ...] | None = None,
    nav: NavInputs | None = None,
) -> Graph:
    """Build the factor graph and initial values for the chosen sensors (Fig. 3).

    ``sensors``: ("sonar", "camera") (default: the config's), ("sonar",) or ("camera",) for the
    single-sensor baselines. Camera-only still takes its translation scale from the sonar.
    With "depth" / "attitude" among them, ``nav``'s samples add absolute factors on the nodes
    (:mod:`uwfuse.fuse.nav_factors`).
    """
    import gtsam

    sensors = sensor_order(sensors or cfg.sensors)
    n = len(meas.t)
    g = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    T0 = prior_pose(cfg)
    prior_var = pose_tangent([cfg.prior.rot_var] * 3, [cfg.prior.trans_var] * 3)
    g.add(
        gtsam.PriorFactorPose3(
            key(0), gtsam.Pose3(T0), gtsam.noiseModel.Diagonal.Variances(prior_var)
        )
    )
    noise = _noise_cache()
    unobs = cfg.noise.unobserved_var
    use_son = "sonar" in sensors
    use_cam = "camera" in sensors
    if use_son:
        son_rpy, t_son = _sonar_step(meas)
        R_son = rpy_to_matrix_batch(son_rpy)
    if use_cam:
        R_cam = rpy_to_matrix_batch(meas.camera_rpy)
        across = meas.camera_var_across
        vertical = meas.camera_var_vertical
        # the scale came from the sonar, whose factor is in the graph: count it once
        scale_once = use_son and cfg.camera_factor == "direction"
        d_cam = camera_directions(R_cam, meas.camera_t)
        e1_cam, e2_cam, vert_cam = across_basis(d_cam)
    Pose3, Rot3, Between = gtsam.Pose3, gtsam.Rot3, gtsam.BetweenFactorPose3
    spans = meas.sonar_spans
    # keyframe sonar pairs: one factor per pair over the intervals it spans (docs/design.md)
    in_span = np.zeros(max(n - 1, 0), dtype=bool) if spans is None else spans.covered(n - 1)
    inner = in_span if spans is None else spans.covered(n - 1, 2)  # spans' inner nodes
    for k in range(n - 1):
        a, b = key(k), key(k + 1)
        v_son = (
            _sonar_interval_variances(meas, cfg, k, in_span, inner, use_cam) if use_son else None
        )
        if v_son is not None:
            g.add(Between(a, b, Pose3(Rot3(R_son[k]), t_son[k]), noise(v_son)))
        if use_cam:
            v_t, v_r = meas.camera_var_t[k], meas.camera_var_r[k]
            v_across = v_t if across is None else across[k]
            v_vert = None if vertical is None else float(vertical[k])
            t_k = meas.camera_t[k]
            axes = (d_cam[k], e1_cam[k], e2_cam[k], bool(vert_cam[k]))
            # inside a keyframe span the sonar fixes only the span's length: the camera's
            # Eq. 13 variance along its direction splits it between the intervals
            if scale_once and meas.camera_scale_known[k] and not in_span[k]:
                if np.linalg.norm(t_k) > 0:  # along: the sonar's; across: the camera's
                    nm = camera_noise_model(unobs, v_across, v_r, R_cam[k], t_k, v_vert, axes)
                else:  # a zero scale has no direction: all of it is the sonar's
                    nm = noise(camera_tangent_variances(unobs, v_r))
            elif v_across < v_t:
                nm = camera_noise_model(v_t, v_across, v_r, R_cam[k], t_k, v_vert, axes)
            else:
                nm = noise(camera_tangent_variances(v_t, v_r))
            g.add(Between(a, b, Pose3(Rot3(R_cam[k]), t_k), nm))
    if use_son and spans is not None:
        _add_span_factors(g, spans, unobs, noise)
    R_rel, t_rel = relative_motions(meas, sensors)
    R, p = accumulate(T0, R_rel, t_rel)
    nav_counts = add_nav_factors(g, key, meas.t, p, nav, cfg, sensors)
    nav_counts |= add_dvl_factors(g, key, meas.t, R, nav, cfg, sensors)
    nav_counts |= add_ins_factors(g, key, meas.t, nav, cfg, sensors)
    for k in range(n):
        values.insert(key(k), Pose3(Rot3(R[k]), p[k]))
    ordering = gtsam.Ordering([key(k) for k in range(n)])
    return Graph(g, values, ordering, g.size(), nav_counts)


@dataclass(frozen=True)
class SolveInfo:
    """What the optimizer did: iterations, errors (½ Σ whitened residual²), seconds."""

    iterations: int
    initial_error: float
    final_error: float
    seconds: float


#: the most LM iterations GTSAM is asked for (it holds the interpreter while it runs)
MAX_LM_ITERATIONS = 100_000


def check_optimizer(opt) -> None:
    """The last guard before GTSAM, which cannot be interrupted: tolerances finite and ≥ 0
    (a negative one never converges), 1 ≤ max_iterations ≤ :data:`MAX_LM_ITERATIONS`."""
    import math

    from uwfuse.errors import ConfigError

    for name in ("relative_error_tol", "absolute_error_tol"):
        v = getattr(opt, name)
        if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
            raise ConfigError(f"[fuse.optimizer] {name} = {v!r}: must be a finite number ≥ 0")
    n = opt.max_iterations
    if not (isinstance(n, int) and 1 <= n <= MAX_LM_ITERATIONS):
        raise ConfigError(
            f"[fuse.optimizer] max_iterations = {n!r}: must be an integer in 1…{MAX_LM_ITERATIONS}"
        )


def optimize(built: Graph, cfg: FuseConfig):
    """Levenberg–Marquardt (Sec. V) over the whole trajectory. Returns (values, SolveInfo).

    The node order X(0)…X(N-1) is given as the elimination ordering: for a chain it is the
    optimal one and saves COLAMD on every iteration; with it, sequential Cholesky is the
    fastest of GTSAM's solvers here (measured ~10–30 % faster than the multifrontal default).
    Run on a thread with a large stack (see :mod:`uwfuse.fuse.covariance`).
    """
    import gtsam

    check_optimizer(cfg.optimizer)
    t0 = time.perf_counter()
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(cfg.optimizer.max_iterations)
    params.setRelativeErrorTol(cfg.optimizer.relative_error_tol)
    params.setAbsoluteErrorTol(cfg.optimizer.absolute_error_tol)
    params.setOrdering(built.ordering)
    params.setLinearSolverType(cfg.optimizer.linear_solver)
    e0 = built.graph.error(built.initial)
    opt = gtsam.LevenbergMarquardtOptimizer(built.graph, built.initial, params)
    result = opt.optimize()
    info = SolveInfo(
        opt.iterations(), float(e0), float(built.graph.error(result)), time.perf_counter() - t0
    )
    return result, info


def extract_poses(values, n: int) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (N, 3, 3) and positions (N, 3) of nodes X(0)…X(N-1)."""
    import gtsam

    a = gtsam.utilities.extractPose3(values)
    if a.shape[0] != n:  # pragma: no cover - only our own keys are in the values
        raise RuntimeError(f"expected {n} poses, got {a.shape[0]}")
    return a[:, :9].reshape(n, 3, 3), a[:, 9:12].copy()
