"""Evaluation of trajectories against ground truth: plain functions over
:class:`uwfuse.io.trajectory.Trajectory`.

- :mod:`~uwfuse.evaluate.associate`: nearest-timestamp association (as evo), interpolation.
- :mod:`~uwfuse.evaluate.metrics`: ATE with/without SE(3) Umeyama alignment, RPE over
  distances and times, drift in % of distance travelled (definitions = evo's).
- :mod:`~uwfuse.evaluate.consistency`: NEES (3-DOF position, 6-DOF pose) and the share of
  nodes inside their 3σ ellipsoid.
- :mod:`~uwfuse.evaluate.summary`: :func:`evaluate_run` → the ``metrics.json`` dict.
"""

from uwfuse.evaluate.associate import associate, interpolate, matching_time_indices
from uwfuse.evaluate.consistency import consistency, nees, pose_nees, position_nees, se3_log
from uwfuse.evaluate.metrics import ate, drift, rpe, statistics, umeyama
from uwfuse.evaluate.summary import EvalSettings, evaluate_run, evaluate_trajectory, node_errors

__all__ = [
    "EvalSettings",
    "associate",
    "ate",
    "consistency",
    "drift",
    "evaluate_run",
    "evaluate_trajectory",
    "interpolate",
    "matching_time_indices",
    "nees",
    "node_errors",
    "pose_nees",
    "position_nees",
    "rpe",
    "se3_log",
    "statistics",
    "umeyama",
]
