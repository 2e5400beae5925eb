"""Sonar frame-to-frame motion (x, y, yaw): paper Sec. IV, Eq. 5, refs [11], [12], [14].

Per ping: speckle-robust preprocessing (normalise, optional log, median blur, CLAHE, Gaussian),
resampling of the polar image (rows = range bins, cols = beams) onto a Cartesian grid of the
sonar's horizontal plane (x forward = up the image, y starboard = right). Per pair: Shi–Tomasi
corners on ping t0, pyramidal Lucas–Kanade to ping t1 with a forward–backward check, points in
metres, RANSAC over the 3-point rigid model (SVD), least-squares refit on the inliers.

Signs: the fitted ``(R, t)`` maps a static point's coordinates at t0 to those at t1
(``p1 = R p0 + t``); the sonar's own motion, the pose of the sonar at t1 seen from t0, is its
inverse. The mount ``T_body_sensor`` then carries it to the body frame at t0 (docs/design.md):
only the mount's heading, handedness and horizontal lever arm enter (the paper's x, y, yaw
model treats the sonar plane as the vehicle's horizontal plane).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from uwfuse.estimate.config import SonarConfig
from uwfuse.estimate.rigid2d import kabsch, ransac_rigid2d
from uwfuse.estimate.sonar_aid import PairTracks, plane_points, range_bearing
from uwfuse.io.frames import SonarFrame, SonarGeometry

#: full width at half maximum of a Gaussian, in standard deviations (2 √(2 ln 2))
FWHM_PER_SIGMA = 2.0 * math.sqrt(2.0 * math.log(2.0))


@dataclass(frozen=True)
class SonarMotion:
    """Motion of one ping pair in the body frame at t0: ``dx``, ``dy`` (m), ``dyaw`` (rad).

    ``inliers`` = matches consistent with the one rigid motion (0 = failed, motion NaN);
    ``matches`` = tracked corners offered to RANSAC; ``heave``: (ddx, ddy m, ddyaw rad) per
    metre of body heave between the pings (:func:`heave_sensitivity`; empty where not
    computed: sonar-plane views and failed pairs).
    """

    t0_ns: int
    t1_ns: int
    dx: float
    dy: float
    dyaw: float
    inliers: int
    matches: int = 0
    heave: tuple[float, ...] = ()

    @staticmethod
    def failed(t0_ns: int, t1_ns: int, matches: int = 0) -> SonarMotion:
        return SonarMotion(t0_ns, t1_ns, math.nan, math.nan, math.nan, 0, matches)


@dataclass(frozen=True)
class TrackingView:
    """A preprocessed ping on the Cartesian tracking grid.

    Pixel (u, v) ↔ sonar-plane metres: ``x = (v0 − v)·s``, ``y = (u − u0)·s``.
    """

    image: np.ndarray  # uint8
    mask: np.ndarray  # uint8, 255 where corners may be detected / tracks may land
    origin: tuple[float, float]  # (u0, v0)
    m_per_px: float
    #: "sensor": metres in the sonar's own plane (the mount still applies); "body": metres on
    #: the imaged surface in the body's horizontal axes (already in the body frame)
    frame: str = "sensor"
    #: body-frame z of that surface plane, m ("body" views only)
    z_plane: float = math.nan


def to_uint8(img: np.ndarray, log_scale: bool = False) -> np.ndarray:
    """Intensities of any dtype → uint8: uint8 as is; others (after optional log1p) scaled so
    the 99.5th percentile of the non-zero samples maps to 255."""
    if img.dtype == np.uint8 and not log_scale:
        return img
    a = img.astype(np.float32)
    if log_scale:
        a = np.log1p(np.maximum(a, 0.0))
    nz = a[a > 0]
    hi = float(np.percentile(nz, 99.5)) if nz.size else 0.0
    if hi <= 0:
        return np.zeros(img.shape, np.uint8)
    return np.clip(a * (255.0 / hi), 0, 255).astype(np.uint8)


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


def sensor_to_body_2d(R: np.ndarray, t: np.ndarray, T_body_sensor: np.ndarray):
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
    """Stateless per pair (apart from cached resampling maps); one instance per stream."""

    def __init__(self, cfg: SonarConfig):
        self.cfg = cfg
        self._maps: dict[int, tuple] = {}
        self._clahe = (
            cv2.createCLAHE(clipLimit=cfg.clahe_clip, tileGridSize=(8, 8))
            if cfg.clahe_clip > 0
            else None
        )
        k = 2 * cfg.border_margin_px + 1
        self._erode = (
            cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
            if cfg.border_margin_px > 0
            else None
        )

    # ---------------------------------------------------------------- preprocessing
    def _polar_maps(self, g: SonarGeometry) -> tuple:
        key = id(g)
        hit = self._maps.get(key)
        if hit is not None and hit[0] is g:
            return hit[1]
        r, b = np.asarray(g.ranges_m, float), np.asarray(g.bearings_rad, float)
        bmax = float(np.max(np.abs(b)))
        ymax = r[-1] * math.sin(min(bmax, math.pi / 2))
        xmin = min(r[0] * math.cos(min(bmax, math.pi)), r[-1] * math.cos(min(bmax, math.pi)), r[0])
        x, y, origin, res = self._grid(r, xmin, r[-1], -ymax, ymax)
        rr = np.hypot(x, y)
        bb = np.arctan2(y, x)
        valid = (rr >= r[0]) & (rr <= r[-1]) & (bb >= b[0]) & (bb <= b[-1])
        return self._cache_maps(key, g, r, b, rr, bb, valid, origin, res, keep=8)

    def _grid(self, r: np.ndarray, x0: float, x1: float, y0: float, y1: float) -> tuple:
        """The tracking grid over x ∈ [x0, x1] (up the image), y ∈ [y0, y1] (right) at the range
        bins' spacing ``r`` (or the configured resolution), coarsened to at most
        ``max_image_px`` cells along the longer side: (x, y) metres per cell, the origin
        (u0, v0) in pixels, and m/px."""
        res = self.cfg.resolution_m or (float(np.median(np.diff(r))) if len(r) > 1 else 0.05)
        span = max(x1 - x0, y1 - y0)
        if span / res > self.cfg.max_image_px:
            res = span / self.cfg.max_image_px
        W = int(math.ceil((y1 - y0) / res)) + 1
        H = int(math.ceil((x1 - x0) / res)) + 1
        u0, v0 = -y0 / res, x1 / res
        uu, vv = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        return (v0 - vv) * res, (uu - u0) * res, (u0, v0), res

    def _cache_maps(self, key, g, r, b, rr, bb, valid, origin, res, keep: int) -> tuple:
        """Remap tables from polar (range ``rr``, bearing ``bb`` per grid cell, on the range
        bins ``r`` and beams ``b``) with the invalid cells masked (and the mask eroded by the
        border margin); cached under ``key``, at most ``keep`` entries."""
        row = np.interp(rr, r, np.arange(len(r), dtype=float))
        col = np.interp(bb, b, np.arange(len(b), dtype=float))
        row[~valid] = -10
        col[~valid] = -10
        m1, m2 = cv2.convertMaps(col.astype(np.float32), row.astype(np.float32), cv2.CV_16SC2)
        mask = valid.astype(np.uint8) * 255
        if self._erode is not None:
            mask = cv2.erode(mask, self._erode)
        out = (m1, m2, mask, origin, res)
        self._maps[key] = (g, out)
        if len(self._maps) > keep:
            self._maps.pop(next(iter(self._maps)))
        return out

    def _filter(self, img8: np.ndarray) -> np.ndarray:
        c = self.cfg
        if c.median_kernel > 1:
            img8 = cv2.medianBlur(img8, c.median_kernel)
        return img8

    def despeckle_sigmas(self, g: SonarGeometry) -> tuple[float, float] | None:
        """σ of the despeckle Gaussian (across beams, along range bins) for pings of ``g``:
        the configured beam width's FWHM in beams at the median beam spacing, and the range
        σ (at least 0.01: OpenCV reads 0 as "from σx"); None where it is off."""
        c = self.cfg
        b = np.asarray(g.bearings_rad, float)
        spacing = float(np.median(np.abs(np.diff(b)))) if len(b) > 1 else 0.0
        if c.speckle_beam_fwhm_deg <= 0 or spacing <= 0:
            return None
        sigma_beams = math.radians(c.speckle_beam_fwhm_deg) / FWHM_PER_SIGMA / spacing
        return sigma_beams, max(c.speckle_range_sigma_bins, 0.01)

    def _despeckle(
        self, img8: np.ndarray, g: SonarGeometry, median: np.ndarray | None = None
    ) -> np.ndarray:
        """The polar ping (uint8) smoothed against speckle for tracking: the Gaussian of
        :meth:`despeckle_sigmas`; where it is off, the median kernel (``median``: that image
        already filtered)."""
        sig = self.despeckle_sigmas(g)
        if sig is None:
            return self._filter(img8) if median is None else median
        return cv2.GaussianBlur(img8, (0, 0), sigmaX=sig[0], sigmaY=sig[1])

    def _post(self, img8: np.ndarray) -> np.ndarray:
        c = self.cfg
        if self._clahe is not None:
            img8 = self._clahe.apply(img8)
        if c.gaussian_sigma_px > 0:
            img8 = cv2.GaussianBlur(img8, (0, 0), c.gaussian_sigma_px)
        if c.flatfield_sigma_px > 0:
            img8 = flat_field_masked(img8, c.flatfield_sigma_px)
        return img8

    def view(self, frame: SonarFrame) -> TrackingView:
        """Preprocess one ping onto the Cartesian tracking grid."""
        g = frame.geometry
        raw8 = to_uint8(np.asarray(frame.image), self.cfg.log_scale)
        if g.is_cartesian:
            img8 = self._filter(raw8)
            mask = ((img8 > 0).astype(np.uint8)) * 255
            if self._erode is not None:
                mask = cv2.erode(mask, self._erode)
            return TrackingView(
                self._post(img8), mask, tuple(g.cartesian_origin_px), float(g.cartesian_m_per_px)
            )
        side = self._surface_side(g)
        med8 = None
        if side != 0:
            med8 = self._filter(raw8)  # the leading edge reads the median-filtered ping
            z = self._surface_z(med8, g, side)
            m1, m2, mask, origin, res = self._surface_maps(g, z)
            frame = "body"
        else:
            m1, m2, mask, origin, res = self._polar_maps(g)
            frame = "sensor"
        cart = cv2.remap(
            self._despeckle(raw8, g, med8),
            m1,
            m2,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        z_plane = z if side != 0 else math.nan
        return TrackingView(self._post(cart), mask, origin, res, frame, z_plane)

    # ---------------------------------------------------------------- surface projection
    def _surface_side(self, g: SonarGeometry) -> int:
        """−1: project onto a surface above (z_body < 0), +1: below, 0: the sonar's own plane."""
        mode = self.cfg.projection
        if mode == "sensor_plane":
            return 0
        if mode == "surface_above":
            return -1
        if mode == "surface_below":
            return 1
        dz = float(g.T_body_sensor[2, 0])  # body z of the centre beam (sonar x axis)
        if abs(dz) < math.sin(math.radians(self.cfg.auto_tilt_deg)):
            return 0
        return -1 if dz < 0 else 1

    def _surface_z(self, img8: np.ndarray, g: SonarGeometry, side: int) -> float:
        """Body-frame z of the imaged surface plane (m): from the config, or from the ping's
        leading edge (the first range where the beam-averaged level rises past
        ``leading_edge_fraction`` of the way from the near-range floor to its peak), taken as
        the range at which the outer edge of the vertical aperture meets the surface."""
        c = self.cfg
        T = g.T_body_sensor
        if c.surface_distance_m > 0:
            return side * c.surface_distance_m
        prof = cv2.GaussianBlur(img8.astype(np.float32).mean(axis=1).reshape(-1, 1), (1, 0), 3)
        prof = prof.ravel()
        n = len(prof)
        floor = float(np.median(prof[: max(3, n // 20)]))
        peak = float(prof.max())
        r = np.asarray(g.ranges_m, float)
        e = g.vertical_aperture_rad / 2.0
        d_s = np.array([math.cos(e), 0.0, side * math.sin(e)])  # outer aperture edge
        d_b = T[:3, :3] @ d_s
        if peak - floor < 5.0 or abs(d_b[2]) < 1e-3:
            k = n // 2
        else:
            k = int(np.argmax(prof >= floor + c.leading_edge_fraction * (peak - floor)))
        z = float(T[2, 3] + r[k] * d_b[2])
        return round(z / 0.05) * 0.05  # quantised: cached maps

    def _surface_maps(self, g: SonarGeometry, z_plane: float) -> tuple:
        """Remap tables from the polar ping to a grid on the plane z_body = ``z_plane``
        (body x forward = up the image, y starboard = right); cells outside the beams'
        range, bearing or vertical aperture are masked."""
        key = (id(g), z_plane)
        hit = self._maps.get(key)
        if hit is not None and hit[0] is g:
            return hit[1]
        r, b = np.asarray(g.ranges_m, float), np.asarray(g.bearings_rad, float)
        T = g.T_body_sensor
        half = float(np.max(np.abs(b)))
        yext = r[-1] * math.sin(min(half, math.pi / 2)) + 1.0
        xb, yb, origin, res = self._grid(
            r, T[0, 3] - 1.0, T[0, 3] + r[-1], T[1, 3] - yext, T[1, 3] + yext
        )
        P = np.stack([xb - T[0, 3], yb - T[1, 3], np.full_like(xb, z_plane - T[2, 3])], axis=-1)
        ps = P @ T[:3, :3]  # Rᵀ (p − t), row-wise
        rr = np.linalg.norm(ps, axis=-1)
        bb = np.arctan2(ps[..., 1], ps[..., 0])
        ee = np.arctan2(-ps[..., 2], np.hypot(ps[..., 0], ps[..., 1]))
        valid = (rr >= r[0]) & (rr <= r[-1]) & (bb >= b[0]) & (bb <= b[-1])
        valid &= np.abs(ee) <= g.vertical_aperture_rad / 2.0 + 1e-9
        return self._cache_maps(key, g, r, b, rr, bb, valid, origin, res, keep=24)

    # ---------------------------------------------------------------- tracking
    def match(
        self, a: TrackingView, b: TrackingView, guess: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Corners of ``a`` tracked into ``b``: (N, 2) pixel positions in each (FB-checked).
        ``guess``: 3×3 point motion in ``a``'s metres where the corners are expected to have
        gone (LK starts there instead of at no motion)."""
        c = self.cfg
        p0 = cv2.goodFeaturesToTrack(
            a.image,
            maxCorners=c.corners.max_corners,
            qualityLevel=c.corners.quality_level,
            minDistance=c.corners.min_distance_px,
            mask=a.mask,
            blockSize=c.corners.block_size,
        )
        if p0 is None or len(p0) < 3:
            return np.zeros((0, 2)), np.zeros((0, 2))
        p0 = p0.reshape(-1, 2)
        p1 = None
        if guess is not None:
            P = pixels_to_metres(p0.astype(np.float64), a)
            p1 = metres_to_pixels(P @ guess[:2, :2].T + guess[:2, 2], b)
        return track_lk(a.image, b.image, p0, c.flow, b.mask, p1)

    def estimate_pair(
        self,
        f0: SonarFrame,
        f1: SonarFrame,
        v0: TrackingView | None = None,
        v1: TrackingView | None = None,
        prior: SonarMotion | None = None,
    ) -> SonarMotion:
        """Body-frame motion from ping ``f0`` to ping ``f1`` (Eq. 5).

        ``prior``: a recent pair's motion (not failed); LK then starts from where that motion,
        at the same velocity, puts the corners (a turn of several degrees a ping moves the far
        range by more than LK's pyramid reaches from no motion)."""
        return self.estimate_pair_tracks(f0, f1, v0, v1, prior)[0]

    def estimate_pair_tracks(
        self,
        f0: SonarFrame,
        f1: SonarFrame,
        v0: TrackingView | None = None,
        v1: TrackingView | None = None,
        prior: SonarMotion | None = None,
    ) -> tuple[SonarMotion, PairTracks | None]:
        """As :meth:`estimate_pair`, with the inlier tracks in range/bearing where the pings
        were projected on the imaged surface (for the camera's aid,
        :mod:`uwfuse.estimate.sonar_aid`; None for sonar-plane views and failed pairs)."""
        c = self.cfg
        v0 = v0 or self.view(f0)
        v1 = v1 or self.view(f1)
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
        fit = ransac_rigid2d(P, Q, thr, c.ransac_iterations, seed=c.seed + (f0.t_ns % 1_000_003))
        if fit is None or fit.n_inliers < c.min_inliers:
            return SonarMotion.failed(f0.t_ns, f1.t_ns, n), None
        dx, dy, dyaw = sensor_to_body_2d(fit.R, fit.t, T_mount)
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


def flat_field_masked(img8: np.ndarray, sigma_px: float) -> np.ndarray:
    """Divide by the local mean (normalised Gaussian convolution over the non-zero fan, so
    the fan's border does not darken it), uint8 around 128; outside the fan stays 0.

    The range and grazing-angle dependence of the echo level (leading edge, fall-off) is fixed
    in the sonar frame while the surface texture moves through it: LK on the raw image is
    pulled towards zero motion by ∇(level)·flow. Dividing by the local mean removes it."""
    f = img8.astype(np.float32)
    m = (img8 > 0).astype(np.float32)
    num = cv2.GaussianBlur(f, (0, 0), sigma_px)
    den = cv2.GaussianBlur(m, (0, 0), sigma_px)
    mean = num / np.maximum(den, 1e-3) + 1.0
    r = (f + 1.0) / mean
    out = np.clip(128.0 + (r - 1.0) * 128.0, 1, 255)
    return np.where(m > 0, out, 0).astype(np.uint8)


def pixels_to_metres(q: np.ndarray, v: TrackingView) -> np.ndarray:
    """(N, 2) pixel (u, v) → (N, 2) sonar-plane (x forward, y starboard) metres."""
    u0, v0 = v.origin
    s = v.m_per_px
    return np.stack([(v0 - q[:, 1]) * s, (q[:, 0] - u0) * s], axis=1)


def metres_to_pixels(P: np.ndarray, v: TrackingView) -> np.ndarray:
    """Inverse of :func:`pixels_to_metres`: (N, 2) metres → (N, 2) pixel (u, v)."""
    u0, v0 = v.origin
    s = v.m_per_px
    return np.stack([u0 + P[:, 1] / s, v0 - P[:, 0] / s], axis=1)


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


def track_lk(
    img0: np.ndarray,
    img1: np.ndarray,
    p0: np.ndarray,
    flow,
    mask1: np.ndarray | None = None,
    p1_init: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Pyramidal LK ``img0 → img1`` and back; keep points whose round trip returns within
    ``flow.fb_threshold_px`` and (if given) that land inside ``mask1``. ``p1_init``: where
    to start looking in ``img1`` (default: where they were)."""
    good, p1 = track_lk_status(img0, img1, p0, flow, mask1, p1_init)
    return p0[good], p1[good]


def track_lk_status(
    img0, img1, p0, flow, mask1=None, p1_init=None
) -> tuple[np.ndarray, np.ndarray]:
    """As :func:`track_lk` but returns (good mask (N,), p1 (N, 2)) for all input points; good
    points also land inside ``img1``."""
    p0 = np.ascontiguousarray(p0, dtype=np.float32).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, flow.max_iterations, flow.epsilon)
    win = (flow.window_px, flow.window_px)
    if p1_init is None:
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(
            img0, img1, p0, None, winSize=win, maxLevel=flow.max_level, criteria=crit
        )
    else:  # forward from the guess; the way back starts where the forward pass ended
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(
            img0, img1, p0, np.ascontiguousarray(p1_init, dtype=np.float32).reshape(-1, 1, 2),
            winSize=win, maxLevel=flow.max_level, criteria=crit,
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
        )  # fmt: skip
    p0b, st2, _ = cv2.calcOpticalFlowPyrLK(
        img1, img0, p1, None, winSize=win, maxLevel=flow.max_level, criteria=crit
    )
    p0f, p1f = p0.reshape(-1, 2), p1.reshape(-1, 2)
    fb = np.linalg.norm(p0b.reshape(-1, 2) - p0f, axis=1)
    good = (st1.ravel() == 1) & (st2.ravel() == 1) & (fb < flow.fb_threshold_px)
    h, w = img1.shape[:2]
    good &= (p1f[:, 0] >= 0) & (p1f[:, 0] <= w - 1) & (p1f[:, 1] >= 0) & (p1f[:, 1] <= h - 1)
    if mask1 is not None:  # (the shape of img1)
        ui = np.clip(np.rint(p1f[:, 0]).astype(int), 0, w - 1)
        vi = np.clip(np.rint(p1f[:, 1]).astype(int), 0, h - 1)
        good &= mask1[vi, ui] > 0
    return good, p1f.astype(np.float64)
