"""Sonar ping preprocessing for tracking (paper Sec. IV, refs [11], [14]): a ping of any
dtype → a uint8 tracking image on a Cartesian grid, with its mask and pixel ↔ metre map.

Per ping: speckle-robust preprocessing (normalise, optional log, median blur or a despeckle
Gaussian of the beam width, CLAHE, Gaussian, flat-field), resampling of the polar image
(rows = range bins, cols = beams) onto a Cartesian grid of the sonar's horizontal plane
(x forward = up the image, y starboard = right), or, for a tilted fan, onto the imaged
surface's level plane in body axes (the plane's height from the ping's leading edge).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from uwfuse.estimate.config import SonarConfig
from uwfuse.io.frames import SonarFrame, SonarGeometry

#: full width at half maximum of a Gaussian, in standard deviations (2 √(2 ln 2))
FWHM_PER_SIGMA = 2.0 * math.sqrt(2.0 * math.log(2.0))
#: the tracking image is divided by its local mean, a Gaussian of this σ (px of the tracking
#: image): removes the sensor-fixed range/grazing level that biases LK towards zero motion
FLATFIELD_SIGMA_PX = 10.0
#: longest side of the Cartesian tracking image, px (coarser cells than the range bins beyond)
MAX_IMAGE_PX = 1000
#: pixels eroded from the fan mask so the (sensor-fixed) fan border gives no corners
BORDER_MARGIN_PX = 12
#: projection "auto" places pixels on the imaged surface when the fan centre is tilted more
#: than this from the sonar's own plane, deg
AUTO_TILT_DEG = 3.0
#: the leading edge of a ping: where its beam-averaged level has risen this fraction of the
#: way from the near-range floor to the peak
LEADING_EDGE_FRACTION = 0.5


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


class SonarPreprocessor:
    """Pings → :class:`TrackingView`; caches the resampling maps (one instance per stream)."""

    def __init__(self, cfg: SonarConfig):
        self.cfg = cfg
        self._maps: dict = {}  # key → (geometry, maps)
        k = 2 * BORDER_MARGIN_PX + 1
        self._erode = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))

    def polar_maps(self, g: SonarGeometry) -> tuple:
        """Remap tables of ``g``'s polar pings onto the sonar-plane grid (:meth:`_cache_maps`):
        (map1, map2, mask uint8, origin (u0, v0) px, m/px)."""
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
        bins' spacing ``r``, coarsened to at most ``MAX_IMAGE_PX`` cells along the longer side:
        (x, y) metres per cell, the origin (u0, v0) in pixels, and m/px."""
        res = float(np.median(np.diff(r))) if len(r) > 1 else 0.05
        span = max(x1 - x0, y1 - y0)
        if span / res > MAX_IMAGE_PX:
            res = span / MAX_IMAGE_PX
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

    def median_filter(self, img8: np.ndarray) -> np.ndarray:
        """``img8`` median-blurred with ``median_kernel`` (as is for a kernel ≤ 1)."""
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

    def despeckle(
        self, img8: np.ndarray, g: SonarGeometry, median: np.ndarray | None = None
    ) -> np.ndarray:
        """The polar ping (uint8) smoothed against speckle for tracking: the Gaussian of
        :meth:`despeckle_sigmas`; where it is off, the median kernel (``median``: that image
        already filtered)."""
        sig = self.despeckle_sigmas(g)
        if sig is None:
            return self.median_filter(img8) if median is None else median
        return cv2.GaussianBlur(img8, (0, 0), sigmaX=sig[0], sigmaY=sig[1])

    def _post(self, img8: np.ndarray) -> np.ndarray:
        return flat_field_masked(img8, FLATFIELD_SIGMA_PX)

    def view(self, frame: SonarFrame) -> TrackingView:
        """Preprocess one ping onto the Cartesian tracking grid."""
        g = frame.geometry
        raw8 = to_uint8(np.asarray(frame.image), self.cfg.log_scale)
        if g.is_cartesian:
            img8 = self.median_filter(raw8)
            mask = ((img8 > 0).astype(np.uint8)) * 255
            if self._erode is not None:
                mask = cv2.erode(mask, self._erode)
            return TrackingView(
                self._post(img8), mask, tuple(g.cartesian_origin_px), float(g.cartesian_m_per_px)
            )
        side = self.surface_side(g)
        med8 = None
        if side != 0:
            med8 = self.median_filter(raw8)  # the leading edge reads the median-filtered ping
            z = self.surface_z(med8, g, side)
            m1, m2, mask, origin, res = self.surface_maps(g, z)
            frame = "body"
        else:
            m1, m2, mask, origin, res = self.polar_maps(g)
            frame = "sensor"
        cart = cv2.remap(
            self.despeckle(raw8, g, med8),
            m1,
            m2,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        z_plane = z if side != 0 else math.nan
        return TrackingView(self._post(cart), mask, origin, res, frame, z_plane)

    # ---------------------------------------------------------------- surface projection
    def surface_side(self, g: SonarGeometry) -> int:
        """−1: project onto a surface above (z_body < 0), +1: below, 0: the sonar's own plane."""
        mode = self.cfg.projection
        if mode == "sensor_plane":
            return 0
        if mode == "surface_above":
            return -1
        if mode == "surface_below":
            return 1
        dz = float(g.T_body_sensor[2, 0])  # body z of the centre beam (sonar x axis)
        if abs(dz) < math.sin(math.radians(AUTO_TILT_DEG)):
            return 0
        return -1 if dz < 0 else 1

    def surface_z(self, img8: np.ndarray, g: SonarGeometry, side: int) -> float:
        """Body-frame z of the imaged surface plane (m): from the config, or from the ping's
        leading edge (the first range where the beam-averaged level rises past
        ``LEADING_EDGE_FRACTION`` of the way from the near-range floor to its peak), taken as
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
            k = int(np.argmax(prof >= floor + LEADING_EDGE_FRACTION * (peak - floor)))
        z = float(T[2, 3] + r[k] * d_b[2])
        return round(z / 0.05) * 0.05  # quantised: cached maps

    def surface_maps(self, g: SonarGeometry, z_plane: float) -> tuple:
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
