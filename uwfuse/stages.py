"""The fusion and report stages of ``uwfuse run`` as picklable jobs for an executor (a local
process pool or a Dask client's executor, :mod:`uwfuse.cluster`). A job reads the run folder
by path (shared storage) and returns plain data: a :class:`~uwfuse.fuse.FuseResult` holds
arrays and numbers only (GTSAM's graph, ``Marginals`` and ``ISAM2`` stay in the worker)."""

from __future__ import annotations

import time
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

from uwfuse.estimate.pool import run_jobs


def fuse_job(args: tuple) -> tuple[Any, float]:
    """Fuse a run's ``estimates/`` with one sensor set: ``(estimates_dir, fuse_cfg, sensors)``
    → (:class:`~uwfuse.fuse.FuseResult`, wall time s). A run without the camera fuses the
    sonar alone (its table without the camera's aid, where the folder has one); the
    navigation sensors among ``sensors`` come from the folder's depth.csv / attitude.csv."""
    from uwfuse.fuse import fuse_estimates
    from uwfuse.fuse.config import motion_sensors
    from uwfuse.fuse.pipeline import read_estimates_dir, read_navigation, sonar_table
    from uwfuse.io.estimates import SONAR_FILE, read_sonar_estimates

    estimates_dir, fuse_cfg, sensors = args
    t = time.perf_counter()
    sensors = tuple(sensors)
    sonar, camera = read_estimates_dir(estimates_dir, ("sonar", "camera"))
    if motion_sensors(sensors) == ("sonar",):
        alone_p = sonar_table(estimates_dir, sensors)
        sonar = sonar if alone_p.name == SONAR_FILE else read_sonar_estimates(alone_p)
    nav = read_navigation(estimates_dir, sensors)
    res = fuse_estimates(sonar, camera, fuse_cfg, sensors=sensors, nav=nav)
    return res, time.perf_counter() - t


def fuse_all(
    estimates_dir: str | Path, runs: dict[str, tuple[str, ...]], fuse_cfg, pool: Executor | None
) -> dict[str, tuple[Any, float]]:
    """:func:`fuse_job` for each named sensor set: in this process one after the other when
    ``pool`` is None, else all at once on ``pool``. Returns name → (result, seconds)."""
    jobs = [(str(estimates_dir), fuse_cfg, tuple(s)) for s in runs.values()]
    done = [fuse_job(j) for j in jobs] if pool is None else run_jobs(pool, fuse_job, jobs)
    return dict(zip(runs, done, strict=True))


def report_job(run_dir: str, shown_as: str | None = None) -> str:
    """:func:`~uwfuse.report.write_report` of a run folder (a path), the page naming
    ``shown_as``; returns report.html's path."""
    from uwfuse.report import write_report

    return str(write_report(run_dir, shown_as=shown_as))


def write_report_on(run_dir: str | Path, pool: Executor | None, shown_as: str | Path) -> None:
    """The report of the run folder ``run_dir`` (staging, renamed ``shown_as`` after), in this
    process when ``pool`` is None, else as a job on it."""
    if pool is None:
        report_job(str(run_dir), str(shown_as))
    else:
        pool.submit(report_job, str(run_dir), str(shown_as)).result()
