"""Camera frame-to-frame motion (roll, pitch, yaw + unit translation): paper Sec. IV, Eq. 4,
refs [12], [13].

Corners (Shi–Tomasi) are tracked from frame to frame with pyramidal LK and a forward–backward
check; tracks are kept and corners re-detected only when fewer than ``redetect_below`` survive
(and at every ``reset_period_s`` boundary of stream time, which makes the result independent of
how ``--workers`` split the stream). Per pair, the tracked points are undistorted to
normalised coordinates, Nistér's 5-point algorithm runs in RANSAC (``cv2.findEssentialMat``;
by default OpenCV's USAC "accurate" variant: 5-point minimal samples plus local optimisation,
which on rendered pairs halves the rotation error of plain RANSAC) and ``cv2.recoverPose``
picks the (R, t) with points in front of both cameras.

Signs: OpenCV's ``(R, t)`` maps points from camera-0 to camera-1 coordinates
(``X1 = R X0 + t``): "points move". The camera's motion, the pose of camera 1 in camera 0, is the
inverse: ``R_c = Rᵀ``, ``t_c = −Rᵀ t``. Through the mount ``T_body_sensor = (R_bc, t_bc)``:
``R_b = R_bc R_c R_bcᵀ`` and ``t_b = R_bc t_c + (I − R_b) t_bc``; only the direction of ``t_c``
is known, so the lever-arm term (second order in the rotation) is dropped and
``u = R_bc t_c / |t_c|``. Output: Z-Y-X roll/pitch/yaw of ``R_b`` and ``u``, body frame at t0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from uwfuse.estimate.config import CameraConfig
from uwfuse.estimate.sonar import track_lk_status
from uwfuse.geometry import matrix_to_rpy
from uwfuse.io.frames import CameraFrame, CameraInfo

METHODS = {"usac_accurate": "USAC_ACCURATE", "ransac": "RANSAC", "magsac": "USAC_MAGSAC"}


@dataclass(frozen=True)
class CameraMotion:
    """One camera pair: ``u`` unit direction (3,), ``drpy`` (3,) rad, body frame at t0.
    ``inliers`` 0 = failed (NaN motion); ``tracks`` = matches offered to RANSAC."""

    t0_ns: int
    t1_ns: int
    u: tuple[float, float, float]
    drpy: tuple[float, float, float]
    inliers: int
    tracks: int = 0

    @staticmethod
    def failed(t0_ns: int, t1_ns: int, tracks: int = 0) -> CameraMotion:
        nan3 = (math.nan, math.nan, math.nan)
        return CameraMotion(t0_ns, t1_ns, nan3, nan3, 0, tracks)


def to_gray8(img: np.ndarray) -> np.ndarray:
    """Camera image → uint8 gray. uint16 is shifted right by its used bit depth beyond 8
    (per frame, from the frame's maximum), floats are scaled from [0, 1]."""
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.dtype == np.uint8:
        return img
    if img.dtype == np.uint16:
        shift = max(0, int(img.max()).bit_length() - 8)
        return (img >> shift).astype(np.uint8)
    return np.clip(img.astype(np.float32) * 255.0, 0, 255).astype(np.uint8)


def camera_to_body(R: np.ndarray, t: np.ndarray, T_body_sensor: np.ndarray):
    """OpenCV ``recoverPose`` (R, t) ("points move", camera 0 → 1) → body-frame
    (unit direction u (3,), rotation R_b (3, 3)) of the pose of t1 seen from t0."""
    R_bc = T_body_sensor[:3, :3]
    R_c = R.T
    t_c = -R.T @ np.asarray(t, dtype=float).reshape(3)
    R_b = R_bc @ R_c @ R_bc.T
    u = R_bc @ t_c
    n = np.linalg.norm(u)
    return (u / n if n > 0 else u), R_b


class CameraTracker:
    """Feed frames in time order with :meth:`step`; each call after the first returns the
    motion of the pair (previous frame, this frame)."""

    def __init__(self, cfg: CameraConfig, info: CameraInfo):
        self.cfg = cfg
        self.info = info
        k = cfg.downscale
        K = np.asarray(info.K, dtype=float).copy()
        if k > 1:  # INTER_AREA downscale: pixel centres map as c' = (c + 0.5) / k - 0.5
            K[0, 0] /= k
            K[1, 1] /= k
            K[0, 2] = (K[0, 2] + 0.5) / k - 0.5
            K[1, 2] = (K[1, 2] + 0.5) / k - 0.5
        self.K = K
        self.D = np.asarray(info.D, dtype=float)
        self.f = float(0.5 * (K[0, 0] + K[1, 1]))
        self.period_ns = int(round(cfg.reset_period_s * 1e9))
        self.reset()

    def reset(self) -> None:
        self.prev: np.ndarray | None = None
        self.prev_t: int | None = None
        self.pts = np.zeros((0, 2), dtype=np.float32)
        self._bucket_prev: int | None = None

    def _prepare(self, img: np.ndarray) -> np.ndarray:
        g = to_gray8(np.asarray(img))
        if self.cfg.downscale > 1:
            k = self.cfg.downscale
            g = cv2.resize(g, (g.shape[1] // k, g.shape[0] // k), interpolation=cv2.INTER_AREA)
        return g

    def _detect(self, img: np.ndarray) -> None:
        c = self.cfg.corners
        want = c.max_corners - len(self.pts)
        if want <= 0:
            return
        mask = np.full(img.shape, 255, np.uint8)
        r = max(1, int(round(c.min_distance_px)))
        for x, y in np.rint(self.pts).astype(int):
            cv2.circle(mask, (int(x), int(y)), r, 0, -1)
        new = cv2.goodFeaturesToTrack(
            img,
            maxCorners=want,
            qualityLevel=c.quality_level,
            minDistance=c.min_distance_px,
            mask=mask,
            blockSize=c.block_size,
        )
        if new is not None:
            self.pts = np.vstack([self.pts, new.reshape(-1, 2).astype(np.float32)])

    def step(self, frame: CameraFrame) -> CameraMotion | None:
        img = self._prepare(frame.image)
        if self.prev is None:
            self.prev, self.prev_t = img, frame.t_ns
            return None
        t0, t1 = self.prev_t, frame.t_ns
        if self.prev_t // self.period_ns != self._bucket_prev:
            # first pair of a new reset period: start from fresh corners on frame t0
            self.pts = np.zeros((0, 2), dtype=np.float32)
        self._bucket_prev = self.prev_t // self.period_ns
        if len(self.pts) < self.cfg.redetect_below:
            self._detect(self.prev)
        result, keep_pts = self._pair(self.prev, img, t0, t1)
        self.pts = keep_pts
        self.prev, self.prev_t = img, t1
        return result

    def _pair(self, img0, img1, t0, t1) -> tuple[CameraMotion, np.ndarray]:
        c = self.cfg
        if len(self.pts) < 5:
            return CameraMotion.failed(t0, t1, len(self.pts)), np.zeros((0, 2), np.float32)
        good, p1 = track_lk_status(img0, img1, self.pts, c.flow)
        h, w = img1.shape
        good &= (p1[:, 0] >= 0) & (p1[:, 0] <= w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= h - 1)
        a = self.pts[good].astype(np.float64)
        b = p1[good]
        n = len(a)
        if n < c.min_inliers:
            return CameraMotion.failed(t0, t1, n), b.astype(np.float32)
        flow = np.median(np.linalg.norm(b - a, axis=1))
        if flow < c.min_parallax_px:
            return CameraMotion.failed(t0, t1, n), b.astype(np.float32)
        na = cv2.undistortPoints(a.reshape(-1, 1, 2), self.K, self.D).reshape(-1, 2)
        nb = cv2.undistortPoints(b.reshape(-1, 1, 2), self.K, self.D).reshape(-1, 2)
        E, mask = cv2.findEssentialMat(
            na,
            nb,
            np.eye(3),
            method=getattr(cv2, METHODS[c.method]),
            prob=c.ransac_confidence,
            threshold=c.ransac_threshold_px / self.f,
        )
        if E is None or E.shape != (3, 3) or mask is None:
            return CameraMotion.failed(t0, t1, n), b.astype(np.float32)
        # distanceThresh in baselines: the default 50 rejects every point of a 1.7 cm step
        ninl, R, t, _, _ = cv2.recoverPose(
            E, na, nb, np.eye(3), distanceThresh=c.max_depth_baselines, mask=mask.copy()
        )
        keep = mask.ravel() > 0
        tracks_next = b[keep].astype(np.float32)
        if ninl < c.min_inliers:
            return CameraMotion.failed(t0, t1, n), tracks_next
        u, R_b = camera_to_body(R, t, self.info.T_body_sensor)
        rpy = matrix_to_rpy(R_b)
        return CameraMotion(
            t0, t1, tuple(map(float, u)), tuple(map(float, rpy)), int(ninl), n
        ), tracks_next
