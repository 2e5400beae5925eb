"""KITTI odometry pose files: one pose per line, the 3×4 matrix [R | t] row-major (12 numbers).

Used for cross-checking the evaluation against evo on the KITTI data it ships. The KITTI
camera frame (x right, y down, z forward) is kept as is: no NED conversion happens here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uwfuse.errors import InputError


def read_kitti_poses(path: str | Path) -> np.ndarray:
    """Read a KITTI pose file → (N, 4, 4) homogeneous transforms."""
    from uwfuse.io.trajectory import load_columns

    a = load_columns(path, 12, "KITTI pose")
    T = np.zeros((len(a), 4, 4))
    T[:, :3, :] = a.reshape(-1, 3, 4)
    T[:, 3, 3] = 1.0
    return T


def read_kitti_times(path: str | Path) -> np.ndarray:
    """Read a KITTI ``times.txt`` (one float second per line) → (N,)."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: file not found")
    return np.loadtxt(path, ndmin=1).astype(float)


#: KITTI camera axes (x right, y down, z forward) → forward-right-down: row k is new axis k.
CAM_TO_FRD = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def kitti_to_frd(T: np.ndarray) -> np.ndarray:
    """Re-express KITTI camera-frame poses in forward-right-down axes, ``C T Cᵀ``.

    Both the world and body frames are rotated by the same fixed ``C``, so every ATE/RPE number
    is unchanged, but the car's turns become yaw about z: Z-Y-X Euler angles (which
    :class:`~uwfuse.io.trajectory.Trajectory` stores) stay far from gimbal lock.
    """
    A = np.eye(4)
    A[:3, :3] = CAM_TO_FRD
    return A @ np.asarray(T, dtype=float) @ A.T
