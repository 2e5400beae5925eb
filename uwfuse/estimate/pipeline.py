"""``uwfuse estimate`` as a function: stream a dive log through the sonar and camera front ends
and write ``sonar_estimates.csv``, ``camera_estimates.csv`` and ``manifest.json``.

Work is split into tasks over windows of stream time, ``camera.reset_period_s`` long (the
camera tracker restarts at their edges anyway; sonar pairs are independent), so the output is
byte-identical whatever ``workers`` is. Each task reopens the input (once per process) and
streams its window, so memory stays flat with mission length. One process per worker
(OpenCV's own threads are set to 1).

Faults (each counted in ``manifest.json`` "warnings" and the summary line, see
:class:`~uwfuse.io.sources.Warnings`): frames the reader cannot decode are skipped, so the
pair bridges them; a frame whose time repeats or goes back is dropped; a pair of frames more
than ``max_gap_s`` apart is written with 0 inliers (the camera tracker restarts after it); a
sonar pair across a change of ping geometry is written with 0 inliers; a camera frame whose
size differs from the first frame's is an :class:`~uwfuse.errors.InputError`.

Interruptions: every finished task is saved to ``OUT/.partial/<run key>/`` (JSON, atomic);
``resume=True`` reuses the tasks whose window matches under the same key (input files'
names, sizes and mtimes, config, topics, --start/--end, --max-gap; not ``workers``). The
outputs are written under temporary names and renamed together, the manifest last; then the
checkpoints are deleted. SIGTERM is handled as Ctrl-C (KeyboardInterrupt, exit 130).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import math
import multiprocessing as mp
import shutil
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uwfuse import __version__
from uwfuse.config import to_mapping
from uwfuse.errors import InputError, UwfuseError
from uwfuse.estimate.config import EstimateConfig
from uwfuse.io.atomic import atomic_open, atomic_path, check_overwrite, write_text
from uwfuse.io.estimates import (
    CAMERA_FILE,
    MANIFEST_FILE,
    SONAR_FILE,
    SONAR_ONLY_FILE,
    CameraEstimates,
    SonarEstimates,
    write_camera_estimates,
    write_sonar_estimates,
)
from uwfuse.io.sources import (
    Warnings,
    input_files,
    no_stream_error,
    open_source,
    reset_warning_log,
)

log = logging.getLogger("uwfuse")
#: a sonar pair's LK starts from the motion of the last pair that had one, if it is at most
#: this many pairs back (a gap or a geometry change fails the pairs in between)
SONAR_PRIOR_PAIRS = 3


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
#: one opened source per process, reused by its tasks (key: path, size, mtime, topics, config)
_SOURCE_CACHE: dict[Any, Any] = {}


def _init_worker(counter: Any) -> None:
    global _COUNTER
    import cv2

    cv2.setNumThreads(1)
    _COUNTER = counter
    if counter is not None and mp.parent_process() is not None:
        # pool workers leave Ctrl-C to the main process, which terminates them
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _tick(n: int = 1) -> None:
    if _COUNTER is not None:
        with _COUNTER.get_lock():
            _COUNTER.value += n


def _frames(it, task: Task, warnings: Warnings, kind: str):
    """Frames from ``w0`` on, up to and including the first at or past ``w1`` (which closes
    the last pair), never one at or past ``end``. A frame whose time is equal to or before the
    previous frame's is dropped (``duplicate_timestamps`` / ``backwards_timestamps``)."""
    last = None
    for f in it:
        if task.end_ns is not None and f.t_ns >= task.end_ns:
            return
        if last is not None and f.t_ns <= last:
            what = "duplicate_timestamps" if f.t_ns == last else "backwards_timestamps"
            warnings.add(
                what,
                f"{kind}:{f.t_ns}",
                f"{kind} frame at {f.t_ns / 1e9:.9f} s is "
                + ("at the same time as" if f.t_ns == last else "before")
                + f" the previous frame ({last / 1e9:.9f} s); dropped",
            )
            continue
        last = f.t_ns
        yield f
        if task.w1_ns is not None and f.t_ns >= task.w1_ns:
            return
        _tick()


def _gap(kind: str, t0: int, t1: int, warnings: Warnings) -> None:
    warnings.add(
        "gaps",
        f"{kind}:{t0}",
        f"{kind}: {(t1 - t0) / 1e9:.3f} s gap from {t0 / 1e9:.9f} s to {t1 / 1e9:.9f} s "
        "(longer than --max-gap): the pair is written with 0 inliers",
    )


def _same_geometry(a: Any, b: Any) -> bool:
    if a is b:
        return True
    return (
        np.array_equal(a.ranges_m, b.ranges_m)
        and np.array_equal(a.bearings_rad, b.bearings_rad)
        and a.cartesian_origin_px == b.cartesian_origin_px
        and a.cartesian_m_per_px == b.cartesian_m_per_px
    )


def _source(path: str, cfg: EstimateConfig, topics: tuple[str | None, str | None]) -> Any:
    st = Path(path).stat()
    key = (str(Path(path).resolve()), st.st_size, st.st_mtime_ns, topics, cfg.input)
    src = _SOURCE_CACHE.get(key)
    if src is None:
        _SOURCE_CACHE.clear()
        src = open_source(path, cfg.input, camera_topic=topics[0], sonar_topic=topics[1])
        _SOURCE_CACHE[key] = src
    return src


def run_task(
    path: str,
    cfg: EstimateConfig,
    topics: tuple[str | None, str | None],
    task: Task,
    max_gap_ns: int | None = None,
    checkpoint: str | None = None,
) -> TaskResult:
    """Run one task in this process: motion records in time order, warnings, frames used.

    A pair longer than ``max_gap_ns`` is written failed (0 inliers); a sonar pair across a
    change of geometry too. With ``checkpoint`` (a file path) the result is saved there
    atomically before it is returned (``--resume``)."""
    src = _source(path, cfg, topics)
    warnings = Warnings()
    out: list = []
    tracks: list = []  # the sonar pairs' inlier tracks, for the camera's aid
    n_frames = 0
    if task.kind == "sonar":
        from uwfuse.estimate.sonar import SonarEstimator, SonarMotion

        est = SonarEstimator(cfg.sonar)
        if cfg.sonar.camera_aid:  # its second pass runs in this process too: import it now
            import scipy.optimize  # noqa: F401
        prev = prev_view = None
        prior, since = None, 0  # the last pair with a motion, and pairs since it
        for f in _frames(src.iter_sonar(task.w0_ns, None), task, warnings, "sonar"):
            n_frames += task.w1_ns is None or f.t_ns < task.w1_ns
            try:
                view = est.view(f)
            except Exception as e:  # cv2.error on a corrupt ping: the pair fails, not the run
                warnings.add(
                    "skipped_frames", f"sonar:{f.t_ns}", f"sonar frame at {f.t_ns} ns: {e}"
                )
                view = None
            if prev is not None:
                if max_gap_ns is not None and f.t_ns - prev.t_ns > max_gap_ns:
                    _gap("sonar", prev.t_ns, f.t_ns, warnings)
                    out.append(SonarMotion.failed(prev.t_ns, f.t_ns))
                    prior = None  # the motion before a gap says nothing of the one after
                elif prev.image.shape != f.image.shape or not _same_geometry(
                    prev.geometry, f.geometry
                ):
                    warnings.add(
                        "sonar_geometry_changes",
                        f.t_ns,
                        f"sonar geometry changes at {f.t_ns / 1e9:.9f} s (image "
                        f"{prev.image.shape} → {f.image.shape}): that pair is written with "
                        "0 inliers",
                    )
                    out.append(SonarMotion.failed(prev.t_ns, f.t_ns))
                    prior = None
                elif view is None or prev_view is None:
                    out.append(SonarMotion.failed(prev.t_ns, f.t_ns))
                else:
                    use = prior if since < SONAR_PRIOR_PAIRS else None
                    m, tr = est.estimate_pair_tracks(prev, f, prev_view, view, prior=use)
                    out.append(m)
                    if tr is not None and cfg.sonar.camera_aid:
                        tracks.append(tr)
                if out[-1].inliers > 0:
                    prior, since = out[-1], 0
                else:
                    since += 1
            prev, prev_view = f, view
    else:
        from uwfuse.estimate.camera import CameraMotion, CameraTracker

        tracker = CameraTracker(cfg.camera, src.camera_info())
        shape0 = src.first_camera_shape  # the size every frame must have
        prev_t = None
        for f in _frames(src.iter_camera(task.w0_ns, None), task, warnings, "camera"):
            n_frames += task.w1_ns is None or f.t_ns < task.w1_ns
            if f.image.shape[:2] != shape0:
                raise InputError(
                    f"{path}: camera frame at {f.t_ns / 1e9:.9f} s is "
                    f"{f.image.shape[1]}×{f.image.shape[0]} px but the stream's first frame is "
                    f"{shape0[1]}×{shape0[0]}: frame size changes are not supported (split the "
                    "input with --start/--end)"
                )
            if prev_t is not None and max_gap_ns is not None and f.t_ns - prev_t > max_gap_ns:
                _gap("camera", prev_t, f.t_ns, warnings)
                out.extend(tracker.flush())  # the pairs before the gap, then the gap itself
                out.append(CameraMotion.failed(prev_t, f.t_ns))
                tracker.reset()  # start afresh after the gap
                tracker.step(f)
            else:
                out.extend(tracker.step(f))
            prev_t = f.t_ns
        out.extend(tracker.flush())
    warnings.merge(getattr(src, "warnings", None))
    kept: Any = tracks if tracks else None
    if tracks and checkpoint is not None:  # to disk, so memory stays flat in mission length
        kept = str(_tracks_file(Path(checkpoint)))
        save_tracks(Path(kept), tracks)
    result = TaskResult(out, warnings.items, n_frames, kept)
    if checkpoint is not None:
        _save_checkpoint(Path(checkpoint), task, result)
    return result


def _run_task_star(args):
    return run_task(*args)


@dataclass(frozen=True)
class TaskResult:
    motions: list
    warnings: dict
    frames: int
    #: the sonar pairs' inlier tracks (:class:`~uwfuse.estimate.sonar_aid.PairTracks`): a
    #: list, or the path of the file holding them (:func:`save_tracks`); None = none kept
    tracks: Any = None


def _tracks_file(checkpoint: Path) -> Path:
    return checkpoint.with_name(checkpoint.stem + ".tracks.npz")


def save_tracks(path: Path, tracks: list) -> None:
    """Pair tracks to one ``.npz`` (ranges and bearings as float32), atomically."""
    n = np.array([len(t.r0) for t in tracks], dtype=np.int64)
    cat = {k: np.concatenate([getattr(t, k) for t in tracks]).astype(np.float32)
           for k in ("r0", "b0", "r1", "b1")}  # fmt: skip
    with atomic_open(path, "wb") as fh:
        np.savez(
            fh,
            t_ns=np.array([(t.t0_ns, t.t1_ns) for t in tracks], dtype=np.int64),
            z=np.array([(t.z0, t.z1) for t in tracks], dtype=float),
            n=n,
            **cat,
        )


def load_tracks(src: Any) -> list:
    """The pair tracks of a :class:`TaskResult` (its list, or read from its file)."""
    from uwfuse.estimate.sonar_aid import PairTracks

    if src is None or isinstance(src, list):
        return src or []
    with np.load(src) as d:
        edges = np.concatenate([[0], np.cumsum(d["n"])])
        cols = {k: d[k].astype(float) for k in ("r0", "b0", "r1", "b1")}
        return [
            PairTracks(
                int(t[0]),
                int(t[1]),
                *(cols[k][edges[i] : edges[i + 1]] for k in ("r0", "b0", "r1", "b1")),
                float(z[0]),
                float(z[1]),
            )  # fmt: skip
            for i, (t, z) in enumerate(zip(d["t_ns"], d["z"], strict=True))
        ]


# ----------------------------------------------------------------------------- camera's aid


def _camera_window(cam: CameraEstimates, t0_s: float, t1_s: float) -> CameraEstimates:
    """The camera pairs overlapping [t0, t1] s (what a sonar task's aid needs)."""
    k = (cam.t1 > t0_s) & (cam.t0 < t1_s)
    return CameraEstimates(cam.t0[k], cam.t1[k], cam.u[k], cam.drpy_rad[k], cam.inliers[k])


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
    "motion": the pairs with their motion refitted on the plane ``z0 + offsets[i]`` (heave
    column 0: the climb is modelled), the first pass's motion where the pair has no tracks,
    aid or offset."""
    from uwfuse.estimate.sonar_aid import camera_aid, fit_aided, fit_plane_height

    by_t0 = {t.t0_ns: t for t in load_tracks(tracks_src)}
    out: list = []
    for i, m in enumerate(motions):
        tr = by_t0.get(m.t0_ns) if m.inliers > 0 else None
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
                out.append(m)
            else:
                z = tr.z0 + float(offsets[i])
                dx, dy, dyaw = fit_aided(tr, z, aid, T_body_sensor, start)
                ok = all(math.isfinite(v) for v in (dx, dy, dyaw))
                heave = (0.0, 0.0, 0.0)
                out.append(
                    dataclasses.replace(m, dx=dx, dy=dy, dyaw=dyaw, heave=heave) if ok else m
                )
        except (ValueError, np.linalg.LinAlgError) as e:
            log.debug("camera's aid: sonar pair at %d ns not refitted: %s", m.t0_ns, e)
            out.append((math.nan, math.inf) if step == "height" else m)
    return out


def _aid_task_star(args):
    return aid_task(*args)


def camera_aided(
    sonar: list[TaskResult],
    camera_ms: list,
    T_body_sensor: np.ndarray,
    window: int,
    run: Any,
) -> list:
    """Second pass: the sonar tasks' motions refitted with the camera's roll, pitch and climb
    on a per-pair fitted plane height, its inverse-variance weighted median over ±``window``
    pairs (:mod:`~uwfuse.estimate.sonar_aid`). ``run(fn, args_list)`` maps the jobs (in this
    process or a pool)."""
    cam = _to_camera_estimates(camera_ms)

    def jobs(step: str, offs: list | None) -> list:
        out = []
        for k, r in enumerate(sonar):
            if not r.motions:
                out.append(None)
                continue
            t0, t1 = r.motions[0].t0_ns / 1e9, r.motions[-1].t1_ns / 1e9
            sub = _camera_window(cam, t0, t1)
            out.append((step, r.tracks, r.motions, sub, T_body_sensor, offs and offs[k]))
        return out

    def mapped(job_list: list) -> list:
        todo = [j for j in job_list if j is not None and j[1] is not None]
        res = iter(run(_aid_task_star, todo))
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
    return [
        m for r, ms in zip(sonar, refit, strict=True) for m in (ms if ms is not None else r.motions)
    ]


# ----------------------------------------------------------------------------- planning


def plan_tasks(
    src: Any, cfg: EstimateConfig, start_ns: int | None, end_ns: int | None
) -> list[Task]:
    """Tasks over windows of ``camera.reset_period_s`` of stream time (multiples of it, where
    the camera tracker restarts anyway), for both streams: the unit of parallel work and of
    ``--resume`` checkpoints. The windows do not depend on ``workers``."""
    tasks: list[Task] = []
    period = int(round(cfg.camera.reset_period_s * 1e9))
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
        k0, k1 = int(t[0]) // period + 1, int(t[-1]) // period
        edges = [k * period for k in range(k0, k1 + 1) if t[0] < k * period <= t[-1]]
        bounds = [start_ns, *edges, None]
        for i in range(len(bounds) - 1):
            tasks.append(Task(kind, i, bounds[i], bounds[i + 1], end_ns))
    return tasks


def _input_fingerprint(path: str | Path) -> list:
    """(name, size, mtime_ns) of the input file or of every file of an input folder."""
    p = Path(path)
    out = []
    for f in input_files(p):
        st = f.stat()
        out.append([str(f.relative_to(p)) if f != p else "", st.st_size, st.st_mtime_ns])
    return out


def _run_key(path: str | Path, fingerprint: list, cfg: EstimateConfig, extra: dict) -> str:
    doc = {
        "version": __version__,
        "input": str(Path(path).resolve()),
        "files": fingerprint,
        "config": to_mapping(cfg),
        **extra,
    }
    blob = json.dumps(doc, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:20]


def _task_file(task: Task) -> str:
    return f"{task.kind}-{task.w0_ns}-{task.w1_ns}-{task.end_ns}.json"


def _save_checkpoint(path: Path, task: Task, r: TaskResult) -> None:
    """One task's result as JSON (floats as ``repr``, which round-trips exactly; NaN kept)."""
    doc = {
        "task": dataclasses.asdict(task),
        "motions": [dataclasses.asdict(m) for m in r.motions],
        "warnings": r.warnings,
        "frames": r.frames,
        "tracks": r.tracks if isinstance(r.tracks, str) else None,
    }
    with atomic_open(path, "w", encoding="utf-8") as fh:
        json.dump(doc, fh)


def _load_checkpoint(path: Path, task: Task) -> TaskResult | None:
    """A saved task result, or None when absent or unusable (then the task is rerun)."""
    from uwfuse.estimate.camera import CameraMotion
    from uwfuse.estimate.sonar import SonarMotion

    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        if doc["task"] != dataclasses.asdict(task):
            return None
        if task.kind == "sonar":
            ms = [SonarMotion(**{**m, "heave": tuple(m["heave"])}) for m in doc["motions"]]
        else:
            ms = [
                CameraMotion(**{**m, "u": tuple(m["u"]), "drpy": tuple(m["drpy"])})
                for m in doc["motions"]
            ]
        tracks = doc.get("tracks")
        if tracks is not None and not Path(tracks).is_file():
            return None
        warnings = {k: dict(v) for k, v in doc["warnings"].items()}
        return TaskResult(ms, warnings, int(doc["frames"]), tracks)
    except (OSError, ValueError, KeyError, TypeError):
        return None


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
    heave = None
    if any(m.heave for m in ms):  # pairs without one (failed) get zeros
        heave = np.array([m.heave or (0.0, 0.0, 0.0) for m in ms], dtype=float).reshape(n, 3)
    return SonarEstimates(
        np.array([m.t0_ns for m in ms], dtype=np.int64) / 1e9,
        np.array([m.t1_ns for m in ms], dtype=np.int64) / 1e9,
        np.array([(m.dx, m.dy) for m in ms], dtype=float).reshape(n, 2),
        np.array([m.dyaw for m in ms], dtype=float),
        np.array([m.inliers for m in ms], dtype=np.int64),
        heave,
    )


def _to_camera_estimates(ms: list) -> CameraEstimates:
    n = len(ms)
    return CameraEstimates(
        np.array([m.t0_ns for m in ms], dtype=np.int64) / 1e9,
        np.array([m.t1_ns for m in ms], dtype=np.int64) / 1e9,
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


@contextlib.contextmanager
def _workers(workers: int):
    """(pool or None, progress counter): a spawn pool of ``workers`` processes (OpenCV's own
    threads at 1 in each), or this process alone (its OpenCV threads restored after)."""
    if workers == 1:
        counter = mp.Value("q", 0, lock=True)
        import cv2

        n_threads = cv2.getNumThreads()
        _init_worker(counter)
        try:
            yield None, counter
        finally:
            _init_worker(None)
            cv2.setNumThreads(n_threads)
        return
    ctx = mp.get_context("spawn")
    counter = ctx.Value("q", 0, lock=True)
    with ctx.Pool(workers, initializer=_init_worker, initargs=(counter,)) as pool:
        yield pool, counter


def _map(pool, fn, jobs: list, bar=None, base: int = 0, counter=None) -> list:
    """``[fn(j) for j in jobs]`` in this process (``pool`` None) or the pool, in order; the
    progress bar updated as they finish."""
    if pool is None or len(jobs) <= 1:
        out = []
        for j in jobs:
            out.append(fn(j))
            if bar is not None:
                bar.update(base + counter.value)
        return out
    pending = [pool.apply_async(fn, (j,)) for j in jobs]
    waiting = list(pending)
    while waiting:  # wake on a task's end (not a fixed tick) so no time is lost after it
        waiting[0].wait(0.1)
        waiting = [r for r in waiting if not r.ready()]
        if bar is not None:
            bar.update(base + counter.value)
    return [r.get() for r in pending]


def _run_tasks(tasks, todo, args, results, pool, counter, bar, base) -> None:
    """Run the tasks ``todo`` in this process or the pool, filling ``results``."""
    # camera tasks (the slower ones) first keeps the cores busy
    order = sorted(todo, key=lambda i: tasks[i].kind != "camera") if pool else list(todo)
    out = _map(pool, _run_task_star, [args[i] for i in order], bar, base, counter)
    for i, r in zip(order, out, strict=True):
        results[i] = r


PARTIAL_DIR = ".partial"


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """SIGTERM raises KeyboardInterrupt in the main thread (exit 130, outputs untouched)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    prev = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, prev)


@_sigterm_as_interrupt()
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
    max_gap_s: float | None = 2.0,
    resume: bool = False,
) -> dict[str, Any]:
    """Estimate every consecutive sonar and camera pair of ``input_path`` into ``out_dir``.

    ``start_s`` / ``end_s``: seconds from the first camera or sonar frame of the input
    (frames with start ≤ t < end). ``max_gap_s``: a pair of frames further apart than this is
    written with 0 inliers (warning ``gaps``; None = no limit). Each completed task is saved
    under ``out_dir/.partial/``; ``resume`` reuses those of an interrupted run with the same
    input, config and options (the CSVs come out byte-identical), and they are deleted once
    the outputs are written. Returns the summary also written into ``manifest.json``.
    """

    t_wall = time.perf_counter()
    reset_warning_log()
    _SOURCE_CACHE.clear()
    cfg = config if config is not None else EstimateConfig()
    if workers < 1:
        raise InputError("--workers must be ≥ 1")
    if max_gap_s is not None and not max_gap_s > 0:
        raise InputError("--max-gap must be > 0 s")
    out = Path(out_dir)
    # the sonar alone beside the aided table (and an earlier aided run's removed when this run
    # has no aid, so a sonar-only fusion of the folder never reads a stale one)
    files = [out / SONAR_FILE, out / SONAR_ONLY_FILE, out / CAMERA_FILE, out / MANIFEST_FILE]
    # --resume: CSVs without a manifest are the interrupted run's own (it was stopped while
    # renaming its outputs into place), so they may be replaced
    leftover = resume and (out / PARTIAL_DIR).exists() and not (out / MANIFEST_FILE).exists()
    check_overwrite(files, overwrite or leftover)
    if not cfg.sonar.camera_aid:
        files.remove(out / SONAR_ONLY_FILE)
    p_in = Path(input_path)
    if p_in.is_file() and p_in.stat().st_size == 0:
        raise InputError(f"{p_in}: empty file")
    if p_in.is_dir() and not any(p_in.iterdir()):
        raise InputError(f"{p_in}: empty folder (expected camera/, sonar/, camera.yaml, ...)")
    src = open_source(input_path, cfg.input, camera_topic=camera_topic, sonar_topic=sonar_topic)
    warnings = Warnings()
    has_cam, has_son = src.has_camera(), src.has_sonar()
    if not has_cam and not has_son:
        raise no_stream_error("camera/sonar", input_path, src.streams())
    for kind, ok in (("camera", has_cam), ("sonar", has_son)):
        if not ok:
            warnings.add(
                "missing_streams",
                kind,
                f"{input_path}: no {kind} stream; {kind} estimates will be empty",
            )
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
    mounts: dict[str, list] = {}  # T_body_sensor used, for the manifest (fuse reads the camera's)
    if has_cam:
        mounts["camera"] = src.camera_info().T_body_sensor.tolist()  # fails early if bad
    if has_son:
        mounts["sonar"] = src.sonar_geometry().T_body_sensor.tolist()
    tasks = plan_tasks(src, cfg, start_ns, end_ns)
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
            n = int(sel.sum())
            total += n
            if n < 2:
                warnings.add(
                    "no_pairs",
                    kind,
                    f"{input_path}: the {kind} stream has {n} frame(s) in range: no {kind} pairs",
                )
    max_gap_ns = None if max_gap_s is None else int(round(max_gap_s * 1e9))

    # checkpoints (--resume)
    fingerprint = _input_fingerprint(input_path)
    key = _run_key(
        input_path,
        fingerprint,
        cfg,
        {"topics": topics, "start_ns": start_ns, "end_ns": end_ns, "max_gap_ns": max_gap_ns},
    )
    partial_root = out / PARTIAL_DIR
    ck_dir = partial_root / key
    if not resume and partial_root.exists():
        shutil.rmtree(partial_root, ignore_errors=True)
    elif resume and partial_root.exists():
        for d in partial_root.iterdir():
            if d.name != key:  # another input/config: useless now
                shutil.rmtree(d, ignore_errors=True)
    ck_dir.mkdir(parents=True, exist_ok=True)
    results: dict[int, TaskResult] = {}
    if resume:
        for i, t in enumerate(tasks):
            r = _load_checkpoint(ck_dir / _task_file(t), t)
            if r is not None:
                results[i] = r
        log.info(
            "estimate --resume: %d of %d tasks already done (%s)", len(results), len(tasks), ck_dir
        )
    todo = [i for i in range(len(tasks)) if i not in results]
    bar = Progress(total, progress)
    base = sum(r.frames for r in results.values())
    args = {
        i: (str(input_path), cfg, topics, tasks[i], max_gap_ns, str(ck_dir / _task_file(tasks[i])))
        for i in todo
    }
    # no more processes than jobs; the camera's aid has jobs of its own, even on a resume
    n_jobs = max(len(todo), 2 if cfg.sonar.camera_aid else 1)
    with _workers(min(workers, n_jobs)) as (pool, counter):
        try:
            _run_tasks(tasks, todo, args, results, pool, counter, bar, base)
        except UwfuseError:
            shutil.rmtree(partial_root, ignore_errors=True)  # bad input: nothing worth resuming
            raise
        done = sum(r.frames for r in results.values())
        bar.update(done, final=True)
        ordered = [results[i] for i in range(len(tasks))]
        cam_ms = [
            m for t, r in zip(tasks, ordered, strict=True) if t.kind == "camera" for m in r.motions
        ]
        son_tasks = [r for t, r in zip(tasks, ordered, strict=True) if t.kind == "sonar"]
        son_ms = [m for r in son_tasks for m in r.motions]  # the sonar's own (first pass)
        aided_ms = son_ms
        if cfg.sonar.camera_aid and cam_ms and any(r.tracks is not None for r in son_tasks):
            t_aid = time.perf_counter()
            aided_ms = camera_aided(
                son_tasks,
                cam_ms,
                np.asarray(mounts["sonar"], dtype=float),
                cfg.sonar.aid_window_pairs,
                lambda fn, jobs: _map(pool, fn, jobs),
            )
            log.debug("camera's aid to the sonar: %.2f s", time.perf_counter() - t_aid)
    for r in ordered:
        warnings.merge(r.warnings)
    warnings.merge(getattr(src, "warnings", None))
    n_aided = sum(a is not m for a, m in zip(aided_ms, son_ms, strict=True))
    out.mkdir(parents=True, exist_ok=True)
    if not cfg.sonar.camera_aid:
        (out / SONAR_ONLY_FILE).unlink(missing_ok=True)
    # the outputs are written under temporary names and renamed together at the end, the
    # manifest last (a folder with CSVs but no manifest.json is an unfinished run)
    with contextlib.ExitStack() as stack:
        tmp = {f.name: stack.enter_context(atomic_path(f)) for f in reversed(files)}
        write_sonar_estimates(tmp[SONAR_FILE], _to_sonar_estimates(aided_ms))
        if cfg.sonar.camera_aid:
            write_sonar_estimates(tmp[SONAR_ONLY_FILE], _to_sonar_estimates(son_ms))
        write_camera_estimates(tmp[CAMERA_FILE], _to_camera_estimates(cam_ms))
        wall = time.perf_counter() - t_wall
        span = [m.t1_ns for m in cam_ms + son_ms] + [m.t0_ns for m in cam_ms + son_ms]
        duration = (max(span) - min(span)) / 1e9 if span else 0.0
        summary = {
            "tool": "uwfuse estimate",
            "version": __version__,
            "input": {
                "path": str(Path(input_path).resolve()),
                "size_bytes": sum(size for _, size, _ in fingerprint),
            },
            "topics": {"camera": topics[0], "sonar": topics[1]},
            "T_body_sensor": mounts,
            "start_s": start_s,
            "end_s": end_s,
            "max_gap_s": max_gap_s,
            "workers": workers,
            "resumed_tasks": len(tasks) - len(todo),
            "config": to_mapping(cfg),
            "counts": {
                "frames": int(done),
                "tasks": len(tasks),
                "camera": _stats(cam_ms),
                "sonar": {**_stats(son_ms), "camera_aided_pairs": n_aided},
            },
            "warnings": warnings.summary(),
            "mission_duration_s": duration,
            "wall_time_s": wall,
            "realtime_factor": duration / wall if wall > 0 else None,
        }
        write_text(tmp[MANIFEST_FILE], json.dumps(summary, indent=2) + "\n")
    shutil.rmtree(partial_root, ignore_errors=True)
    wc = warnings.counts()
    log.info(
        "estimate: %d camera pairs (%d failed, median %g inliers), %d sonar pairs (%d failed, "
        "median %g inliers) in %.1f s (%.2f× real time), %s → %s",
        summary["counts"]["camera"]["pairs"],
        summary["counts"]["camera"]["failed_pairs"],
        summary["counts"]["camera"]["median_inliers"],
        summary["counts"]["sonar"]["pairs"],
        summary["counts"]["sonar"]["failed_pairs"],
        summary["counts"]["sonar"]["median_inliers"],
        wall,
        summary["realtime_factor"] or 0.0,
        ("warnings: " + ", ".join(f"{n} {k}" for k, n in wc.items())) if wc else "no warnings",
        out,
    )
    return summary
