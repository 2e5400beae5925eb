"""``uwfuse estimate`` as a function: stream a dive log through the sonar and camera front ends
and write ``sonar_estimates.csv``, ``camera_estimates.csv`` and ``manifest.json``.

Work is split into tasks over windows of stream time; each task reopens the input and streams
its window, so memory stays flat with mission length. Camera windows start at multiples of
``camera.reset_period_s`` (where the tracker restarts anyway) and sonar pairs are independent,
so the output is byte-identical whatever ``workers`` is. One process per worker (OpenCV's own
threads are set to 1).
"""

from __future__ import annotations

import json
import logging
import math
import multiprocessing as mp
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uwfuse import __version__
from uwfuse.config import to_mapping
from uwfuse.errors import InputError
from uwfuse.estimate.config import EstimateConfig
from uwfuse.io.atomic import check_overwrite, write_text
from uwfuse.io.estimates import (
    CAMERA_FILE,
    SONAR_FILE,
    CameraEstimates,
    SonarEstimates,
    write_camera_estimates,
    write_sonar_estimates,
)
from uwfuse.io.sources import input_size_bytes, no_stream_error, open_source

log = logging.getLogger("uwfuse")
MANIFEST_FILE = "manifest.json"


@dataclass(frozen=True)
class Task:
    """Pairs of one stream whose first frame lies in ``[w0_ns, w1_ns)`` (None = open);
    frames at or past ``end_ns`` are never used."""

    kind: str  # "camera" | "sonar"
    index: int
    w0_ns: int | None
    w1_ns: int | None
    end_ns: int | None


# ----------------------------------------------------------------------------- workers

_COUNTER: Any = None


def _init_worker(counter: Any) -> None:
    global _COUNTER
    import cv2

    cv2.setNumThreads(1)
    _COUNTER = counter


def _tick(n: int = 1) -> None:
    if _COUNTER is not None:
        with _COUNTER.get_lock():
            _COUNTER.value += n


def _frames(it, task: Task):
    """Frames from ``w0`` on, up to and including the first at or past ``w1`` (which closes
    the last pair), never one at or past ``end``."""
    for f in it:
        if task.end_ns is not None and f.t_ns >= task.end_ns:
            return
        yield f
        if task.w1_ns is not None and f.t_ns >= task.w1_ns:
            return


def run_task(path: str, cfg: EstimateConfig, topics: tuple[str | None, str | None], task: Task):
    """Run one task in this process; returns a list of motion records in time order."""
    src = open_source(path, cfg, camera_topic=topics[0], sonar_topic=topics[1])
    out = []
    if task.kind == "sonar":
        from uwfuse.estimate.sonar import SonarEstimator

        est = SonarEstimator(cfg.sonar)
        prev = prev_view = None
        for f in _frames(src.iter_sonar(task.w0_ns, None), task):
            try:
                view = est.view(f)
            except Exception as e:  # cv2.error on a corrupt ping: the pair fails, not the run
                log.warning("sonar frame at %d ns: %s", f.t_ns, e)
                view = None
            if prev is not None:
                if view is None or prev_view is None:
                    from uwfuse.estimate.sonar import SonarMotion

                    out.append(SonarMotion.failed(prev.t_ns, f.t_ns))
                else:
                    out.append(est.estimate_pair(prev, f, prev_view, view))
            prev, prev_view = f, view
            _tick()
        return out
    from uwfuse.estimate.camera import CameraTracker

    tracker = CameraTracker(cfg.camera, src.camera_info())
    for f in _frames(src.iter_camera(task.w0_ns, None), task):
        m = tracker.step(f)
        if m is not None:
            out.append(m)
        _tick()
    return out


def _run_task_star(args):
    return run_task(*args)


# ----------------------------------------------------------------------------- planning


def _windows(times: np.ndarray, n: int, align_ns: int | None) -> list[int]:
    """Inner window edges splitting ``times`` into ≈ ``n`` equal-count windows, rounded down
    to multiples of ``align_ns``; strictly increasing and inside the span."""
    if n <= 1 or len(times) < 4:
        return []
    qs = np.quantile(times, np.linspace(0, 1, n + 1)[1:-1]).astype(np.int64)
    if align_ns:
        qs = (qs // align_ns) * align_ns
    edges = sorted({int(q) for q in qs if times[0] < q <= times[-1]})
    return edges


def plan_tasks(
    src: Any, cfg: EstimateConfig, workers: int, start_ns: int | None, end_ns: int | None
) -> list[Task]:
    tasks: list[Task] = []
    per = max(1, 3 * workers) if workers > 1 else 1
    for kind in ("camera", "sonar"):
        if not getattr(src, f"has_{kind}")():
            continue
        t = getattr(src, f"{kind}_times")()
        if start_ns is not None:
            t = t[t >= start_ns]
        if end_ns is not None:
            t = t[t < end_ns]
        if len(t) < 2:
            continue
        align = int(round(cfg.camera.reset_period_s * 1e9)) if kind == "camera" else None
        edges = _windows(t, per, align)
        bounds = [start_ns, *edges, None]
        for i in range(len(bounds) - 1):
            tasks.append(Task(kind, i, bounds[i], bounds[i + 1], end_ns))
    return tasks


# ----------------------------------------------------------------------------- progress


class Progress:
    """A one-line progress bar on stderr: frames, frames/s, ETA."""

    def __init__(self, total: int, enabled: bool):
        self.total = max(total, 1)
        self.enabled = enabled
        self.t0 = time.perf_counter()
        self.last = 0.0

    def update(self, done: int, final: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not final and now - self.last < 0.2:
            return
        self.last = now
        el = max(now - self.t0, 1e-9)
        rate = done / el
        eta = (self.total - done) / rate if rate > 0 else math.inf
        frac = min(done / self.total, 1.0)
        bar = "#" * int(30 * frac)
        eta_s = "--:--" if not math.isfinite(eta) else f"{int(eta) // 60:d}:{int(eta) % 60:02d}"
        sys.stderr.write(
            f"\restimate [{bar:<30}] {done}/{self.total} frames {rate:6.1f} frames/s ETA {eta_s} "
        )
        if final:
            sys.stderr.write("\n")
        sys.stderr.flush()


# ----------------------------------------------------------------------------- main entry


def _to_sonar_estimates(ms: list) -> SonarEstimates:
    n = len(ms)
    return SonarEstimates(
        np.array([m.t0_ns for m in ms], dtype=np.int64) / 1e9 if n else np.zeros(0),
        np.array([m.t1_ns for m in ms], dtype=np.int64) / 1e9 if n else np.zeros(0),
        np.array([(m.dx, m.dy) for m in ms], dtype=float).reshape(n, 2),
        np.array([m.dyaw for m in ms], dtype=float),
        np.array([m.inliers for m in ms], dtype=np.int64),
    )


def _to_camera_estimates(ms: list) -> CameraEstimates:
    n = len(ms)
    return CameraEstimates(
        np.array([m.t0_ns for m in ms], dtype=np.int64) / 1e9 if n else np.zeros(0),
        np.array([m.t1_ns for m in ms], dtype=np.int64) / 1e9 if n else np.zeros(0),
        np.array([m.u for m in ms], dtype=float).reshape(n, 3),
        np.array([m.drpy for m in ms], dtype=float).reshape(n, 3),
        np.array([m.inliers for m in ms], dtype=np.int64),
    )


def _stats(ms: list) -> dict[str, Any]:
    inl = np.array([m.inliers for m in ms], dtype=np.int64)
    return {
        "pairs": int(len(inl)),
        "failed_pairs": int((inl == 0).sum()),
        "median_inliers": float(np.median(inl)) if len(inl) else 0.0,
    }


def run_estimate(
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
) -> dict[str, Any]:
    """Estimate every consecutive sonar and camera pair of ``input_path`` into ``out_dir``.

    ``start_s`` / ``end_s``: seconds from the first camera or sonar frame of the input
    (frames with start ≤ t < end). Returns the summary also written into ``manifest.json``.
    """
    t_wall = time.perf_counter()
    cfg = config if config is not None else EstimateConfig()
    if workers < 1:
        raise InputError("--workers must be ≥ 1")
    out = Path(out_dir)
    files = [out / SONAR_FILE, out / CAMERA_FILE, out / MANIFEST_FILE]
    check_overwrite(files, overwrite)
    src = open_source(input_path, cfg, camera_topic=camera_topic, sonar_topic=sonar_topic)
    has_cam, has_son = src.has_camera(), src.has_sonar()
    if not has_cam and not has_son:
        raise no_stream_error("camera/sonar", input_path, src.streams())
    for kind, ok in (("camera", has_cam), ("sonar", has_son)):
        if not ok:
            log.warning("%s: no %s stream; %s estimates will be empty", input_path, kind, kind)
    firsts = [
        getattr(src, f"{k}_times")()[:1]
        for k, ok in (("camera", has_cam), ("sonar", has_son))
        if ok
    ]
    firsts = [int(f[0]) for f in firsts if len(f)]
    origin = min(firsts) if firsts else 0
    start_ns = origin + round(start_s * 1e9) if start_s is not None else None
    end_ns = origin + round(end_s * 1e9) if end_s is not None else None
    if start_ns is not None and end_ns is not None and end_ns <= start_ns:
        raise InputError(f"--end ({end_s} s) must be after --start ({start_s} s)")
    if has_cam:
        src.camera_info()  # fail early on bad intrinsics
    if has_son:
        src.sonar_geometry()
    tasks = plan_tasks(src, cfg, workers, start_ns, end_ns)
    topics = (getattr(src, "camera_topic", None), getattr(src, "sonar_topic", None))
    total = 0
    for kind, ok in (("camera", has_cam), ("sonar", has_son)):
        if ok:
            t = getattr(src, f"{kind}_times")()
            sel = np.ones(len(t), bool)
            if start_ns is not None:
                sel &= t >= start_ns
            if end_ns is not None:
                sel &= t < end_ns
            total += int(sel.sum())
    bar = Progress(total, progress)
    args = [(str(input_path), cfg, topics, t) for t in tasks]
    if workers == 1 or len(tasks) <= 1:
        counter = mp.Value("q", 0, lock=True)
        import cv2

        n_threads = cv2.getNumThreads()
        _init_worker(counter)
        try:
            results = []
            for a in args:
                results.append(run_task(*a))
                bar.update(counter.value)
        finally:
            cv2.setNumThreads(n_threads)
            _init_worker(None)
            cv2.setNumThreads(n_threads)
        done = counter.value
    else:
        ctx = mp.get_context("spawn")
        counter = ctx.Value("q", 0, lock=True)
        with ctx.Pool(
            min(workers, len(tasks)), initializer=_init_worker, initargs=(counter,)
        ) as pool:
            # longest tasks first keeps the cores busy; results are put back in task order
            order = sorted(range(len(args)), key=lambda i: args[i][3].kind != "camera")
            pending = {i: pool.apply_async(_run_task_star, (args[i],)) for i in order}
            while not all(r.ready() for r in pending.values()):
                bar.update(counter.value)
                time.sleep(0.1)
            results = [pending[i].get() for i in range(len(args))]
        done = counter.value
    bar.update(done, final=True)
    cam_ms = [m for t, r in zip(tasks, results, strict=True) if t.kind == "camera" for m in r]
    son_ms = [m for t, r in zip(tasks, results, strict=True) if t.kind == "sonar" for m in r]
    out.mkdir(parents=True, exist_ok=True)
    write_sonar_estimates(out / SONAR_FILE, _to_sonar_estimates(son_ms))
    write_camera_estimates(out / CAMERA_FILE, _to_camera_estimates(cam_ms))
    wall = time.perf_counter() - t_wall
    span = [m.t1_ns for m in cam_ms + son_ms] + [m.t0_ns for m in cam_ms + son_ms]
    duration = (max(span) - min(span)) / 1e9 if span else 0.0
    summary = {
        "tool": "uwfuse estimate",
        "version": __version__,
        "input": {
            "path": str(Path(input_path).resolve()),
            "size_bytes": input_size_bytes(input_path),
        },
        "topics": {"camera": topics[0], "sonar": topics[1]},
        "start_s": start_s,
        "end_s": end_s,
        "workers": workers,
        "config": to_mapping(cfg),
        "counts": {
            "frames": int(done),
            "camera": _stats(cam_ms),
            "sonar": _stats(son_ms),
        },
        "mission_duration_s": duration,
        "wall_time_s": wall,
        "realtime_factor": duration / wall if wall > 0 else None,
    }
    write_text(out / MANIFEST_FILE, json.dumps(summary, indent=2) + "\n")
    log.info(
        "estimate: %d camera pairs (%d failed, median %g inliers), %d sonar pairs (%d failed, "
        "median %g inliers) in %.1f s (%.2f× real time) → %s",
        summary["counts"]["camera"]["pairs"],
        summary["counts"]["camera"]["failed_pairs"],
        summary["counts"]["camera"]["median_inliers"],
        summary["counts"]["sonar"]["pairs"],
        summary["counts"]["sonar"]["failed_pairs"],
        summary["counts"]["sonar"]["median_inliers"],
        wall,
        summary["realtime_factor"] or 0.0,
        out,
    )
    return summary
