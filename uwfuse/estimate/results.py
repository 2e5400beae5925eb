"""The outputs of ``uwfuse estimate``: the motion records as estimate tables, the CSVs and
``manifest.json``, written under temporary names and renamed together, the manifest last (a
folder with CSVs but no manifest.json is an unfinished run), and the summary line."""

from __future__ import annotations

import contextlib
import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from uwfuse import __version__
from uwfuse.config import to_mapping
from uwfuse.estimate.checkpoints import PARTIAL_DIR
from uwfuse.estimate.config import EstimateConfig
from uwfuse.estimate.tasks import Plan, Task, TaskResult
from uwfuse.io.atomic import atomic_path, check_overwrite, write_text
from uwfuse.io.estimates import (
    CAMERA_FILE,
    MANIFEST_FILE,
    SONAR_FILE,
    SONAR_ONLY_FILE,
    CameraEstimates,
    SonarEstimates,
    from_ns,
    write_camera_estimates,
    write_sonar_estimates,
)
from uwfuse.io.nav_inputs import ATTITUDE_FILE, DEPTH_FILE, DVL_FILE, INS_FILE, write_nav_dir

log = logging.getLogger("uwfuse")

#: format of the estimate folder's ``manifest.json`` (its ``schema`` key); the number goes up
#: when a key changes meaning or goes away, not when one is added
MANIFEST_SCHEMA = "uwfuse.estimate-manifest/1"


def to_sonar_estimates(ms: list) -> SonarEstimates:
    """Sonar motion records (:class:`~uwfuse.estimate.sonar.SonarMotion`) as one table (s, m,
    rad); the heave columns only where some pair has them (zeros for the others), the
    keyframe column only where some pair is a keyframe pair."""
    n = len(ms)
    heave = None
    if any(m.heave for m in ms):  # pairs without one (failed) get zeros
        heave = np.array([m.heave or (0.0, 0.0, 0.0) for m in ms], dtype=float).reshape(n, 3)
    keyframe = None
    if any(m.keyframe for m in ms):
        keyframe = np.array([m.keyframe for m in ms], dtype=bool)
    return SonarEstimates(
        dxy_m=np.array([(m.dx, m.dy) for m in ms], dtype=float).reshape(n, 2),
        dyaw_rad=np.array([m.dyaw for m in ms], dtype=float),
        inliers=np.array([m.inliers for m in ms], dtype=np.int64),
        heave=heave,
        **_times(ms),
        keyframe=keyframe,
    )


def to_camera_estimates(ms: list) -> CameraEstimates:
    """Camera motion records (:class:`~uwfuse.estimate.camera.CameraMotion`) as one table."""
    n = len(ms)
    return CameraEstimates(
        u=np.array([m.u for m in ms], dtype=float).reshape(n, 3),
        drpy_rad=np.array([m.drpy for m in ms], dtype=float).reshape(n, 3),
        inliers=np.array([m.inliers for m in ms], dtype=np.int64),
        **_times(ms),
    )


def _times(ms: list) -> dict[str, np.ndarray]:
    """The time fields of an estimates table of motion records: their exact ns stamps (and
    seconds)."""
    return from_ns(
        np.array([m.t0_ns for m in ms], dtype=np.int64),
        np.array([m.t1_ns for m in ms], dtype=np.int64),
    )


def pair_stats(ms: list) -> dict[str, Any]:
    """Pairs, failed pairs (0 inliers) and the median inlier count of motion records."""
    inl = np.array([m.inliers for m in ms], dtype=np.int64)
    return {
        "pairs": int(len(inl)),
        "failed_pairs": int((inl == 0).sum()),
        "median_inliers": float(np.median(inl)) if len(inl) else 0.0,
    }


def by_stream(tasks: list[Task], results: dict[int, TaskResult]) -> tuple[list, list, list]:
    """The camera's motion records, the sonar tasks' results and the sonar's motion records,
    each in time order (``results`` by task index)."""
    ordered = [results[i] for i in range(len(tasks))]
    cam_ms = [
        m for t, r in zip(tasks, ordered, strict=True) if t.kind == "camera" for m in r.motions
    ]
    son_tasks = [r for t, r in zip(tasks, ordered, strict=True) if t.kind == "sonar"]
    return cam_ms, son_tasks, [m for r in son_tasks for m in r.motions]


def manifest_head(
    input_path: str | Path,
    fingerprint: list,
    plan: Plan,
    cfg: EstimateConfig,
    options: dict[str, Any],
    resumed_tasks: int,
) -> dict[str, Any]:
    """The manifest's first part: its format (``schema``), tool, input (path, bytes), topics,
    mounts, the camera's image size (``camera_image_px``: width, height; fuse picks its noise
    table by it), the run's ``options`` (start_s, end_s, max_gap_s, workers), resumed tasks
    and the config."""
    return {
        "schema": MANIFEST_SCHEMA,
        "tool": "uwfuse estimate",
        "version": __version__,
        "input": {
            "path": str(Path(input_path).resolve()),
            "size_bytes": sum(size for _, size, _ in fingerprint),
        },
        "topics": {"camera": plan.topics[0], "sonar": plan.topics[1]},
        "T_body_sensor": plan.mounts,
        "mounts": plan.mount_records,
        "camera_image_px": list(plan.camera_image_px) if plan.camera_image_px else None,
        **options,
        "resumed_tasks": resumed_tasks,
        "config": to_mapping(cfg),
    }


def output_files(out: Path, camera_aid: bool, resume: bool, overwrite: bool) -> list[Path]:
    """The files this run writes into ``out``, checked against overwriting: refused when one
    exists unless ``overwrite``, or unless ``resume`` finds an interrupted run's outputs (CSVs
    without a manifest: it was stopped while renaming them into place)."""
    # the sonar alone beside the aided table (and an earlier aided run's removed when this run
    # has no aid, so a sonar-only fusion of the folder never reads a stale one)
    files = [out / SONAR_FILE, out / SONAR_ONLY_FILE, out / CAMERA_FILE, out / MANIFEST_FILE]
    leftover = resume and (out / PARTIAL_DIR).exists() and not (out / MANIFEST_FILE).exists()
    check_overwrite(files, overwrite or leftover)
    if not camera_aid:
        files.remove(out / SONAR_ONLY_FILE)
    return files


def write_outputs(
    out: Path,
    files: list[Path],
    cam_ms: list,
    son_ms: list,
    aided_ms: list | None,
    head: dict[str, Any],
    counts: dict[str, Any],
    n_aided: int,
    warnings: dict[str, Any],
    t_wall: float,
) -> dict[str, Any]:
    """Write the CSVs and the manifest (``head``, then ``counts`` with each stream's
    :func:`pair_stats` and the ``n_aided`` camera-aided sonar pairs, ``warnings``, duration
    and timings); return the manifest.
    ``aided_ms``: the camera-aided sonar records (None = no aid: ``son_ms`` are the table)."""
    out.mkdir(parents=True, exist_ok=True)
    if aided_ms is None:
        (out / SONAR_ONLY_FILE).unlink(missing_ok=True)
    with contextlib.ExitStack() as stack:
        tmp = {f.name: stack.enter_context(atomic_path(f)) for f in reversed(files)}
        write_sonar_estimates(tmp[SONAR_FILE], to_sonar_estimates(aided_ms or son_ms))
        if aided_ms is not None:
            write_sonar_estimates(tmp[SONAR_ONLY_FILE], to_sonar_estimates(son_ms))
        write_camera_estimates(tmp[CAMERA_FILE], to_camera_estimates(cam_ms))
        wall = time.perf_counter() - t_wall
        span = [m.t1_ns for m in cam_ms + son_ms] + [m.t0_ns for m in cam_ms + son_ms]
        duration = (max(span) - min(span)) / 1e9 if span else 0.0
        summary = {
            **head,
            "counts": {
                **counts,
                "camera": pair_stats(cam_ms),
                "sonar": {**pair_stats(son_ms), "camera_aided_pairs": n_aided},
            },
            "warnings": warnings,
            "mission_duration_s": duration,
            "wall_time_s": wall,
            "realtime_factor": duration / wall if wall > 0 else None,
        }
        write_text(tmp[MANIFEST_FILE], json.dumps(summary, indent=2) + "\n")
    return summary


def write_navigation(out: Path, plan: Plan) -> dict[str, int]:
    """Copy the input's depth, attitude, DVL and INS samples in the run's window into ``out``
    (``depth.csv``, ``attitude.csv``, ``dvl.csv``, ``nav.csv``, :mod:`uwfuse.io.nav_inputs`),
    so ``fuse`` finds every measurement in the estimates folder; a table this input lacks is
    removed (never a stale one from an earlier run). Returns the sample counts of the tables
    written."""
    nav = plan.src.navigation().window(plan.start_ns, plan.end_ns)
    out.mkdir(parents=True, exist_ok=True)
    written = write_nav_dir(out, nav)
    for name in (DEPTH_FILE, ATTITUDE_FILE, DVL_FILE, INS_FILE):
        if name not in written:
            (out / name).unlink(missing_ok=True)
    tables = {DEPTH_FILE: nav.depth, ATTITUDE_FILE: nav.attitude, DVL_FILE: nav.dvl}
    tables |= {INS_FILE: nav.ins}
    return {name.removesuffix(".csv"): len(tables[name] or ()) for name in written}


def log_summary(summary: dict[str, Any], warning_counts: dict[str, int], out: Path) -> None:
    """The one-line summary of a finished run (log level INFO)."""
    c = summary["counts"]
    log.info(
        "estimate: %d camera pairs (%d failed, median %g inliers), %d sonar pairs (%d failed, "
        "median %g inliers); processed %.1f s of dive in %.1f s, %s → %s",
        c["camera"]["pairs"],
        c["camera"]["failed_pairs"],
        c["camera"]["median_inliers"],
        c["sonar"]["pairs"],
        c["sonar"]["failed_pairs"],
        c["sonar"]["median_inliers"],
        summary["mission_duration_s"],
        summary["wall_time_s"],
        ("warnings: " + ", ".join(f"{n} {k}" for k, n in warning_counts.items()))
        if warning_counts
        else "no warnings",
        out,
    )
