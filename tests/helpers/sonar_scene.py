"""Sonar images with known rigid motions: fan images (real ARIS ones where ../shared has them,
seeded synthetic ones always) moved by (dx, dy, yaw) and resampled to polar pings, for sonar
tests."""

from __future__ import annotations

import math
from typing import NamedTuple

import cv2
import numpy as np
import pytest

from tests.helpers.data import shared_data_exists, shared_data_path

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


ARIS_FRAMES = 12  # ../shared/data/aris_fan/marine-debris-aris3k-{0..11}.png


def _aris_parts(k: int) -> tuple[str, str]:
    return ("aris_fan", f"marine-debris-aris3k-{k}.png")


class FanSource(NamedTuple):
    """One fan image: ``kind`` "aris" (frame ``index`` of ../shared/data/aris_fan) or
    "synthetic" (:func:`synthetic_fan` of seed ``index``); ``str``: ``aris3``, ``synthetic0``."""

    kind: str
    index: int

    def __str__(self) -> str:
        return f"{self.kind}{self.index}"


def fan_sources(aris: range | list[int], synthetic: range | list[int]) -> list:
    """pytest parameters for fan-image tests: the ARIS frames ``aris`` that ../shared holds
    (decided at collection time: absent frames are not collected, not skipped), then the
    synthetic fans of the seeds ``synthetic``; each with its ``str`` as the test id."""
    cases = [FanSource("aris", k) for k in aris if shared_data_exists(*_aris_parts(k))]
    cases += [FanSource("synthetic", s) for s in synthetic]
    return [pytest.param(c, id=str(c)) for c in cases]


def fan_image(source: FanSource) -> np.ndarray:
    """The fan image (grey uint8, 480 × 320) ``source`` names."""
    if source.kind == "aris":
        p = shared_data_path(*_aris_parts(source.index))
        return cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    if source.kind == "synthetic":
        return synthetic_fan(source.index)
    raise ValueError(f"unknown fan source {source.kind!r}")


def synthetic_floor(seed: int = 0, shape: tuple[int, int] = (480, 320)) -> np.ndarray:
    """A made-up sonar texture filling the image (grey uint8, ≥ 1 everywhere): a log-normal
    floor with structure from 1 to 16 px (Gaussian-smoothed noise octaves), multiplicative
    speckle of 8 looks, and seeded bright returns of 1–6 px radius (debris, rocks); a scene
    to move and resample, for tests that need motion rather than a real sonar's look."""
    rng = np.random.default_rng(seed)
    tex = np.zeros(shape, np.float32)
    for sigma in (1.0, 2.0, 4.0, 8.0, 16.0):
        n = cv2.GaussianBlur(rng.standard_normal(shape).astype(np.float32), (0, 0), sigma)
        tex += n / n.std()
    img = 60.0 * np.exp(0.12 * tex) * rng.gamma(8.0, 1.0 / 8.0, shape).astype(np.float32)
    for _ in range(60):
        r = rng.uniform(1.0, 6.0)
        v, u = rng.uniform(0, shape[0]), rng.uniform(0, shape[1])
        cv2.circle(img, (int(u), int(v)), int(round(r)), float(rng.uniform(100, 250)), -1)
    img = cv2.GaussianBlur(img, (0, 0), 1.0)
    return np.clip(img, 1, 255).astype(np.uint8)


def fan_mask(shape: tuple[int, int] = (480, 320)) -> np.ndarray:
    """Where an ARIS-like fan holds echoes (bool): 1.0–5.3 m and ±15° about the apex
    (U0, V0) at S m/px; black outside, as in the ARIS fan images."""
    v, u = np.indices(shape, dtype=np.float64)
    x, y = (V0 - v) * S, (u - U0) * S
    r, b = np.hypot(x, y), np.degrees(np.arctan2(y, x))
    return (r >= 1.0) & (r <= 5.3) & (np.abs(b) <= 15.0)


def synthetic_fan(seed: int = 0, shape: tuple[int, int] = (480, 320)) -> np.ndarray:
    """:func:`synthetic_floor` seen through :func:`fan_mask`: a fan image shaped as the ARIS
    ones (grey uint8, 0 outside the fan)."""
    return np.where(fan_mask(shape), synthetic_floor(seed, shape), 0).astype(np.uint8)


def polar_from_scene(scene: np.ndarray, ranges: np.ndarray, bearings: np.ndarray) -> np.ndarray:
    """Sample a Cartesian scene (pixel → metres as the ARIS fan) on a polar (range, beam) grid."""
    rr, bb = np.meshgrid(ranges, bearings, indexing="ij")
    x, y = rr * np.cos(bb), rr * np.sin(bb)
    u = y / S + U0
    v = V0 - x / S
    return cv2.remap(scene, u.astype(np.float32), v.astype(np.float32), cv2.INTER_LINEAR)
