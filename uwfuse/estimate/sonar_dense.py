"""Direct (dense) registration of two sonar tracking views: ECC with a Euclidean motion.

``[estimate.sonar] method = "ecc"``: the pair's rigid motion from the sparse fit (corners, LK,
RANSAC: :mod:`uwfuse.estimate.sonar`) refined by maximising the enhanced correlation
coefficient (Evangelidis & Psarakis 2008; ``cv2.findTransformECCWithMask``) between the two
despeckled, flat-fielded views in log intensity, over the pixels both fans cover. The sparse
fit gives the start (ECC converges only near the answer) and the inlier count the fusion's
noise model takes (Eq. 11).

Warp convention: ECC's warp ``W`` takes a pixel of ping t0's view to where it lies in ping t1's
(``view1(W x) ≈ view0(x)``), the pixel form of the point motion ``p1 = R p0 + t``.
"""

from __future__ import annotations

import numpy as np

from uwfuse.estimate.sonar_image import TrackingView

#: ECC iterations and the correlation increment at which it stops
ECC_ITERATIONS = 60
ECC_EPS = 1e-5
#: Gaussian pre-filter of ECC's gradients, px (the views are already despeckled)
ECC_GAUSS_PX = 3
#: a refinement moving the sparse fit by more than this many pixels anywhere in the fan is
#: taken as ECC's drift into another optimum, and the sparse fit kept
MAX_SHIFT_PX = 4.0


def pixel_to_metres_matrix(v: TrackingView) -> np.ndarray:
    """3×3 homogeneous map of pixel (u, v) to sonar-plane metres (x, y) of view ``v``
    (:func:`~uwfuse.estimate.sonar_image.pixels_to_metres`)."""
    u0, v0 = v.origin
    s = v.m_per_px
    return np.array([[0.0, -s, v0 * s], [s, 0.0, -u0 * s], [0.0, 0.0, 1.0]])


def log_view(v: TrackingView) -> np.ndarray:
    """The view in log intensity (float32), 0 outside the fan."""
    return np.log(np.maximum(v.image, 1).astype(np.float32)) * (v.image > 0)


def ecc_refine(
    v0: TrackingView, v1: TrackingView, R: np.ndarray, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """The point motion ``p1 = R p0 + t`` (sonar-plane metres, R 2×2, t (2,)) refined by ECC
    on the two views; None where ECC does not converge or moves the start by more than
    :data:`MAX_SHIFT_PX` (then the caller keeps ``R``, ``t``)."""
    import cv2

    M0, M1 = pixel_to_metres_matrix(v0), pixel_to_metres_matrix(v1)
    F = np.eye(3)
    F[:2, :2], F[:2, 2] = R, t
    W0 = np.linalg.inv(M1) @ F @ M0  # pixel motion t0 → t1
    warp = W0[:2].astype(np.float32)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, ECC_ITERATIONS, ECC_EPS)
    a, b = log_view(v0), log_view(v1)
    try:
        if hasattr(cv2, "findTransformECCWithMask"):  # OpenCV since late 2025: both masks
            _, warp = cv2.findTransformECCWithMask(
                a, b, v0.mask, v1.mask, warp, cv2.MOTION_EUCLIDEAN, criteria, ECC_GAUSS_PX
            )
        else:
            _, warp = cv2.findTransformECC(
                a, b, warp, cv2.MOTION_EUCLIDEAN, criteria, v1.mask, ECC_GAUSS_PX
            )
    except cv2.error:
        return None
    W = np.vstack([warp.astype(np.float64), [0.0, 0.0, 1.0]])
    ys, xs = np.nonzero(v0.mask)
    if len(xs) == 0:
        return None
    corners = np.array([[xs.min(), ys.min()], [xs.max(), ys.min()], [xs.min(), ys.max()],
                        [xs.max(), ys.max()]], dtype=float)  # fmt: skip
    ph = np.column_stack([corners, np.ones(4)])
    shift = np.linalg.norm((ph @ (W - W0).T)[:, :2], axis=1).max()
    if not np.isfinite(shift) or shift > MAX_SHIFT_PX:
        return None
    G = M1 @ W @ np.linalg.inv(M0)
    return G[:2, :2], G[:2, 2]
