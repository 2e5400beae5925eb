"""The camera's aid to the sonar fit: a second pass of ``estimate`` over the sonar's tracks.

The paper's sonar model (Eq. 5) is x, y, yaw on a plane. A tilted forward-looking fan also
sees the vehicle's roll, pitch and heave, and which plane the echoes are put on sets the
scale of x, y. The first pass (:mod:`uwfuse.estimate.sonar`) places each ping on its own
leading-edge plane, so relief and pitch moving that edge read as surge (measured on the
nominal dive's last turn: 7–9 cm of plane motion a ping against ~1 cm of heave).

This pass refits each sonar pair in the sonar's own measurement space (range, bearing):

- the t0 echoes go on one level plane (body z), the same for both pings;
- the body moves by (x, y, climb·x) and turns by (roll, pitch, yaw), with roll, pitch and the
  climb ratio (heave per metre of surge) from the camera pairs over the ping pair
  (:func:`camera_aid`), and x, y, yaw fitted (:func:`fit_aided`);
- the plane's height is fitted per pair as a fourth parameter (:func:`fit_plane_height`, with
  its standard deviation) and smoothed as the inverse-variance weighted median of its offset
  from the leading-edge plane over ±``window`` pairs (:func:`smoothed_heights`; one pair's
  4-parameter fit is poorly conditioned: under a forward motion the scale and the echoes'
  elevation are confounded).

Where a camera pair over the ping pair failed or has no translation direction, the first
pass's motion stands. Frames: body FRD at t0 (docs/design.md); ranges m, bearings rad (sonar frame,
positive to starboard), heights body z in m (negative = above the body origin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uwfuse.geometry import matrix_to_rpy_batch, rpy_to_matrix_batch
from uwfuse.io.estimates import CameraEstimates

#: robust loss scale of the range/bearing residuals, m (about a range bin of the sample sonar)
RESIDUAL_SCALE_M = 0.01


@dataclass(frozen=True)
class PairTracks:
    """A sonar pair's inlier tracks as the sonar measured them.

    ``r0``, ``b0`` / ``r1``, ``b1`` (N,): range (m) and bearing (rad) at ping t0 / t1;
    ``z0``, ``z1``: the body-z planes (m) the first pass put each ping on.
    """

    t0_ns: int
    t1_ns: int
    r0: np.ndarray
    b0: np.ndarray
    r1: np.ndarray
    b1: np.ndarray
    z0: float
    z1: float


@dataclass(frozen=True)
class CameraAid:
    """What the camera says of a ping pair (body frame at t0): the change of roll and pitch
    (rad) and the climb ratio (body z per metre of body x, down positive)."""

    roll: float
    pitch: float
    climb: float


def _polar(ps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sonar-frame points (N, 3) → range (m), bearing (rad)."""
    return np.linalg.norm(ps, axis=1), np.arctan2(ps[:, 1], ps[:, 0])


def _rb_residual_of(ps: np.ndarray, r1: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Range (m) and bearing-arc (m) residuals of predicted sonar-frame points ``ps`` against
    the measured echoes (``r1``, ``b1``)."""
    rr, bb = _polar(ps)
    return np.concatenate([rr - r1, r1 * (bb - b1)])


def range_bearing(P_xy: np.ndarray, z: float, T_body_sensor: np.ndarray) -> tuple:
    """Body points (N, 2) on the plane z_body = ``z`` → sonar range (m), bearing (rad)."""
    P = np.column_stack([P_xy, np.full(len(P_xy), z)])
    return _polar((P - T_body_sensor[:3, 3]) @ T_body_sensor[:3, :3])


def plane_points(
    r: np.ndarray, b: np.ndarray, z: float, T_body_sensor: np.ndarray, e_near=None
) -> np.ndarray:
    """Sonar (range m, bearing rad) → body points (N, 3) on the level plane z_body = ``z``: the
    elevation of each echo solved for, of the two roots the one nearest ``e_near`` (rad, per
    echo; default the fan's centre, 0)."""
    R, t = T_body_sensor[:3, :3], T_body_sensor[:3, 3]
    m = R[2]  # body z axis in the sonar frame
    # body z of the ray (r, b, e): t_z + A cos e + B sin e = t_z + rho cos(e − phi)
    A = r * (m[0] * np.cos(b) + m[1] * np.sin(b))
    B = -r * m[2]
    rho, phi = np.hypot(A, B), np.arctan2(B, A)
    c = np.arccos(np.clip((z - t[2]) / np.maximum(rho, 1e-12), -1.0, 1.0))
    e1, e2 = phi + c, phi - c
    near = 0.0 if e_near is None else e_near
    near1 = np.abs(np.angle(np.exp(1j * (e1 - near)))) <= np.abs(np.angle(np.exp(1j * (e2 - near))))
    e = np.where(near1, e1, e2)
    d = np.column_stack([np.cos(e) * np.cos(b), np.cos(e) * np.sin(b), -np.sin(e)]) * r[:, None]
    return d @ R.T + t


def rb_residual(
    P0: np.ndarray, shift, rpy, r1: np.ndarray, b1: np.ndarray, T_body_sensor: np.ndarray
) -> np.ndarray:
    """Range (m) and bearing-arc (m) residuals of the t1 echoes (``r1``, ``b1``) against the
    body points ``P0`` (N, 3) of t0 seen from the body moved by ``shift`` (3,) m and turned by
    ``rpy`` (roll, pitch, yaw rad, Z-Y-X)."""
    R, tb = T_body_sensor[:3, :3], T_body_sensor[:3, 3]
    Rm = rpy_to_matrix_batch(np.array([rpy], dtype=float))[0]
    return _rb_residual_of(((P0 - np.asarray(shift, dtype=float)) @ Rm - tb) @ R, r1, b1)


def camera_aid(camera: CameraEstimates, t0: float, t1: float) -> CameraAid | None:
    """The camera's roll, pitch and climb over the ping pair [t0, t1] s: its pairs' rotations
    composed (the end pairs in part, by time) and the climb of their time-weighted directions
    summed in the body frame at t0. None where no camera pair covers it, one over it failed
    or has no direction, or the directions do not move forward or back."""
    k = np.flatnonzero((camera.t1 > t0) & (camera.t0 < t1))
    if len(k) == 0 or camera.t0[k[0]] > t0 or camera.t1[k[-1]] < t1:
        return None
    if (camera.inliers[k] == 0).any() or not np.isfinite(camera.u[k]).all():
        return None
    if not np.isfinite(camera.drpy_rad[k]).all():
        return None
    R = np.eye(3)
    D = np.zeros(3)
    for i in k:
        a, b = max(camera.t0[i], t0), min(camera.t1[i], t1)
        f = (b - a) / (camera.t1[i] - camera.t0[i])
        D += R @ camera.u[i] * (b - a)
        R = R @ rpy_to_matrix_batch(camera.drpy_rad[i][None] * f)[0]
    if abs(D[0]) < 0.5 * np.linalg.norm(D):  # mostly sideways or vertical: no climb ratio
        return None
    rpy = matrix_to_rpy_batch(R[None])[0]
    return CameraAid(float(rpy[0]), float(rpy[1]), float(D[2] / D[0]))


class _AidedResidual:
    """Residuals (:func:`rb_residual`) of a pair under the camera's aid, and their analytic
    Jacobian, over q = (x m, y m, yaw rad[, plane height m]): the t0 echoes on the plane
    ``z`` (or on q[3] when ``z`` is None), the body moved by (x, y, climb·x) and turned by
    (roll, pitch, yaw)."""

    def __init__(self, tr: PairTracks, aid: CameraAid, T_body_sensor: np.ndarray, z):
        self.tr, self.aid, self.T = tr, aid, T_body_sensor
        self.P0 = None if z is None else plane_points(tr.r0, tr.b0, z, T_body_sensor)
        c = np.cos([aid.roll, aid.pitch])
        s = np.sin([aid.roll, aid.pitch])
        Rx = np.array([[1.0, 0.0, 0.0], [0.0, c[0], -s[0]], [0.0, s[0], c[0]]])
        Ry = np.array([[c[1], 0.0, s[1]], [0.0, 1.0, 0.0], [-s[1], 0.0, c[1]]])
        self.RyRx_T = (Ry @ Rx).T
        self._q = None

    def _eval(self, q: np.ndarray) -> None:
        if self._q is not None and np.array_equal(q, self._q):
            return
        tr, T = self.tr, self.T
        R = T[:3, :3]
        P0 = self.P0 if self.P0 is not None else plane_points(tr.r0, tr.b0, q[3], T)
        c, s = math.cos(q[2]), math.sin(q[2])
        Rz_T = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        dRz_T = np.array([[-s, c, 0.0], [-c, -s, 0.0], [0.0, 0.0, 0.0]])
        M = R.T @ self.RyRx_T  # sonar from the turned body, less the yaw
        d = P0 - np.array([q[0], q[1], self.aid.climb * q[0]])
        s1 = (d @ Rz_T.T) @ M.T - R.T @ T[:3, 3]
        self._q = np.array(q, dtype=float)
        self.s1, self.d, self.M, self.Rz_T, self.dRz_T, self.P0_now = s1, d, M, Rz_T, dRz_T, P0

    def residual(self, q: np.ndarray) -> np.ndarray:
        self._eval(q)
        return _rb_residual_of(self.s1, self.tr.r1, self.tr.b1)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        self._eval(q)
        s1, M, Rz_T = self.s1, self.M, self.Rz_T
        A = M @ Rz_T  # d s1 / d P0 (the same for every point)
        cols = [
            np.broadcast_to(-A @ np.array([1.0, 0.0, self.aid.climb]), s1.shape),
            np.broadcast_to(-A[:, 1], s1.shape),
            (self.d @ self.dRz_T.T) @ M.T,
        ]
        if len(q) > 3:  # the plane height: each echo slides along its ray (fixed r, b)
            cols.append(_plane_slide(self.tr.r0, self.P0_now, self.T) @ A.T)
        rr = np.linalg.norm(s1, axis=1)
        h2 = s1[:, 0] ** 2 + s1[:, 1] ** 2
        J = np.empty((2 * len(s1), len(cols)))
        for j, ds in enumerate(cols):
            J[: len(s1), j] = (s1 * ds).sum(axis=1) / rr
            J[len(s1) :, j] = self.tr.r1 * (s1[:, 0] * ds[:, 1] - s1[:, 1] * ds[:, 0]) / h2
        return J


def _plane_slide(r: np.ndarray, P: np.ndarray, T_body_sensor: np.ndarray) -> np.ndarray:
    """d P / d z_plane (N, 3) of body points ``P`` on a level plane that stay at their sonar
    range ``r`` and bearing as the plane moves: along d/de of the ray, scaled to unit dz."""
    R, t = T_body_sensor[:3, :3], T_body_sensor[:3, 3]
    ps = (P - t) @ R
    b = np.arctan2(ps[:, 1], ps[:, 0])
    e = np.arctan2(-ps[:, 2], np.hypot(ps[:, 0], ps[:, 1]))
    de = np.column_stack([-np.sin(e) * np.cos(b), -np.sin(e) * np.sin(b), -np.cos(e)])
    dP = (de * r[:, None]) @ R.T
    return dP / dP[:, 2:3]


def _height_bounds(z0: float, T_body_sensor: np.ndarray) -> tuple[float, float]:
    """Heights the plane may take: the side of the sonar the leading edge is on, at least
    0.5 m from it, within 30 m of the body."""
    tz = float(T_body_sensor[2, 3])
    return (-30.0, tz - 0.5) if z0 < tz else (tz + 0.5, 30.0)


def fit_plane_height(
    tr: PairTracks, aid: CameraAid, T_body_sensor: np.ndarray, start: tuple[float, float, float]
) -> tuple[float, float]:
    """The plane height (body z, m) that best explains the pair with x, y, yaw free and the
    camera's roll, pitch and climb held, and its standard deviation (m); ``start``: the first
    pass's (dx m, dy m, dyaw rad)."""
    from scipy.optimize import least_squares

    lo, hi = _height_bounds(tr.z0, T_body_sensor)
    f = _AidedResidual(tr, aid, T_body_sensor, None)
    x0 = np.clip([*start, tr.z0], [-5.0, -5.0, -1.0, lo + 1e-3], [5.0, 5.0, 1.0, hi - 1e-3])
    sol = least_squares(
        f.residual,
        x0,
        jac=f.jacobian,
        loss="soft_l1",
        f_scale=RESIDUAL_SCALE_M,
        bounds=([-5.0, -5.0, -1.0, lo], [5.0, 5.0, 1.0, hi]),
    )
    # at a bound the height is not fitted, only clipped: no information
    sd = math.inf if sol.active_mask[3] != 0 else _height_sd(sol)
    return float(sol.x[3]), sd


def _height_sd(sol) -> float:
    """Standard deviation (m) of the fitted height: Gauss–Newton covariance of the robust
    fit, ``σ² (JᵀJ)⁻¹`` with σ² from its cost, at least 1 mm (inf where singular)."""
    J = sol.jac
    m, n = J.shape
    try:
        cov = np.linalg.inv(J.T @ J) * (2.0 * sol.cost / max(m - n, 1))
    except np.linalg.LinAlgError:
        return math.inf
    v = float(cov[3, 3])
    return max(math.sqrt(v), 1e-3) if v >= 0 and math.isfinite(v) else math.inf  # ≥ 1 mm


def fit_aided(
    tr: PairTracks,
    z_plane: float,
    aid: CameraAid,
    T_body_sensor: np.ndarray,
    start: tuple[float, float, float],
) -> tuple[float, float, float]:
    """Body motion (dx m, dy m, dyaw rad) of the pair: the t0 echoes on the plane z_body =
    ``z_plane``, the camera's roll, pitch and climb held, fitted on the t1 ranges and bearings
    (robust soft-L1 loss, scale :data:`RESIDUAL_SCALE_M`)."""
    from scipy.optimize import least_squares

    f = _AidedResidual(tr, aid, T_body_sensor, z_plane)
    q = least_squares(
        f.residual,
        np.asarray(start, dtype=float),
        jac=f.jacobian,
        loss="soft_l1",
        f_scale=RESIDUAL_SCALE_M,
    ).x
    return float(q[0]), float(q[1]), float(q[2])


def smoothed_heights(offsets: np.ndarray, sds: np.ndarray, half: int) -> np.ndarray:
    """Per pair: the inverse-variance weighted median of the height offsets (m) over ±``half``
    neighbours. NaN offsets and infinite sds are left out; NaN where none is left."""
    v = np.asarray(offsets, dtype=float)
    w = np.asarray(sds, dtype=float) ** -2.0
    med = np.full(len(v), math.nan)
    for k in range(len(v)):
        sl = slice(max(0, k - half), k + half + 1)
        vv, ww = v[sl], w[sl]
        ok = np.isfinite(vv) & np.isfinite(ww) & (ww > 0)
        if not ok.any():
            continue
        order = np.argsort(vv[ok])
        c = np.cumsum(ww[ok][order])
        med[k] = float(vv[ok][order][np.searchsorted(c, 0.5 * c[-1])])
    return med
