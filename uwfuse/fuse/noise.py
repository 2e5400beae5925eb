"""Noise models from inlier counts (paper Eq. 11–14, Tables I–II).

All variances in GTSAM tangent units: m² for translation, rad² for rotation. Functions are
vectorised over arrays of inlier counts.

Departure from Eq. 11 as printed (docs/design.md): ``0.01 · (1 − n/200)`` tends to 0 as n → 200,
below the value at n ≥ 200, which is overconfidence and a jump. We interpolate linearly from the
maximum at 0 inliers to the minimum at the threshold and clamp, which keeps both endpoints, and
so Tables II–III, unchanged.
"""

from __future__ import annotations

import numpy as np

from uwfuse.fuse.config import NoiseConfig


def inlier_fraction(inliers: np.ndarray | float, threshold: int) -> np.ndarray:
    """``clip(n / threshold, 0, 1)``: 0 at no inliers, 1 at or above the threshold (Eq. 11
    is ``1 − inlier_fraction``)."""
    return np.clip(np.asarray(inliers, dtype=float) / float(threshold), 0.0, 1.0)


def interpolate_variance(
    inliers: np.ndarray | float, v_max: float, v_min: float, threshold: int
) -> np.ndarray:
    """Linear from ``v_max`` at 0 inliers to ``v_min`` at ≥ ``threshold`` (Table I, Eq. 11)."""
    f = inlier_fraction(inliers, threshold)
    return v_max + (v_min - v_max) * f


def _table_row(inliers: np.ndarray | float, cfg: NoiseConfig, row: str) -> np.ndarray:
    """:func:`interpolate_variance` between ``cfg``'s ``<row>_max`` and ``<row>_min`` (one row
    of Table I) at ``cfg.inlier_threshold``."""
    return interpolate_variance(
        inliers, getattr(cfg, row + "_max"), getattr(cfg, row + "_min"), cfg.inlier_threshold
    )


def sonar_trans_var(inliers: np.ndarray | float, cfg: NoiseConfig) -> np.ndarray:
    """Sonar translational variance, m² (Table I row "Sonar Transl": 0.01 → 1e-4)."""
    return _table_row(inliers, cfg, "sonar_trans_var")


def sonar_rot_var(inliers: np.ndarray | float, cfg: NoiseConfig) -> np.ndarray:
    """Sonar yaw variance, rad² (Table I row "Sonar Rot": 1e-3 → 1e-5)."""
    return _table_row(inliers, cfg, "sonar_rot_var")


def camera_rot_var(inliers: np.ndarray | float, cfg: NoiseConfig) -> np.ndarray:
    """Camera rotational variance, rad² (Table I row "Camera Rot": 1e-3 → 1e-5)."""
    return _table_row(inliers, cfg, "camera_rot_var")


def camera_trans_mult(inliers: np.ndarray | float, cfg: NoiseConfig) -> np.ndarray:
    """Camera-only translational noise multiplier (Eq. 13's camNoise): 1 → 1e-4."""
    return _table_row(inliers, cfg, "camera_trans_mult")


def camera_trans_var(
    cam_inliers: np.ndarray | float, son_trans_var: np.ndarray | float, cfg: NoiseConfig
) -> np.ndarray:
    """Camera translational variance, m²: geometric mean with the sonar variance (Eq. 12–14).

    ``sqrt(camNoise(n_cam) · sonNoiseTransl)``: at 0 camera inliers this is Eq. 12
    (``sqrt(sonNoiseTransl)``), at ≥ threshold Eq. 14 (``sqrt(1e-4 · sonNoiseTransl)``).
    ``son_trans_var`` is the variance of the sonar factor of the same camera interval, which
    reproduces Tables II and III.
    """
    return np.sqrt(camera_trans_mult(cam_inliers, cfg) * np.asarray(son_trans_var, dtype=float))


def camera_across_var(
    cam_t: np.ndarray,
    var_along: np.ndarray,
    cfg: NoiseConfig,
    turn_rad: np.ndarray | None = None,
) -> np.ndarray:
    """Variance (m²) of a camera translation ``cam_t`` (K, 3) across its direction.

    The translation is the sonar's scale times the camera's unit direction: the scale's
    error lies along the direction (Eq. 13's variance ``var_along``), the direction's error
    across it, ``(|t| · tan σ)²`` with σ = ``camera_direction_sd_deg``, at least
    ``camera_across_var_min``, plus ``(k · θ)²`` for a pair turning ``turn_rad`` θ (k =
    ``camera_across_sd_per_rad_m``), at most ``var_along``. σ = 0: ``var_along`` (isotropic,
    the paper's Eq. 13).
    """
    var_along = np.asarray(var_along, dtype=float)
    if cfg.camera_direction_sd_deg <= 0:
        return var_along.copy()
    step = np.linalg.norm(np.asarray(cam_t, dtype=float), axis=-1)
    v = np.maximum((step * np.tan(np.radians(cfg.camera_direction_sd_deg))) ** 2,
                   cfg.camera_across_var_min)  # fmt: skip
    if turn_rad is not None and cfg.camera_across_sd_per_rad_m > 0:
        v = v + (cfg.camera_across_sd_per_rad_m * np.asarray(turn_rad, dtype=float)) ** 2
    return np.minimum(v, var_along)


#: below this horizontal share |z⊥| of a step's basis, a step is too steep for a vertical
#: across-track axis: both across axes keep ``var_across``
MIN_VERTICAL_AXIS = 0.3


def vertical_across_axes(d: np.ndarray) -> np.ndarray:
    """The unit axes across unit directions ``d`` (…, 3) nearest the frame's z (down); NaN
    for a step within ~73° of the vertical (no vertical across-track axis)."""
    d = np.asarray(d, dtype=float)
    z = np.array([0.0, 0.0, 1.0]) - d[..., 2:3] * d
    nz = np.linalg.norm(z, axis=-1, keepdims=True)
    return np.where(nz > MIN_VERTICAL_AXIS, z / np.maximum(nz, 1e-300), np.nan)


def across_basis(d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Orthonormal axes ``(e1, e2)`` across unit directions ``d`` (…, 3), and where ``e1`` is
    vertical (…,): ``e1`` the axis nearest the frame's z (:func:`vertical_across_axes`) where
    the step has one, else ``d × x`` (``d × y`` for a step near x); ``e2 = d × e1``. The
    fusion's camera factor and ``calibrate``'s direction errors both use it."""
    d = np.asarray(d, dtype=float)
    vertical = vertical_across_axes(d)
    has = ~np.isnan(vertical[..., 0])
    ref = np.where(np.abs(d[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    e1 = np.cross(d, ref)
    e1 = e1 / np.linalg.norm(e1, axis=-1, keepdims=True)
    e1 = np.where(has[..., None], vertical, e1)
    return e1, np.cross(d, e1), has


def factors_sharing_a_bias(t: np.ndarray, bias_time_s: float) -> float:
    """How many factors at times ``t`` (s, increasing) lie within one bias correlation time
    (``bias_time_s``, s) of each other: that time over their median spacing, at most all of
    them (at least 1)."""
    if len(t) < 2:
        return 1.0
    dt = float(np.median(np.diff(t)))
    return float(np.clip(bias_time_s / dt if dt > 0 else len(t), 1.0, len(t)))


def rate_bias_var(t_s: np.ndarray, bias_deg_per_s, bias_time_s: float) -> np.ndarray:
    """Variance (rad²) that a rotation rate bias shared by the intervals between times
    ``t_s`` (N,) s adds to each, per axis: (Δt · b)² · n, b = ``bias_deg_per_s`` (one value
    per axis, deg/s) in rad/s and n the intervals within ``bias_time_s``
    (:func:`factors_sharing_a_bias`), so their sum holds the bias once per correlation time.
    (N − 1, len(b)); zeros where b = 0."""
    t = np.asarray(t_s, dtype=float)
    dt = np.diff(t)
    b = np.radians(np.atleast_1d(np.asarray(bias_deg_per_s, dtype=float)))
    if len(dt) == 0 or not np.any(b > 0):
        return np.zeros((len(dt), len(b)))
    n = factors_sharing_a_bias(t[:-1], bias_time_s)  # the intervals, by their starts
    return (dt[:, None] * b[None, :]) ** 2 * n


def camera_vertical_var(
    cam_t: np.ndarray, var_across: np.ndarray, t_s: np.ndarray, cfg: NoiseConfig
) -> np.ndarray | None:
    """Variance (m²) of camera translations ``cam_t`` (K, 3) across their direction in the
    vertical: ``var_across`` plus the direction's slow elevation bias, (|t| · tan b)² · n
    (b = ``camera_vertical_bias_deg``, n the pairs within ``camera_bias_time_s`` of the
    intervals' times ``t_s`` (K + 1,), s: the bias counted once per correlation time). None
    where b = 0 (isotropic across)."""
    if cfg.camera_vertical_bias_deg <= 0:
        return None
    # the intervals, by their start times
    n = factors_sharing_a_bias(np.asarray(t_s, dtype=float)[:-1], cfg.camera_bias_time_s)
    step = np.linalg.norm(np.asarray(cam_t, dtype=float), axis=-1)
    bias = (step * np.tan(np.radians(cfg.camera_vertical_bias_deg))) ** 2 * n
    return np.asarray(var_across, dtype=float) + bias


def fused_variance(var_a: np.ndarray | float, var_b: np.ndarray | float) -> np.ndarray:
    """Two independent measurements of one quantity: ``a·b / (a + b)`` (Eq. 15)."""
    a = np.asarray(var_a, dtype=float)
    b = np.asarray(var_b, dtype=float)
    return a * b / (a + b)


def fused_weights(var_son: np.ndarray | float, var_cam: np.ndarray | float) -> tuple:
    """Factor weights (sonar, camera) of the fused mean (Eq. 16)."""
    s = np.asarray(var_son, dtype=float)
    c = np.asarray(var_cam, dtype=float)
    return c / (s + c), s / (s + c)
