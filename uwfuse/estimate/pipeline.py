"""``uwfuse estimate`` as a function: stream a dive log through the sonar and camera front ends
and write ``sonar_estimates.csv``, ``camera_estimates.csv`` and ``manifest.json`` (and the
input's ``depth.csv`` / ``attitude.csv``, where it has them).

The steps, each in its own module: :mod:`~uwfuse.estimate.tasks` opens the input and cuts it
into tasks over windows of stream time (so the output is byte-identical whatever ``workers``
is) and runs them; :mod:`~uwfuse.estimate.checkpoints` saves each finished task under
``OUT/.partial/<run key>/`` for ``--resume``; :mod:`~uwfuse.estimate.pool` runs the jobs on an
executor with a progress bar; :mod:`~uwfuse.estimate.camera_aid_pass` refits the sonar with
the camera's aid; :mod:`~uwfuse.estimate.results` writes the outputs, under temporary names
renamed together (the manifest last), after which the checkpoints are deleted. SIGTERM is
handled as Ctrl-C (KeyboardInterrupt, exit 130), which keeps the checkpoints.
"""

from __future__ import annotations

import contextlib
import time
from concurrent.futures import Executor
from functools import partial
from pathlib import Path
from typing import Any

from uwfuse.errors import InputError, UwfuseError, WorkerDiedError
from uwfuse.estimate import checkpoints as ck
from uwfuse.estimate.camera_aid_pass import aid_pass
from uwfuse.estimate.config import EstimateConfig
from uwfuse.estimate.pool import executor, progress_bar, run_jobs, sigterm_as_interrupt
from uwfuse.estimate.results import (
    by_stream,
    log_summary,
    manifest_head,
    output_files,
    write_navigation,
    write_outputs,
)
from uwfuse.estimate.tasks import clear_source_cache, open_plan
from uwfuse.io.atomic import output_lock, remove_tree
from uwfuse.io.warnings import Warnings, reset_warning_log


def run_estimate(*args: Any, lock: bool = True, **kwargs: Any) -> dict[str, Any]:
    """:func:`estimate` (same arguments) holding :func:`~uwfuse.io.atomic.output_lock` on its
    output folder for the whole run (``lock=False``: the caller holds one around it)."""
    out = kwargs["out_dir"] if "out_dir" in kwargs else args[1]
    with output_lock(out) if lock else contextlib.nullcontext():
        return estimate(*args, **kwargs)


@sigterm_as_interrupt()
def estimate(
    input_path: str | Path,
    out_dir: str | Path,
    config: EstimateConfig | None = None,
    workers: int = 1,
    start_s: float | None = None,
    end_s: float | None = None,
    progress: bool = False,
    overwrite: bool = False,
    camera_topic: str | None = None,
    sonar_topic: str | None = None,
    max_gap_s: float | None = 2.0,
    resume: bool = False,
    output_root: str | Path | None = None,
    pool: Executor | None = None,
) -> dict[str, Any]:
    """Estimate every consecutive sonar and camera pair of ``input_path`` into ``out_dir``.

    ``start_s`` / ``end_s``: seconds from the first camera or sonar frame of the input
    (frames with start ≤ t < end). ``max_gap_s``: a pair of frames further apart than this is
    written with 0 inliers (warning ``gaps``; None = no limit). Each completed task is saved
    under ``out_dir/.partial/``; ``resume`` reuses those of an interrupted run with the same
    input, config and options (the CSVs come out byte-identical), and they are deleted once
    the outputs are written. ``output_root``: the output this run is part of (default
    ``out_dir``); its files are never taken for input (an output inside the input folder).
    ``pool``: run the jobs on this executor (e.g. a Dask client's, whose workers read
    ``input_path`` and write the checkpoints by path; it is not shut down) instead of
    ``workers`` local processes. Returns the summary also written into ``manifest.json``.
    """
    t_wall = time.perf_counter()
    reset_warning_log()
    clear_source_cache()
    cfg = config if config is not None else EstimateConfig()
    if workers < 1:
        raise InputError("--workers must be ≥ 1")
    if max_gap_s is not None and not max_gap_s > 0:
        raise InputError("--max-gap must be > 0 s")
    max_gap_ns = None if max_gap_s is None else int(round(max_gap_s * 1e9))
    out = Path(out_dir)
    files = output_files(out, cfg.sonar.camera_aid, resume, overwrite)
    warnings = Warnings()
    plan = open_plan(input_path, cfg, (camera_topic, sonar_topic), start_s, end_s, warnings)
    tasks = plan.tasks

    # checkpoints: what an interrupted run of the same input, config and options finished
    fingerprint = ck.input_fingerprint(input_path, output_root or out)
    same = {"topics": plan.topics, "start_ns": plan.start_ns, "end_ns": plan.end_ns}
    key = ck.run_key(input_path, fingerprint, cfg, {**same, "max_gap_ns": max_gap_ns})
    ck_dir = ck.checkpoint_dir(out, key, resume)
    results = ck.load_done(tasks, ck_dir, resume)
    # the rest, camera tasks (the slower ones) first to keep the cores busy
    todo = sorted(set(range(len(tasks))) - set(results), key=lambda i: tasks[i].kind != "camera")
    jobs = [(str(input_path), cfg, plan.topics, tasks[i], max_gap_ns,
             str(ck_dir / ck.task_file(tasks[i]))) for i in todo]  # fmt: skip

    # no more processes than jobs; the camera's aid has jobs of its own, even on a resume
    n = min(workers, max(len(todo), 2 if cfg.sonar.camera_aid else 1))
    with executor(n) if pool is None else contextlib.nullcontext(pool) as ex:
        try:
            with progress_bar(plan.total_frames, progress) as advance:
                advance(sum(r.frames for r in results.values()))
                done = run_jobs(ex, ck.run_and_save_job, jobs, lambda r: advance(r.frames))
        except WorkerDiedError:
            raise  # the finished tasks stay for --resume
        except UwfuseError:
            remove_tree(out / ck.PARTIAL_DIR)  # bad input: nothing to resume
            raise
        results.update(zip(todo, done, strict=True))
        cam_ms, son_tasks, son_ms = by_stream(tasks, results)
        T_sonar = plan.mounts.get("sonar")
        aided_ms, n_aided = aid_pass(cfg.sonar, son_tasks, cam_ms, T_sonar, partial(run_jobs, ex))

    for i in range(len(tasks)):
        warnings.merge(results[i].warnings)
    warnings.merge(plan.src.warnings)
    options = {"start_s": start_s, "end_s": end_s, "max_gap_s": max_gap_s, "workers": workers}
    head = manifest_head(input_path, fingerprint, plan, cfg, options, len(tasks) - len(todo))
    counts = {"frames": sum(r.frames for r in results.values()), "tasks": len(tasks)}
    counts |= write_navigation(out, plan)  # before the manifest, which comes last
    summary = write_outputs(out, files, cam_ms, son_ms, aided_ms, head, counts, n_aided,
                            warnings.summary(), t_wall)  # fmt: skip
    remove_tree(out / ck.PARTIAL_DIR)  # done: nothing to resume
    log_summary(summary, warnings.counts(), out)
    return summary
