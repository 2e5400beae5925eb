"""A rendered camera scene: random 3-D points seen by a forward-looking pinhole camera with
known intrinsics, distortion and mount, for camera tests with known relative poses."""

from __future__ import annotations

import cv2
import numpy as np

from uwfuse.geometry import inv_T

W, H = 640, 480
K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
D = np.array([-0.05, 0.01, 0.0005, -0.0003, 0.0])
# forward-looking camera: optical z = body x, optical x = body y, optical y = body z
R_BC = np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])


def scene(n: int = 1500, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Random 3-D points in front of the body (body FRD coordinates) and their grey levels."""
    rng = np.random.default_rng(seed)
    X = np.stack([rng.uniform(3, 12, n), rng.uniform(-6, 6, n), rng.uniform(-4.5, 4.5, n)], axis=1)
    return X, rng.uniform(90, 255, n)


def render(
    X_body: np.ndarray, vals: np.ndarray, T_b_c: np.ndarray, T_w_b: np.ndarray
) -> np.ndarray:
    """Render points (world = body frame at t0) into a camera at body pose ``T_w_b``."""
    T_c_w = inv_T(T_w_b @ T_b_c)
    Xc = X_body @ T_c_w[:3, :3].T + T_c_w[:3, 3]
    front = Xc[:, 2] > 0.5
    uv, _ = cv2.projectPoints(Xc[front], np.zeros(3), np.zeros(3), K, D)
    uv = uv.reshape(-1, 2)
    img = np.full((H, W), 30, np.uint8)
    rad = np.clip(60.0 / Xc[front, 2], 2, 8)
    for (u, v), r, g in zip(uv, rad, vals[front], strict=True):
        if -10 < u < W + 10 and -10 < v < H + 10:
            cv2.circle(
                img,
                (int(round(u * 16)), int(round(v * 16))),
                int(r * 16),
                int(g),
                -1,
                cv2.LINE_AA,
                shift=4,
            )
    return cv2.GaussianBlur(img, (0, 0), 1.2)
