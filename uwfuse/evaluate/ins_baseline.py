"""The vehicle's own navigation (INS) solution as a baseline trajectory beside the fused run.

The ``nav.csv`` solution (:mod:`uwfuse.io.nav_inputs`) is evaluated against the ground truth
like the fused trajectories: its poses are linearly interpolated at the fused run's node
stamps (the camera frames; yaw, roll and pitch unwrapped first), with no covariance. Stamps
outside the solution's span are left out.
"""

from __future__ import annotations

import numpy as np

from uwfuse.io.nav_inputs import InsSamples
from uwfuse.io.trajectory import Trajectory


def ins_trajectory(ins: InsSamples, t_ns: np.ndarray) -> Trajectory | None:
    """The INS solution at the stamps ``t_ns`` (N,) int64 inside its span (None: fewer than
    two samples or no stamp inside)."""
    if len(ins) < 2:
        return None
    t_ns = np.asarray(t_ns, dtype=np.int64)
    keep = (t_ns >= ins.t_ns[0]) & (t_ns <= ins.t_ns[-1])
    if not keep.any():
        return None
    t = (t_ns[keep] - ins.t_ns[0]) * 1e-9
    ts = (ins.t_ns - ins.t_ns[0]) * 1e-9
    pos = np.column_stack([np.interp(t, ts, ins.positions_xyz[:, k]) for k in range(3)])
    ang = np.unwrap(ins.rpy_rad, axis=0)
    rpy = np.column_stack([np.interp(t, ts, ang[:, k]) for k in range(3)])
    rpy = np.arctan2(np.sin(rpy), np.cos(rpy))
    return Trajectory.from_ns(t_ns[keep], pos, rpy)
