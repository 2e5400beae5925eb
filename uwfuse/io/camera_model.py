"""The camera model: distortion models honoured, intrinsics sanity checks, undistortion.

Distortion models (``sensor_msgs/CameraInfo.distortion_model`` names): ``plumb_bob`` (OpenCV
k1, k2, p1, p2, k3) and ``rational_polynomial`` (k1, k2, p1, p2, k3, k4, k5, k6), both through
``cv2.undistortPoints``; ``equidistant`` (fisheye, k1…k4: r_d = θ(1 + k1θ² + k2θ⁴ + k3θ⁶ +
k4θ⁸)) through ``cv2.fisheye.undistortPoints``. Any other name is refused.

Sanity checks (:func:`check_intrinsics`): focal lengths must be finite and positive (always);
a horizontal field of view outside :data:`FOV_DEG`, fx/fy outside :data:`ASPECT` or a principal
point outside the image is refused unless ``[input] accept_intrinsics`` is set.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from uwfuse.errors import InputError

#: distortion model → the largest number of coefficients it takes
DISTORTION_MODELS = {"plumb_bob": 5, "rational_polynomial": 8, "equidistant": 4}
#: names some writers use for the models above
ALIASES = {"": "plumb_bob", "radtan": "plumb_bob", "fisheye": "equidistant"}
#: plausible horizontal field of view, deg (a pinhole model; a fisheye: its lower bound only)
FOV_DEG = (10.0, 170.0)
#: plausible fx / fy (square pixels give 1)
ASPECT = (0.8, 1.25)


def distortion_model(name: str | None, where: str = "") -> str:
    """The model's canonical name (:data:`DISTORTION_MODELS`); :class:`InputError` naming an
    unsupported one."""
    n = str(name or "").strip().lower()
    n = ALIASES.get(n, n)
    if n not in DISTORTION_MODELS:
        raise InputError(
            f"{where}distortion model {name!r} not supported (supported: "
            f"{', '.join(DISTORTION_MODELS)})"
        )
    return n


def horizontal_fov_deg(fx: float, width: int, model: str = "plumb_bob") -> float:
    """Horizontal field of view (deg) of ``width`` pixels at focal length ``fx`` (principal
    point centred): pinhole 2·atan(w / 2fx); equidistant fisheye w / fx."""
    if model == "equidistant":
        return math.degrees(width / fx)
    return math.degrees(2.0 * math.atan(width / (2.0 * fx)))


def check_intrinsics(
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    width: int,
    height: int,
    model: str = "plumb_bob",
    accept: bool = False,
    where: str = "",
) -> None:
    """:class:`InputError` naming the values unless the intrinsics are plausible (module
    docstring); ``accept`` lets all but non-positive / non-finite focal lengths through."""
    if not (math.isfinite(fx) and math.isfinite(fy) and fx > 0 and fy > 0):
        raise InputError(f"{where}focal lengths must be > 0 px, got fx = {fx}, fy = {fy}")
    if accept:
        return
    bad = []
    fov = horizontal_fov_deg(fx, width, model)
    lo, hi = FOV_DEG
    if fov < lo or (fov > hi and model != "equidistant"):
        bad.append(
            f"horizontal field of view {fov:.1f}° (fx = {fx:g} px on {width} px) outside "
            f"{lo:g}…{hi:g}°"
        )
    r = fx / fy
    if not ASPECT[0] <= r <= ASPECT[1]:
        bad.append(f"fx/fy = {r:.3f} (fx = {fx:g}, fy = {fy:g}) outside {ASPECT[0]}…{ASPECT[1]}")
    if not (0.0 <= cx <= width and 0.0 <= cy <= height):
        bad.append(
            f"principal point (cx, cy) = ({cx:g}, {cy:g}) outside the {width}×{height} image"
        )
    if bad:
        raise InputError(
            f"{where}implausible camera intrinsics: {'; '.join(bad)}; fix the calibration, or "
            "set accept_intrinsics = true in the [input] config to use them"
        )


def check_distortion(D: np.ndarray, model: str, where: str = "") -> None:
    """:class:`InputError` unless ``D`` has a count of coefficients ``model`` takes."""
    n = len(D)
    if model == "equidistant" and n not in (0, 4):
        raise InputError(f"{where}equidistant (fisheye) distortion needs 4 coefficients, got {n}")
    if model != "equidistant" and n not in (0, 4, 5, 8, 12, 14):
        raise InputError(f"{where}{model} distortion: {n} coefficients is not an OpenCV count")


def undistort_points(p: np.ndarray, K: np.ndarray, D: np.ndarray, model: str) -> np.ndarray:
    """(N, 2) pixels → (N, 2) undistorted normalised image coordinates under ``model``."""
    pts = p.reshape(-1, 1, 2)
    if model == "equidistant":
        Df = np.zeros(4) if len(D) == 0 else np.asarray(D, dtype=float).reshape(4)
        return cv2.fisheye.undistortPoints(pts.astype(np.float64), K, Df).reshape(-1, 2)
    return cv2.undistortPoints(pts, K, D).reshape(-1, 2)
