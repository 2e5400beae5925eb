"""Sonar frame-to-frame motion (x, y, yaw): paper Sec. IV, Eq. 5, refs [11], [12], [14].

Per ping: the preprocessed tracking image (:mod:`uwfuse.estimate.sonar_image`). Per pair:
Shi–Tomasi corners on ping t0, pyramidal Lucas–Kanade to ping t1 with a forward–backward check
(:mod:`uwfuse.estimate.tracking`), points in metres, RANSAC over the 3-point rigid model (SVD),
least-squares refit on the inliers; with ``method = "ecc"`` that fit refined by direct
registration of the two views (:mod:`uwfuse.estimate.sonar_dense`).

Signs: the fitted ``(R, t)`` maps a static point's coordinates at t0 to those at t1
(``p1 = R p0 + t``); the sonar's own motion, the pose of the sonar at t1 seen from t0, is its
inverse. The mount ``T_body_sensor`` then carries it to the body frame at t0 (docs/design.md):
only the mount's heading, handedness and horizontal lever arm enter (the paper's x, y, yaw
model treats the sonar plane as the vehicle's horizontal plane).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uwfuse.estimate.config import SonarConfig
from uwfuse.estimate.rigid2d import kabsch, ransac_rigid2d
from uwfuse.estimate.sonar_aid import PairTracks, plane_points, range_bearing
from uwfuse.estimate.sonar_dense import ecc_refine
from uwfuse.estimate.sonar_image import (
    SonarPreprocessor,
    TrackingView,
    metres_to_pixels,
    pixels_to_metres,
)
from uwfuse.estimate.tracking import Corners, Flow, detect_corners, track_lk_status
from uwfuse.io.frames import SonarFrame
from uwfuse.io.warnings import Warnings

#: dense corners (4 px apart): at the camera's 8 px spacing a 256-bin ping has too few
#: corners to reach the fusion's 200-inlier threshold even when every match fits
CORNERS = Corners(max_corners=800, quality_level=0.005, min_distance_px=4.0)
#: pyramidal LK of the sonar tracker (more and finer iterations than the camera's)
FLOW = Flow(max_iterations=50, epsilon=0.001)
#: 3-point rigid RANSAC hypotheses per pair, and the seed its draws start from (each pair's
#: seed adds its start time, so results do not depend on how pairs are split over workers)
RANSAC_ITERATIONS = 400
RANSAC_SEED = 0


@dataclass(frozen=True)
class SonarMotion:
    """Motion of one ping pair in the body frame at t0: ``dx``, ``dy`` (m), ``dyaw`` (rad).

    ``inliers`` = matches consistent with the one rigid motion (0 = failed, motion NaN);
    ``matches`` = tracked corners offered to RANSAC; ``heave``: (ddx, ddy m, ddyaw rad) per
    metre of body heave between the pings (:func:`heave_sensitivity`; empty where not
    computed: sonar-plane views and failed pairs); ``keyframe``: ``t0`` is the keyframe the
    ping at ``t1`` was registered against, which other pairs may share
    (:mod:`uwfuse.estimate.sonar_keyframes`).
    """

    t0_ns: int
    t1_ns: int
    dx: float
    dy: float
    dyaw: float
    inliers: int
    matches: int = 0
    heave: tuple[float, ...] = ()
    keyframe: bool = False

    @staticmethod
    def failed(t0_ns: int, t1_ns: int, matches: int = 0) -> SonarMotion:
        return SonarMotion(t0_ns, t1_ns, math.nan, math.nan, math.nan, 0, matches)


def _horizontal_mount(T_body_sensor: np.ndarray) -> np.ndarray:
    """3×3 homogeneous 2-D transform of the sonar plane into the body's horizontal plane:
    heading of the sonar x axis, handedness (an upside-down mount flips y), lever arm x, y."""
    R = T_body_sensor[:3, :3]
    ax, ay = R[0, 0], R[1, 0]
    yaw = math.atan2(ay, ax)
    c, s = math.cos(yaw), math.sin(yaw)
    yb = R[:2, 1]
    hand = 1.0 if (-s * yb[0] + c * yb[1]) >= 0 else -1.0
    M = np.eye(3)
    M[:2, :2] = np.array([[c, -s], [s, c]]) @ np.diag([1.0, hand])
    M[:2, 2] = T_body_sensor[:2, 3]
    return M


def sensor_to_body_2d(
    R: np.ndarray, t: np.ndarray, T_body_sensor: np.ndarray
) -> tuple[float, float, float]:
    """Point-motion fit ``p1 = R p0 + t`` (sonar frame) → body motion (dx, dy, dyaw) at t0.

    Sonar motion ``A = [R t]⁻¹`` (pose of t1 in t0); body motion ``B A B⁻¹`` with ``B`` the
    horizontal mount (:func:`_horizontal_mount`).
    """
    F = np.eye(3)
    F[:2, :2] = R
    F[:2, 2] = t
    A = np.linalg.inv(F)
    B = _horizontal_mount(T_body_sensor)
    C = B @ A @ np.linalg.inv(B)
    return float(C[0, 2]), float(C[1, 2]), float(math.atan2(C[1, 0], C[0, 0]))


def body_to_sensor_2d(dx: float, dy: float, dyaw: float, T_body_sensor: np.ndarray) -> np.ndarray:
    """Inverse of :func:`sensor_to_body_2d`: body motion (dx, dy m, dyaw rad) → the 3×3
    homogeneous point motion ``p1 = R p0 + t`` in the sonar frame it came from."""
    c, s = math.cos(dyaw), math.sin(dyaw)
    C = np.array([[c, -s, dx], [s, c, dy], [0.0, 0.0, 1.0]])
    B = _horizontal_mount(T_body_sensor)
    return np.linalg.inv(np.linalg.inv(B) @ C @ B)


def predicted_motion(prior: SonarMotion, t0_ns: int, t1_ns: int) -> tuple[float, float, float]:
    """``prior``'s body motion carried over to the pair (t0, t1) at the same velocity (m, rad)."""
    k = (t1_ns - t0_ns) / max(prior.t1_ns - prior.t0_ns, 1)
    return prior.dx * k, prior.dy * k, prior.dyaw * k


class SonarEstimator:
    """Stateless per pair (apart from the preprocessor's cached resampling maps); one instance
    per stream."""

    def __init__(self, cfg: SonarConfig):
        self.cfg = cfg
        self.preprocess = SonarPreprocessor(cfg)

    def view(self, frame: SonarFrame) -> TrackingView:
        """Preprocess one ping onto the Cartesian tracking grid
        (:meth:`SonarPreprocessor.view`)."""
        return self.preprocess.view(frame)

    def view_or_skip(self, frame: SonarFrame, warnings: Warnings) -> TrackingView | None:
        """:meth:`view`, or None with the ping counted as ``skipped_frames`` where it cannot
        be preprocessed (cv2.error on a corrupt ping: the pair fails, not the run)."""
        try:
            return self.view(frame)
        except Exception as e:
            t = frame.t_ns
            warnings.add("skipped_frames", f"sonar:{t}", f"sonar frame at {t} ns: {e}")
            return None

    # ---------------------------------------------------------------- tracking
    def match(
        self, a: TrackingView, b: TrackingView, guess: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Corners of ``a`` tracked into ``b``: (N, 2) pixel positions in each (FB-checked).
        ``guess``: 3×3 point motion in ``a``'s metres where the corners are expected to have
        gone (LK starts there instead of at no motion)."""
        p0 = detect_corners(a.image, CORNERS, a.mask)
        if p0 is None or len(p0) < 3:
            return np.zeros((0, 2)), np.zeros((0, 2))
        p0 = p0.reshape(-1, 2)
        p1 = None
        if guess is not None:
            P = pixels_to_metres(p0.astype(np.float64), a)
            p1 = metres_to_pixels(P @ guess[:2, :2].T + guess[:2, 2], b)
        good, p1 = track_lk_status(a.image, b.image, p0, FLOW, b.mask, p1)
        return p0[good], p1[good]

    def estimate_pair(
        self, f0: SonarFrame, f1: SonarFrame, prior: SonarMotion | None = None
    ) -> SonarMotion:
        """Body-frame motion from ping ``f0`` to ping ``f1`` (Eq. 5).

        ``prior``: a recent pair's motion (not failed); LK then starts from where that motion,
        at the same velocity, puts the corners (a turn of several degrees a ping moves the far
        range by more than LK's pyramid reaches from no motion)."""
        return self.estimate_pair_tracks(f0, f1, self.view(f0), self.view(f1), prior)[0]

    def estimate_pair_tracks(
        self,
        f0: SonarFrame,
        f1: SonarFrame,
        v0: TrackingView,
        v1: TrackingView,
        prior: SonarMotion | None = None,
    ) -> tuple[SonarMotion, PairTracks | None]:
        """As :meth:`estimate_pair`, on the pings' views ``v0``, ``v1`` (:meth:`view`; a
        stream reuses each for two pairs), with the inlier tracks in range/bearing where the
        pings were projected on the imaged surface (for the camera's aid,
        :mod:`uwfuse.estimate.sonar_aid`; None for sonar-plane views and failed pairs)."""
        c = self.cfg
        # body-frame views are already in body axes; sonar-plane ones go through the mount
        T_mount = f0.geometry.T_body_sensor if v0.frame == "sensor" else np.eye(4)
        guess = None
        if prior is not None and prior.inliers > 0:
            guess = body_to_sensor_2d(*predicted_motion(prior, f0.t_ns, f1.t_ns), T_mount)
        q0, q1 = self.match(v0, v1, guess)
        n = len(q0)
        if n < c.min_inliers:
            return SonarMotion.failed(f0.t_ns, f1.t_ns, n), None
        P = pixels_to_metres(q0, v0)
        Q = pixels_to_metres(q1, v1)
        thr = c.ransac_threshold_px * max(v0.m_per_px, v1.m_per_px)
        fit = ransac_rigid2d(P, Q, thr, RANSAC_ITERATIONS, seed=RANSAC_SEED + (f0.t_ns % 1_000_003))
        if fit is None or fit.n_inliers < c.min_inliers:
            return SonarMotion.failed(f0.t_ns, f1.t_ns, n), None
        R, t = fit.R, fit.t
        if c.method == "ecc":  # the sparse fit refined by direct registration
            R, t = ecc_refine(v0, v1, R, t) or (R, t)
        dx, dy, dyaw = sensor_to_body_2d(R, t, T_mount)
        heave: tuple[float, ...] = ()
        tracks = None
        if v0.frame == "body":
            T_bs = f0.geometry.T_body_sensor
            P_in, Q_in = P[fit.inliers], Q[fit.inliers]
            heave = heave_sensitivity(P_in, Q_in, v1.z_plane, T_bs)
            r0, b0 = range_bearing(P_in, v0.z_plane, T_bs)
            r1, b1 = range_bearing(Q_in, v1.z_plane, T_bs)
            tracks = PairTracks(f0.t_ns, f1.t_ns, r0, b0, r1, b1, v0.z_plane, v1.z_plane)
        motion = SonarMotion(f0.t_ns, f1.t_ns, dx, dy, dyaw, fit.n_inliers, n, heave)
        return motion, tracks


def _on_plane(ps: np.ndarray, z_to: float, T_body_sensor: np.ndarray) -> np.ndarray:
    """Sonar-frame points (N, 3) → body (x, y) m of the points at the same sonar range and
    bearing on the level plane z_body = ``z_to`` (the elevation root nearest their own): what
    the surface projection makes of an echo from ``ps``."""
    r = np.linalg.norm(ps, axis=1)
    b = np.arctan2(ps[:, 1], ps[:, 0])
    e0 = np.arctan2(-ps[:, 2], np.hypot(ps[:, 0], ps[:, 1]))
    return plane_points(r, b, z_to, T_body_sensor, e_near=e0)[:, :2]


#: finite-difference step of :func:`heave_sensitivity`, m
_HEAVE_STEP_M = 0.01


def heave_sensitivity(
    P: np.ndarray, Q: np.ndarray, z_plane: float, T_body_sensor: np.ndarray
) -> tuple[float, float, float]:
    """What the x, y, yaw model reads from a heave it does not model.

    ``P``, ``Q``: inlier tracks (N, 2) at t0 / t1 in body metres, ``Q`` on the level plane
    z_body = ``z_plane``. Returns (ddx m, ddy m, ddyaw rad) per metre of extra body heave
    (down) between the pings: the fitted motion is ``truth + J·dz`` to first order. By finite
    differences: the t1 echoes moved as that heave moves them, put back on the plane and
    refitted. A tilted fan reads a descent away from the ice above as a backward step (the
    ranges grow); the fusion takes it out with the camera's heave.
    """
    R_bs, t_bs = T_body_sensor[:3, :3], T_body_sensor[:3, 3]
    Qb = np.column_stack([Q, np.full(len(Q), z_plane)])
    Qb[:, 2] -= _HEAVE_STEP_M  # the same points seen from a body moved down by the step
    Qh = _on_plane((Qb - t_bs) @ R_bs, z_plane, T_body_sensor)
    base = sensor_to_body_2d(*kabsch(P, Q), np.eye(4))
    moved = sensor_to_body_2d(*kabsch(P, Qh), np.eye(4))
    dyaw = (moved[2] - base[2] + math.pi) % (2 * math.pi) - math.pi
    h = _HEAVE_STEP_M
    return ((moved[0] - base[0]) / h, (moved[1] - base[1]) / h, dyaw / h)
