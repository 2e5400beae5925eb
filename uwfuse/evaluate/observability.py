"""Which axes of a trajectory its measurements observe, read from its marginal covariances.

A factor that does not measure an axis gives it ``fuse.noise.unobserved_var`` (10⁶ by
default: σ = 10³ m or rad per step; the sonar alone measures neither depth, roll nor pitch).
Such an axis's σ is that variance speaking, not the sensors, and so is every world axis it
leaks into (a world position under an unknown roll and pitch). Per node, an axis is
*unobserved* when its σ exceeds what the measurements could leave:

- position (world x, y, z): σ > max(``POSITION_FLOOR_M``, distance travelled so far), an
  uncertainty larger than the whole trip;
- rotation (roll, pitch, yaw, body-frame tangent σ): σ > ``ROTATION_LIMIT_DEG``.

Its σ, NEES and "inside 3σ" say nothing there and are not to be shown as measured.
"""

from __future__ import annotations

import numpy as np

from uwfuse.evaluate.metrics import path_lengths
from uwfuse.io.trajectory import Trajectory

AXES = ("x", "y", "z", "roll", "pitch", "yaw")
#: a position σ above this and above the distance travelled so far is unobserved, m
POSITION_FLOOR_M = 10.0
#: a rotation σ above this is unobserved, degrees
ROTATION_LIMIT_DEG = 90.0


def standard_deviations(traj: Trajectory) -> np.ndarray | None:
    """(N, 6) σ in ``AXES`` order: world position (m), body-frame roll, pitch, yaw (deg) from
    ``cov6``; None without covariances."""
    from uwfuse.geometry import ROT

    P = traj.position_cov_world
    if traj.cov6 is None or P is None:
        return None
    sd_p = np.sqrt(np.maximum(np.diagonal(P, axis1=1, axis2=2), 0.0))
    sd_r = np.degrees(
        np.sqrt(np.maximum(np.diagonal(traj.cov6[:, ROT, ROT], axis1=1, axis2=2), 0.0))
    )
    return np.concatenate([sd_p, sd_r], axis=1)


def unobserved(traj: Trajectory) -> np.ndarray | None:
    """(N, 6) bool in ``AXES`` order: the axis is unobserved at the node (module doc); None
    without covariances."""
    sd = standard_deviations(traj)
    if sd is None:
        return None
    s = path_lengths(traj.positions_xyz) if len(traj) else np.zeros(0)
    limit_p = np.maximum(POSITION_FLOOR_M, s)[:, None]
    return np.concatenate([sd[:, :3] > limit_p, sd[:, 3:] > ROTATION_LIMIT_DEG], axis=1)


def unobserved_axes(traj: Trajectory) -> list[str]:
    """The axes unobserved at the last node (``AXES`` names); [] without covariances."""
    m = unobserved(traj)
    if m is None or len(m) == 0:
        return []
    return [a for a, u in zip(AXES, m[-1], strict=True) if u]
