"""Direct registration (ECC) of two sonar tracking views against a known rigid motion."""

from __future__ import annotations

import math

import cv2
import numpy as np

from uwfuse.estimate.sonar_dense import MAX_SHIFT_PX, ecc_refine, pixel_to_metres_matrix
from uwfuse.estimate.sonar_image import TrackingView

H, W = 300, 400


def _rot(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def _pair(R: np.ndarray, t: np.ndarray) -> tuple[TrackingView, TrackingView]:
    """A smooth random texture and the same texture after the point motion ``p1 = R p0 + t``
    (metres, 2 cm pixels), each with its fan mask."""
    rng = np.random.default_rng(7)
    img = cv2.GaussianBlur((rng.random((H, W)) * 255).astype(np.float32), (0, 0), 3)
    img = cv2.normalize(img, None, 1, 255, cv2.NORM_MINMAX).astype(np.uint8)
    mask = np.zeros((H, W), np.uint8)
    mask[20:280, 20:380] = 255
    v0 = TrackingView(img, mask, (200.0, 290.0), 0.02)
    M = pixel_to_metres_matrix(v0)
    F = np.eye(3)
    F[:2, :2], F[:2, 2] = R, t
    Wp = (np.linalg.inv(M) @ F @ M)[:2]  # the pixel motion
    img1 = cv2.warpAffine(img, Wp, (W, H), flags=cv2.INTER_LINEAR)
    mask1 = cv2.warpAffine(mask, Wp, (W, H), flags=cv2.INTER_NEAREST)
    return v0, TrackingView(img1, mask1, (200.0, 290.0), 0.02)


def test_ecc_recovers_the_motion_from_a_start_off_by_a_third_of_a_degree() -> None:
    R, t = _rot(1.0), np.array([0.15, -0.03])
    v0, v1 = _pair(R, t)
    out = ecc_refine(v0, v1, _rot(1.3), t + 0.01)
    assert out is not None
    R_e, t_e = out
    assert abs(math.degrees(math.atan2(R_e[1, 0], R_e[0, 0])) - 1.0) < 0.005
    assert np.abs(t_e - t).max() < 2e-4  # 1 % of a pixel


def test_ecc_refinement_farther_than_its_bound_is_refused() -> None:
    R, t = _rot(0.0), np.array([0.10, 0.0])
    v0, v1 = _pair(R, t)
    start = t + np.array([0.0, 0.02 * (MAX_SHIFT_PX + 2)])  # beyond the bound, in pixels
    out = ecc_refine(v0, v1, R, start)
    assert out is None
    near = ecc_refine(v0, v1, R, t + np.array([0.0, 0.02 * (MAX_SHIFT_PX - 2)]))
    assert near is not None and np.abs(near[1] - t).max() < 2e-4
