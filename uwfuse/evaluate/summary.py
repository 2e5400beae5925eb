"""``evaluate_run``: every metric of a run (fused and single-sensor baselines) as one dict for
``metrics.json``.

Layout (``schema`` ``uwfuse.metrics/1``)::

    {"schema", "ground_truth": bool, "settings": {...}, "notes": [...],
     "trajectories": {"fused": T, "sonar": T, "camera": T}}

with, per trajectory T: ``n_nodes``, ``duration_s``, ``path_length_m`` (of the estimate),
``final_position_sd_m`` (√trace of the last world position covariance, m, or null),
``unobserved_axes`` (axes of x, y, z, roll, pitch, yaw the run's measurements do not observe at
the last node, :mod:`uwfuse.evaluate.observability`: their σ, NEES and "inside 3σ" say
nothing) and, when
ground truth is given, ``evaluation``: ``n_associated``, ``association`` (``nearest`` or
``interpolated``), ``ate`` (``aligned`` SE(3) Umeyama and
``unaligned``), ``rpe`` (``distance`` and ``time`` lists, pairs from the ground truth),
``drift`` and ``consistency`` (NEES, see :mod:`uwfuse.evaluate.consistency`). NaN is written as
JSON null.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uwfuse.errors import InputError
from uwfuse.evaluate.associate import associate, resample, subset
from uwfuse.evaluate.consistency import consistency, position_nees
from uwfuse.evaluate.metrics import ate, ate_errors, drift, path_lengths, rpe
from uwfuse.evaluate.observability import unobserved_axes
from uwfuse.io.trajectory import Trajectory

#: format of ``metrics.json`` (its ``schema`` key); the number goes up when a key changes
#: meaning or goes away, not when one is added
SCHEMA = "uwfuse.metrics/1"


@dataclass(frozen=True)
class EvalSettings:
    """Evaluation settings: association tolerance (s), RPE deltas (m of path, s of time)."""

    max_dt_s: float = 0.01
    rpe_distances_m: tuple[float, ...] = (1.0, 5.0, 10.0)
    rpe_times_s: tuple[float, ...] = (1.0, 10.0)


def json_safe(x):
    """Recursively turn numpy scalars/arrays into Python and NaN/inf into None."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return [json_safe(v) for v in x.tolist()]
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, float | np.floating):
        v = float(x)
        return v if math.isfinite(v) else None
    return x


def describe(traj: Trajectory) -> dict:
    """Ground-truth-free facts about a trajectory."""
    n = len(traj)
    out = {
        "n_nodes": n,
        "duration_s": float(traj.t[-1] - traj.t[0]) if n else 0.0,
        "path_length_m": float(path_lengths(traj.positions_xyz)[-1]) if n else 0.0,
        "final_position_sd_m": None,
        "unobserved_axes": unobserved_axes(traj),
    }
    P = traj.position_cov_world
    if P is not None and n:
        out["final_position_sd_m"] = float(np.sqrt(max(np.trace(P[-1]), 0.0)))
    return out


def associate_for_evaluation(
    est: Trajectory, ground_truth: Trajectory, max_dt_s: float = 0.01
) -> tuple[Trajectory, Trajectory, str]:
    """Associate by nearest stamp within ``max_dt_s`` (evo's way). If that pairs fewer than
    half of the estimate's nodes inside the ground truth's time span (ground truth logged at
    other instants, e.g. sonar pings vs camera frames), interpolate the ground truth at the
    estimate's stamps instead. Returns (est, gt, "nearest" | "interpolated")."""
    inside = (est.t >= ground_truth.t[0]) & (est.t <= ground_truth.t[-1]) if len(est) else []
    n_inside = int(np.sum(inside))
    try:
        e, g = associate(est, ground_truth, max_dt_s)
        if len(e) >= 0.5 * n_inside or n_inside < 2:
            return e, g, "nearest"
    except InputError:
        if n_inside < 2:
            raise
    e = subset(est, np.nonzero(inside)[0])
    return e, resample(ground_truth, e.t), "interpolated"


def evaluate_trajectory(
    est: Trajectory, ground_truth: Trajectory, settings: EvalSettings = EvalSettings()
) -> dict:
    """All error metrics of one estimate against ground truth (associated by time, see
    :func:`associate_for_evaluation`)."""
    e, g, how = associate_for_evaluation(est, ground_truth, settings.max_dt_s)
    out: dict = {"n_associated": len(e), "association": how}
    ate_al: dict | None
    try:
        ate_al = ate(e, g, align_se3=True)
    except InputError as err:  # degenerate (e.g. straight-line) paths cannot be aligned
        ate_al = {"aligned": True, "error": str(err)}
    out["ate"] = {"aligned": ate_al, "unaligned": ate(e, g, align_se3=False)}
    out["rpe"] = {
        "distance": [rpe(e, g, d, "m") for d in settings.rpe_distances_m],
        "time": [rpe(e, g, d, "s") for d in settings.rpe_times_s],
    }
    out["drift"] = drift(e, g)
    out["consistency"] = consistency(e, g)
    return out


def node_errors(est: Trajectory, ground_truth: Trajectory, max_dt_s: float = 0.01) -> dict:
    """Per-node arrays for plots: ``t`` (s), unaligned ``translation_m``, ``rotation_deg``,
    ``position_nees`` (NaN without covariances), ``error_xyz`` (N, 3) m (est − gt, world)."""
    e, g, _ = associate_for_evaluation(est, ground_truth, max_dt_s)
    et, er = ate_errors(e, g)
    return {
        "t": e.t,
        "translation_m": et,
        "rotation_deg": er,
        "position_nees": position_nees(e, g),
        "error_xyz": e.positions_xyz - g.positions_xyz,
    }


def evaluate_run(
    fused: Trajectory,
    baselines: dict[str, Trajectory] | None,
    ground_truth: Trajectory | None,
    settings: EvalSettings = EvalSettings(),
) -> dict:
    """Metrics of a run: the fused trajectory and each baseline side by side (JSON-safe dict).

    Without ground truth only :func:`describe` facts are given (and a note says so). A
    trajectory that cannot be associated with the ground truth gets ``evaluation: null`` and a
    note instead of failing the whole run.
    """
    trajs = {"fused": fused} | dict(baselines or {})
    notes: list[str] = []
    out: dict = {
        "schema": SCHEMA,
        "ground_truth": ground_truth is not None,
        "settings": {
            "association_max_dt_s": settings.max_dt_s,
            "association": "nearest stamp within max_dt (as evo); ground truth interpolated "
            "at the estimate's stamps where that pairs < 50 % of the nodes",
            "rpe_distances_m": list(settings.rpe_distances_m),
            "rpe_times_s": list(settings.rpe_times_s),
            "rpe_pairs_from": "reference",
            "ate_alignment": "SE(3) Umeyama (aligned) and none (unaligned, start pose known)",
            "inside_3sigma": "position NEES <= chi2_3(0.9973) = 14.16 (pose: chi2_6 = 20.06)",
        },
        "trajectories": {},
        "notes": notes,
    }
    if ground_truth is None:
        notes.append("no ground truth: error metrics not computed")
    for name, tr in trajs.items():
        d = describe(tr)
        if ground_truth is not None:
            try:
                d["evaluation"] = evaluate_trajectory(tr, ground_truth, settings)
            except InputError as err:
                d["evaluation"] = None
                notes.append(f"{name}: not evaluated: {err}")
        out["trajectories"][name] = d
        if d["unobserved_axes"]:
            notes.append(
                f"{name}: {', '.join(d['unobserved_axes'])} unobserved (their σ is the "
                "graph's unobserved variance, not its sensors'): their σ, NEES and share "
                "inside 3σ say nothing"
            )
    return json_safe(out)
