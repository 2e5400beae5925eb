"""The unit of parallel work of ``uwfuse estimate``: a task is one stream's frame pairs over a
window of stream time, ``camera.reset_period_s`` long (the camera tracker restarts at its
edges anyway; sonar pairs are independent), so the output does not depend on how tasks are
spread over processes. :func:`open_plan` reads the input's streams and cuts the tasks;
:func:`run_task` streams one window through the sonar or camera front end.

Faults (counted in :class:`~uwfuse.io.warnings.Warnings`): frames the reader cannot decode are
skipped, so the pair bridges them; a frame whose time repeats or goes back is dropped; a pair
of frames more than ``max_gap_ns`` apart is written with 0 inliers (the camera tracker
restarts after it); a sonar pair across a change of ping geometry is written with 0 inliers; a
camera frame whose size differs from the first frame's is an :class:`~uwfuse.errors.InputError`.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uwfuse.errors import InputError
from uwfuse.estimate.config import EstimateConfig
from uwfuse.io.frames import no_stream_error
from uwfuse.io.sources import open_source
from uwfuse.io.warnings import Warnings

#: a sonar pair's LK starts from the motion of the last pair that had one, if it is at most
#: this many pairs back (a gap or a geometry change fails the pairs in between)
SONAR_PRIOR_PAIRS = 3
KINDS = ("camera", "sonar")


@dataclass(frozen=True)
class Task:
    """Pairs of one stream whose first frame lies in ``[w0_ns, w1_ns)`` (None = open);
    frames at or past ``end_ns`` are never used."""

    kind: str  # "camera" | "sonar"
    index: int
    w0_ns: int | None
    w1_ns: int | None
    end_ns: int | None


@dataclass(frozen=True)
class TaskResult:
    """One task's motion records in time order, warnings (:meth:`Warnings.items`) and the
    number of frames it consumed (its window's own, for progress and the manifest)."""

    motions: list
    warnings: dict
    frames: int
    #: the sonar pairs' inlier tracks (:class:`~uwfuse.estimate.sonar_aid.PairTracks`): a
    #: list, or the path of the file holding them (see :mod:`~uwfuse.estimate.checkpoints`);
    #: None = none kept
    tracks: Any = None


@dataclass(frozen=True)
class Plan:
    """What one ``estimate`` run does: the opened input, its tasks and the run's bounds."""

    src: Any
    tasks: list[Task]
    topics: tuple[str | None, str | None]
    start_ns: int | None  # stream time (ns); None = open
    end_ns: int | None
    #: T_body_sensor (4×4 nested lists) of each stream present, for the manifest
    mounts: dict[str, list]
    total_frames: int  # frames in range over both streams (the progress bar's length)
    #: each mount as xyz, rpy and where it came from (:func:`uwfuse.io.mounts.mount_record`)
    mount_records: dict[str, dict] = field(default_factory=dict)
    #: the camera's image size (width, height) px, None without a camera
    camera_image_px: tuple[int, int] | None = None


#: one opened source per process, reused by its tasks (key: path, size, mtime, topics, config)
_SOURCE_CACHE: dict[Any, Any] = {}


def clear_source_cache() -> None:
    """Forget the sources this process opened (a new run may see changed files)."""
    _SOURCE_CACHE.clear()


def open_plan(
    input_path: str | Path,
    cfg: EstimateConfig,
    topics: tuple[str | None, str | None],
    start_s: float | None,
    end_s: float | None,
    warnings: Warnings,
) -> Plan:
    """Open the input, check its streams (warnings ``missing_streams``, ``no_pairs``) and cut
    its tasks. ``start_s`` / ``end_s``: seconds from the first camera or sonar frame."""
    p_in = Path(input_path)
    if p_in.is_file() and p_in.stat().st_size == 0:
        raise InputError(f"{p_in}: empty file")
    if p_in.is_dir() and not any(p_in.iterdir()):
        raise InputError(f"{p_in}: empty folder (expected camera/, sonar/, camera.yaml, ...)")
    src = open_source(input_path, cfg.input, camera_topic=topics[0], sonar_topic=topics[1])
    has = {"camera": src.has_camera(), "sonar": src.has_sonar()}
    if not any(has.values()):
        raise no_stream_error("camera/sonar", input_path, src.streams())
    for kind in KINDS:
        if not has[kind]:
            warnings.add(
                "missing_streams",
                kind,
                f"{input_path}: no {kind} stream; {kind} estimates will be empty",
            )
    times = {
        k: t() for k, t in (("camera", src.camera_times), ("sonar", src.sonar_times)) if has[k]
    }
    firsts = [int(t[0]) for t in times.values() if len(t)]
    origin = min(firsts) if firsts else 0
    start_ns = origin + round(start_s * 1e9) if start_s is not None else None
    end_ns = origin + round(end_s * 1e9) if end_s is not None else None
    if start_ns is not None and end_ns is not None and end_ns <= start_ns:
        raise InputError(f"--end ({end_s} s) must be after --start ({start_s} s)")
    records = _mount_records(src, has, input_path)
    mounts: dict[str, list] = {}  # T_body_sensor used, for the manifest (fuse reads the camera's)
    image_px = None
    if has["camera"]:
        info = src.camera_info()
        mounts["camera"] = info.T_body_sensor.tolist()  # fails early if bad
        image_px = (int(info.width), int(info.height))
    if has["sonar"]:
        mounts["sonar"] = src.sonar_geometry().T_body_sensor.tolist()
    tasks = plan_tasks(src, cfg, start_ns, end_ns)
    topics = (src.camera_topic, src.sonar_topic)
    total = 0
    for kind, t in times.items():
        n = len(_in_range(t, start_ns, end_ns))
        total += n
        if n < 2:
            warnings.add(
                "no_pairs",
                kind,
                f"{input_path}: the {kind} stream has {n} frame(s) in range: no {kind} pairs",
            )
    return Plan(src, tasks, topics, start_ns, end_ns, mounts, total, records, image_px)


def _mount_records(src: Any, has: dict[str, bool], input_path: str | Path) -> dict[str, dict]:
    """Each present sensor's mount record (:func:`~uwfuse.io.mounts.mount_record`); sensors
    without a mount are one :class:`~uwfuse.errors.InputError` line naming them all."""
    from uwfuse.io.mounts import MountNotFound, combined_error, mount_record

    out, missing = {}, []
    for kind in KINDS:
        if has[kind]:
            try:
                out[kind] = mount_record(src.mount(kind))
            except MountNotFound as e:
                missing.append(e)
    if missing:
        raise combined_error(str(input_path), missing)
    return out


def _in_range(t: np.ndarray, start_ns: int | None, end_ns: int | None) -> np.ndarray:
    """The frame times ``start ≤ t < end`` (ns)."""
    if start_ns is not None:
        t = t[t >= start_ns]
    if end_ns is not None:
        t = t[t < end_ns]
    return t


def plan_tasks(
    src: Any, cfg: EstimateConfig, start_ns: int | None, end_ns: int | None
) -> list[Task]:
    """Tasks over windows of ``camera.reset_period_s`` of stream time (multiples of it, where
    the camera tracker restarts anyway), for both streams: the unit of parallel work and of
    ``--resume`` checkpoints. The windows do not depend on ``workers``.

    Only windows holding frames become tasks (an empty window's pairs are its predecessor's
    anyway), so the count is bounded by the frames, not the time span: one outlier stamp
    decades away adds one task, not millions. With more windows than
    :data:`MAX_TASKS_PER_FRAME` × frames, consecutive windows are merged to that many."""
    tasks: list[Task] = []
    period = int(round(cfg.camera.reset_period_s * 1e9))
    for kind in KINDS:
        if not (src.has_camera() if kind == "camera" else src.has_sonar()):
            continue
        t = _in_range(
            src.camera_times() if kind == "camera" else src.sonar_times(), start_ns, end_ns
        )
        if len(t) < 2:
            continue
        edges = window_edges(np.asarray(t, dtype=np.int64), period)
        bounds = [start_ns, *edges, None]
        for i in range(len(bounds) - 1):
            tasks.append(Task(kind, i, bounds[i], bounds[i + 1], end_ns))
    return tasks


#: at most this many tasks per frame of a stream (so a task has two frames on average)
MAX_TASKS_PER_FRAME = 0.5


def window_edges(t_ns: np.ndarray, period_ns: int) -> list[int]:
    """The inner edges (ns, ascending) of the windows of ``period_ns`` that hold frames of
    ``t_ns`` (any order): the first window starts before them, the last one is open. At most
    ``max(1, MAX_TASKS_PER_FRAME · len(t_ns))`` windows (evenly chosen edges are kept)."""
    ks = np.unique(t_ns // period_ns)  # the windows with frames, ascending
    edges = [int(k) * period_ns for k in ks[1:]]
    cap = max(1, int(MAX_TASKS_PER_FRAME * len(t_ns)))
    if len(edges) + 1 > cap:
        keep = np.linspace(0, len(edges), cap, endpoint=False)[1:]
        edges = [edges[int(i)] for i in np.unique(keep.astype(np.int64))]
    return edges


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
) -> TaskResult:
    """Run one task in this process: motion records in time order, warnings, frames used.

    A pair longer than ``max_gap_ns`` is written failed (0 inliers); a sonar pair across a
    change of geometry too. The sonar pairs' inlier tracks are kept (a list) only when
    ``cfg.sonar.camera_aid`` is on."""
    src = _source(path, cfg, topics)
    warnings = Warnings()
    if task.kind == "sonar":
        frames = _Frames(src.iter_sonar(task.w0_ns, None), task, warnings)
        out, tracks = _sonar_pairs(frames, cfg, max_gap_ns, warnings)
    else:
        frames = _Frames(src.iter_camera(task.w0_ns, None), task, warnings)
        out, tracks = _camera_pairs(frames, src, cfg, max_gap_ns, warnings, path), []
    warnings.merge(src.warnings)
    return TaskResult(out, warnings.items, frames.counted, tracks if tracks else None)


class _Frames:
    """Frames from ``w0`` on, up to and including the first at or past ``w1`` (which closes
    the last pair), never one at or past ``end``. A frame whose time is equal to or before the
    previous frame's is dropped (``duplicate_timestamps`` / ``backwards_timestamps``).
    ``counted``: the frames yielded that lie in the window (not the one closing it)."""

    def __init__(self, it: Iterator[Any], task: Task, warnings: Warnings) -> None:
        self.it, self.task, self.warnings, self.counted = it, task, warnings, 0

    def __iter__(self) -> Iterator[Any]:
        task, kind, last = self.task, self.task.kind, None
        for f in self.it:
            if task.end_ns is not None and f.t_ns >= task.end_ns:
                return
            if last is not None and f.t_ns <= last:
                what = "duplicate_timestamps" if f.t_ns == last else "backwards_timestamps"
                self.warnings.add(
                    what,
                    f"{kind}:{f.t_ns}",
                    f"{kind} frame at {f.t_ns / 1e9:.9f} s is "
                    + ("at the same time as" if f.t_ns == last else "before")
                    + f" the previous frame ({last / 1e9:.9f} s); dropped",
                )
                continue
            last = f.t_ns
            self.counted += task.w1_ns is None or f.t_ns < task.w1_ns
            yield f
            if task.w1_ns is not None and f.t_ns >= task.w1_ns:
                return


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


def _pair_fault(
    prev: Any, f: Any, view: Any, prev_view: Any, max_gap_ns: int | None, warnings: Warnings
) -> tuple[Any, bool]:
    """The sonar pair ``prev`` → ``f`` written failed without tracking, if it must be: a gap
    longer than ``max_gap_ns``, a change of geometry, an unreadable ping (``view`` None).
    Returns (the failed motion or None, whether LK's prior motion is void after it)."""
    from uwfuse.estimate.sonar import SonarMotion

    if max_gap_ns is not None and f.t_ns - prev.t_ns > max_gap_ns:
        _gap("sonar", prev.t_ns, f.t_ns, warnings)
        return SonarMotion.failed(prev.t_ns, f.t_ns), True
    if prev.image.shape != f.image.shape or not _same_geometry(prev.geometry, f.geometry):
        warnings.add(
            "sonar_geometry_changes",
            f.t_ns,
            f"sonar geometry changes at {f.t_ns / 1e9:.9f} s (image "
            f"{prev.image.shape} → {f.image.shape}): that pair is written with "
            "0 inliers",
        )
        return SonarMotion.failed(prev.t_ns, f.t_ns), True
    if view is None or prev_view is None:
        return SonarMotion.failed(prev.t_ns, f.t_ns), False
    return None, False


def _sonar_pairs(
    frames: _Frames, cfg: EstimateConfig, max_gap_ns: int | None, warnings: Warnings
) -> tuple[list, list]:
    """The sonar loop: a motion per consecutive ping pair, and the pairs' inlier tracks (or,
    with ``registration = "keyframe"``, :func:`~uwfuse.estimate.sonar_keyframes.keyframe_pairs`)."""
    from uwfuse.estimate.sonar import SonarEstimator

    if cfg.sonar.camera_aid:  # its second pass runs in this process too: import it now
        import scipy.optimize  # noqa: F401
    if cfg.sonar.registration == "keyframe":
        from uwfuse.estimate.sonar_keyframes import keyframe_pairs

        def fault(prev: Any, f: Any, view: Any, prev_view: Any) -> Any:
            return _pair_fault(prev, f, view, prev_view, max_gap_ns, warnings)[0]

        return keyframe_pairs(frames, cfg, warnings, fault)
    est = SonarEstimator(cfg.sonar)
    out: list = []
    tracks: list = []  # the sonar pairs' inlier tracks, for the camera's aid
    prev = prev_view = None
    prior, since = None, 0  # the last pair with a motion, and pairs since it
    for f in frames:
        view = est.view_or_skip(f, warnings)
        if prev is not None:
            bad, void = _pair_fault(prev, f, view, prev_view, max_gap_ns, warnings)
            if bad is not None:
                out.append(bad)
                if void:
                    prior = None  # the motion before a gap says nothing of the one after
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
    return out, tracks


def _camera_pairs(
    frames: _Frames,
    src: Any,
    cfg: EstimateConfig,
    max_gap_ns: int | None,
    warnings: Warnings,
    path: str,
) -> list:
    """The camera loop: a motion per consecutive frame pair (the tracker's own windows)."""
    from uwfuse.estimate.camera import CameraMotion, CameraTracker

    tracker = CameraTracker(cfg.camera, src.camera_info())
    shape0 = src.first_camera_shape  # the size every frame must have
    out: list = []
    prev_t = None
    for f in frames:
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
    return out
