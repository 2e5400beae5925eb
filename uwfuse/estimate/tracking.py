"""Feature tracking shared by the camera and sonar front ends: Shi–Tomasi corners and
pyramidal Lucas–Kanade with a forward–backward check (paper Sec. IV, refs [12], [13]).

Images are uint8, points (N, 2) pixel (u = column, v = row) positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Corners:
    """Shi–Tomasi corner parameters (``cv2.goodFeaturesToTrack``): at most ``max_corners``,
    ``quality_level`` of the strongest corner's response, ``min_distance_px`` apart, over a
    ``block_size`` px neighbourhood."""

    max_corners: int = 400
    quality_level: float = 0.01
    min_distance_px: float = 8.0
    block_size: int = 5


@dataclass(frozen=True)
class Flow:
    """Pyramidal Lucas–Kanade parameters (``cv2.calcOpticalFlowPyrLK``): a ``window_px``
    square window, ``max_level`` pyramid levels, stopping after ``max_iterations`` or a step
    below ``epsilon`` px; a track is good when it returns within ``fb_threshold_px`` of its
    start when tracked back."""

    window_px: int = 21
    max_level: int = 3
    max_iterations: int = 30
    epsilon: float = 0.01
    fb_threshold_px: float = 1.0


def detect_corners(
    img: np.ndarray, c: Corners, mask: np.ndarray | None, max_corners: int | None = None
) -> np.ndarray | None:
    """Shi–Tomasi corners of ``img`` (``cv2.goodFeaturesToTrack``) where ``mask`` is non-zero:
    (N, 1, 2) float32 pixels, or None when there are none. ``max_corners``: at most this many
    (default ``c.max_corners``)."""
    return cv2.goodFeaturesToTrack(
        img,
        maxCorners=c.max_corners if max_corners is None else max_corners,
        qualityLevel=c.quality_level,
        minDistance=c.min_distance_px,
        mask=mask,
        blockSize=c.block_size,
    )


def track_lk_status(
    img0: np.ndarray, img1: np.ndarray, p0: np.ndarray, flow: Flow,
    mask1: np.ndarray | None = None, p1_init: np.ndarray | None = None,
    back_from_start: bool = False,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Pyramidal LK ``img0 → img1`` and back from the points ``p0`` (N, 2): (good mask (N,),
    p1 (N, 2) float64 pixels). Good points return within ``flow.fb_threshold_px`` of where
    they started, land inside ``img1`` and (if given) inside ``mask1``. ``p1_init``: where to
    start looking in ``img1`` (default: where they were); the way back then starts where the
    forward pass ended, or with ``back_from_start`` at ``p0`` (for a guess beyond the
    pyramid's reach: a flow of hundreds of px)."""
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
    if back_from_start:
        p0b, st2, _ = cv2.calcOpticalFlowPyrLK(
            img1, img0, p1, p0.copy(), winSize=win, maxLevel=flow.max_level, criteria=crit,
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
        )  # fmt: skip
    else:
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


@dataclass(frozen=True)
class Guide:
    """A flow guess from descriptor matches (:func:`guess_flow`): SIFT on copies of the images
    at most ``max_width_px`` wide (``n_features`` keypoints), Lowe's ratio test at ``ratio``,
    the matches consistent with one fundamental matrix (RANSAC, ``epipolar_px`` full-size px);
    a point's guess is the median flow of its ``neighbours`` nearest matches."""

    max_width_px: int = 640
    n_features: int = 1000
    ratio: float = 0.8
    epipolar_px: float = 4.0
    neighbours: int = 7
    min_matches: int = 15


def guess_flow(img0: np.ndarray, img1: np.ndarray, p0: np.ndarray, g: Guide) -> np.ndarray | None:
    """Where the points ``p0`` (N, 2 px of ``img0``) are in ``img1``, to a few px, whatever the
    flow (rotation, scale, hundreds of px): (N, 2) float64, or None with fewer than
    ``g.min_matches`` consistent matches. Scale- and rotation-invariant descriptors find the
    flow where LK's pyramid cannot reach it; LK started from the guess gives the tracks."""
    k = max(1, int(np.ceil(img0.shape[1] / g.max_width_px)))
    if k > 1:
        size = (img0.shape[1] // k, img0.shape[0] // k)
        img0 = cv2.resize(img0, size, interpolation=cv2.INTER_AREA)
        img1 = cv2.resize(img1, size, interpolation=cv2.INTER_AREA)
    sift = cv2.SIFT_create(nfeatures=g.n_features)
    k0, d0 = sift.detectAndCompute(img0, None)
    k1, d1 = sift.detectAndCompute(img1, None)
    if d0 is None or d1 is None or len(k0) < 2 or len(k1) < 2:
        return None
    pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(d0, d1, k=2)
    ms = [m[0] for m in pairs if len(m) == 2 and m[0].distance < g.ratio * m[1].distance]
    if len(ms) < max(g.min_matches, 8):
        return None
    a = (np.array([k0[m.queryIdx].pt for m in ms]) + 0.5) * k - 0.5  # full-size px
    b = (np.array([k1[m.trainIdx].pt for m in ms]) + 0.5) * k - 0.5
    _, fm = cv2.findFundamentalMat(a, b, cv2.FM_RANSAC, g.epipolar_px, 0.999)
    if fm is None:
        return None
    keep = fm.ravel() > 0
    if keep.sum() < g.min_matches:
        return None
    a, b = a[keep], b[keep]
    p0 = np.asarray(p0, dtype=np.float64).reshape(-1, 2)
    d2 = ((p0[:, None, :] - a[None, :, :]) ** 2).sum(axis=2)
    nn = np.argsort(d2, axis=1)[:, : g.neighbours]
    return p0 + np.median((b - a)[nn], axis=1)
