"""The camera's aid to the sonar, a second pass over the sonar tasks once every task has run:
each pair's plane height fitted with the camera's roll, pitch and climb, smoothed over nearby
pairs, then each pair's motion refitted on it (:mod:`~uwfuse.estimate.sonar_aid`)."""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from uwfuse.estimate.checkpoints import load_tracks
from uwfuse.estimate.config import SonarConfig
from uwfuse.estimate.results import to_camera_estimates
from uwfuse.estimate.tasks import TaskResult
from uwfuse.io.estimates import CameraEstimates

log = logging.getLogger("uwfuse")

#: the fitted plane height's offset from the leading-edge plane is its inverse-variance
#: weighted median over ± this many pairs
AID_WINDOW_PAIRS = 10


def camera_window(cam: CameraEstimates, t0_s: float, t1_s: float) -> CameraEstimates:
    """The camera pairs overlapping [t0, t1] s (what a sonar task's aid needs)."""
    k = (cam.t1 > t0_s) & (cam.t0 < t1_s)
    return cam.take(k)


def aid_task(
    step: str,
    tracks_src: Any,
    motions: list,
    camera: CameraEstimates,
    T_body_sensor: np.ndarray,
    offsets: np.ndarray | None = None,
) -> list:
    """The camera's aid to one sonar task's pairs (:mod:`uwfuse.estimate.sonar_aid`).

    ``step`` "height": per pair, the fitted plane's offset from its leading-edge plane and its
    standard deviation (m; NaN, inf where the pair has no tracks or no aid). ``step``
    "motion": per pair, its motion refitted on the plane ``z0 + offsets[i]`` (heave column 0:
    the climb is modelled), or None where the pair has no tracks, aid or offset, or the fit
    fails (the first pass's motion stands)."""
    from uwfuse.estimate.sonar_aid import camera_aid, fit_aided, fit_plane_height

    by_pair = {(t.t0_ns, t.t1_ns): t for t in load_tracks(tracks_src)}  # keyframes share t0
    out: list = []
    for i, m in enumerate(motions):
        tr = by_pair.get((m.t0_ns, m.t1_ns)) if m.inliers > 0 else None
        aid = camera_aid(camera, tr.t0_ns / 1e9, tr.t1_ns / 1e9) if tr is not None else None
        start = (m.dx, m.dy, m.dyaw)
        try:  # a fit that fails numerically leaves the pair as the first pass had it
            if step == "height":
                if aid is None:
                    out.append((math.nan, math.inf))
                else:
                    z, sd = fit_plane_height(tr, aid, T_body_sensor, start)
                    out.append((z - tr.z0, sd))
            elif aid is None or not math.isfinite(offsets[i]):
                out.append(None)
            else:
                z = tr.z0 + float(offsets[i])
                dx, dy, dyaw = fit_aided(tr, z, aid, T_body_sensor, start)
                ok = all(math.isfinite(v) for v in (dx, dy, dyaw))
                heave = (0.0, 0.0, 0.0)
                out.append(
                    dataclasses.replace(m, dx=dx, dy=dy, dyaw=dyaw, heave=heave) if ok else None
                )
        except (ValueError, np.linalg.LinAlgError) as e:
            log.debug("camera's aid: sonar pair at %d ns not refitted: %s", m.t0_ns, e)
            out.append((math.nan, math.inf) if step == "height" else None)
    return out


def aid_job(args: tuple) -> list:
    """:func:`aid_task` of one argument tuple (a picklable job for an executor)."""
    return aid_task(*args)


def camera_aided(
    sonar: list[TaskResult],
    camera_ms: list,
    T_body_sensor: np.ndarray,
    window: int,
    run: Callable[[Callable, list], list],
) -> tuple[list, int]:
    """Second pass: the sonar tasks' motions refitted with the camera's roll, pitch and climb
    on a per-pair fitted plane height, its inverse-variance weighted median over ±``window``
    pairs (:mod:`~uwfuse.estimate.sonar_aid`). ``run(fn, jobs)`` maps the jobs in order (see
    :func:`~uwfuse.estimate.pool.run_jobs`). Returns the motions and how many were refitted."""
    cam = to_camera_estimates(camera_ms)

    def jobs(step: str, offs: list | None) -> list:
        out = []
        for k, r in enumerate(sonar):
            if not r.motions:
                out.append(None)
                continue
            t0, t1 = r.motions[0].t0_ns / 1e9, r.motions[-1].t1_ns / 1e9
            sub = camera_window(cam, t0, t1)
            out.append((step, r.tracks, r.motions, sub, T_body_sensor, offs and offs[k]))
        return out

    def mapped(job_list: list) -> list:
        todo = [j for j in job_list if j is not None and j[1] is not None]
        res = iter(run(aid_job, todo))
        return [next(res) if j is not None and j[1] is not None else None for j in job_list]

    heights = mapped(jobs("height", None))
    flat = np.concatenate(
        [np.asarray(h, dtype=float).reshape(-1, 2) if h is not None
         else np.tile([math.nan, math.inf], (len(r.motions), 1))
         for h, r in zip(heights, sonar, strict=True)]
    ) if sonar else np.zeros((0, 2))  # fmt: skip
    from uwfuse.estimate.sonar_aid import smoothed_heights

    # each pair's height weighed by its inverse variance: a pair whose fit hardly fixes the
    # height (few tracks, grazing echoes) has little say
    smooth = smoothed_heights(flat[:, 0], flat[:, 1], window)
    edges = np.cumsum([0] + [len(r.motions) for r in sonar])
    offs = [smooth[edges[k] : edges[k + 1]] for k in range(len(sonar))]
    refit = mapped(jobs("motion", offs))
    out, n_aided = [], 0
    for r, ms in zip(sonar, refit, strict=True):
        for i, m in enumerate(r.motions):
            a = ms[i] if ms is not None else None
            out.append(m if a is None else a)
            n_aided += a is not None
    return out, n_aided


def aid_pass(
    cfg: SonarConfig,
    sonar: list[TaskResult],
    camera_ms: list,
    T_body_sensor: list | None,
    run: Callable[[Callable, list], list],
) -> tuple[list | None, int]:
    """The sonar motions with the camera's aid where ``cfg.camera_aid`` is on (the first
    pass's own where there is no camera or no tracks), None where it is off; and how many
    pairs the aid refitted. ``T_body_sensor``: the sonar's mount (4×4)."""
    son_ms = [m for r in sonar for m in r.motions]
    if not cfg.camera_aid:
        return None, 0
    if not camera_ms or all(r.tracks is None for r in sonar):
        return son_ms, 0
    t_aid = time.perf_counter()
    T = np.asarray(T_body_sensor, dtype=float)
    out = camera_aided(sonar, camera_ms, T, AID_WINDOW_PAIRS, run)
    log.debug("camera's aid to the sonar: %.2f s", time.perf_counter() - t_aid)
    return out
