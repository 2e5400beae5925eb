"""Camera frame → the uint8 tracking image (paper Sec. IV, ref [12]): one grey channel
(:func:`uwfuse.io.images.to_gray`), narrowed to 8 bits, downscaled, flat-fielded (the
lamp's light field divided out) and blurred a little (against pixel noise, which makes LK read
short).
"""

from __future__ import annotations

import cv2
import numpy as np

from uwfuse.estimate.config import CameraConfig
from uwfuse.io.images import to_gray


def narrow_to_uint8(g: np.ndarray) -> np.ndarray:
    """One-channel image → uint8: uint8 as is; uint16 shifted right by its used bit depth
    beyond 8 (per frame, from the frame's maximum); floats scaled from [0, 1] and clipped."""
    if g.dtype == np.uint8:
        return g
    if g.dtype == np.uint16:
        shift = max(0, int(g.max()).bit_length() - 8)
        return (g >> shift).astype(np.uint8)
    return np.clip(g.astype(np.float32) * 255.0, 0, 255).astype(np.uint8)


def flat_field(g: np.ndarray, sigma_px: float) -> np.ndarray:
    """Divide out the smooth illumination: ``g / GaussianBlur(g, σ)`` mapped to uint8 around
    128 (``sigma_px`` in px; 0: ``width / 64``; negative: off, ``g`` as is).

    Under a vehicle's own lamp the lighting (cone, inverse-square fall-off, vignetting) is
    fixed in the image while the texture moves through it; LK on the raw image is then biased
    by ∇(illumination)·flow towards the bright centre, which the 5-point solver reads as
    rotation. Dividing by the local mean removes the multiplicative field."""
    if sigma_px < 0:
        return g
    s = sigma_px if sigma_px > 0 else g.shape[1] / 64.0
    f = g.astype(np.float32)
    f += 1.0
    r = np.divide(f, cv2.GaussianBlur(f, (0, 0), s), out=f)  # the same float32 arithmetic,
    r -= 1.0  # in place: 128 + (r − 1)·255
    r *= 255.0
    r += 128.0
    return np.clip(r, 0, 255, out=r).astype(np.uint8)


def presmooth_sigma(sigma_px: float, width: int) -> float | None:
    """σ (px) of the Gaussian blur of a tracking image ``width`` px wide, from
    ``presmooth_sigma_px`` (0 = width / 400, < 0 = off: None). Pixel noise makes LK read
    short of the flow; the blur takes most of that shortfall away."""
    if sigma_px < 0:
        return None
    return sigma_px if sigma_px > 0 else width / 400.0


def prepare_image(img: np.ndarray, cfg: CameraConfig) -> np.ndarray:
    """A decoded camera frame (grey, or colour as BGR; any depth) → the uint8 tracking image:
    grey, narrowed (:func:`narrow_to_uint8`), ``downscale`` × smaller (INTER_AREA), flat-fielded
    (:func:`flat_field`) and blurred (:func:`presmooth_sigma`)."""
    g = narrow_to_uint8(to_gray(np.asarray(img)))
    if cfg.downscale > 1:
        k = cfg.downscale
        g = cv2.resize(g, (g.shape[1] // k, g.shape[0] // k), interpolation=cv2.INTER_AREA)
    g = flat_field(g, cfg.flatfield_sigma_px)
    s = presmooth_sigma(cfg.presmooth_sigma_px, g.shape[1])
    return g if s is None else cv2.GaussianBlur(g, (0, 0), s)
