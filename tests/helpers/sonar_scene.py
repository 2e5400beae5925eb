"""Sonar images with known rigid motions: real ARIS fans moved by (dx, dy, yaw) and resampled to
polar pings, for sonar tests."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

S, U0, V0 = 0.01, 159.5, 560.0  # assumed ARIS fan scale (m/px) and apex (below the image)
_A = np.array([[0.0, -S], [S, 0.0]])  # pixel (u, v) → metres (x fwd, y stbd): p = A q + a
_a = np.array([V0 * S, -U0 * S])


def rot2d(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def sonar_moved(img: np.ndarray, dx: float, dy: float, yaw: float) -> np.ndarray:
    """The fan image seen after the sonar moved by (dx, dy, yaw) (pose of t1 in t0): a static
    point p0 (t0 coordinates) is at p1 = Rᵀ(p0 − t) at t1, so I1(q1) = I0(q0(p0 = R p1 + t))."""
    Ai = np.linalg.inv(_A)
    L = Ai @ rot2d(yaw) @ _A
    o = Ai @ (rot2d(yaw) @ _a + np.array([dx, dy]) - _a)
    M = np.hstack([L, o[:, None]])
    return cv2.warpAffine(
        img, M, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    )


def aris_fan(shared_data: Callable[..., Path], k: int) -> np.ndarray:
    """ARIS fan image ``k`` of ../shared/data/aris_fan, grey (the test skips without it)."""
    p = shared_data("aris_fan", f"marine-debris-aris3k-{k}.png")
    return cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)


def synthetic_fan(seed: int = 0, shape: tuple[int, int] = (480, 320)) -> np.ndarray:
    """A made-up fan image the size of the ARIS ones (grey, uint8): seeded bright returns of
    a few pixels to tens of pixels (debris, rocks) on a dim speckled floor; a texture the
    sonar front end can track, for tests that need motion rather than a real sonar's look."""
    rng = np.random.default_rng(seed)
    img = rng.gamma(2.0, 8.0, shape).astype(np.float32)  # speckled floor, mean ~16
    for _ in range(900):
        r = rng.uniform(1.0, 6.0)
        v, u = rng.uniform(0, shape[0]), rng.uniform(0, shape[1])
        cv2.circle(img, (int(u), int(v)), int(round(r)), float(rng.uniform(80, 250)), -1)
    img = cv2.GaussianBlur(img, (0, 0), 1.2)
    return np.clip(img, 0, 255).astype(np.uint8)


def polar_from_scene(scene: np.ndarray, ranges: np.ndarray, bearings: np.ndarray) -> np.ndarray:
    """Sample a Cartesian scene (pixel → metres as the ARIS fan) on a polar (range, beam) grid."""
    rr, bb = np.meshgrid(ranges, bearings, indexing="ij")
    x, y = rr * np.cos(bb), rr * np.sin(bb)
    u = y / S + U0
    v = V0 - x / S
    return cv2.remap(scene, u.astype(np.float32), v.astype(np.float32), cv2.INTER_LINEAR)
