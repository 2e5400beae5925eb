"""``estimate --resume``: every finished task is saved to ``OUT/.partial/<run key>/`` (JSON,
atomic; a sonar task's pair tracks beside it as ``.npz``), and a resumed run reuses the tasks
whose window matches under the same key: the input files' names, sizes and mtimes, the
config, topics, --start/--end and --max-gap (not ``workers``)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from uwfuse import __version__
from uwfuse.config import to_mapping
from uwfuse.estimate.config import EstimateConfig
from uwfuse.estimate.tasks import Task, TaskResult, run_task
from uwfuse.io.atomic import atomic_open, input_files_outside, remove_tree
from uwfuse.io.bag_reader import bag_sidecars, is_bag
from uwfuse.io.sources import input_files

log = logging.getLogger("uwfuse")
PARTIAL_DIR = ".partial"


def input_fingerprint(path: str | Path, output: str | Path | None = None) -> list:
    """(name, size, mtime_ns) of the input file (and a bag file's camera.yaml / sonar.yaml
    beside it) or of every file of an input folder, but the files of ``output`` (an output
    folder inside the input: see :func:`~uwfuse.io.atomic.is_output_file`)."""
    p = Path(path)
    out = []
    sidecars = bag_sidecars(p) if p.is_file() and is_bag(p) else []
    for f in input_files_outside(input_files(p), output) + sidecars:
        st = f.stat()
        name = "" if f == p else f.name if f in sidecars else str(f.relative_to(p))
        out.append([name, st.st_size, st.st_mtime_ns])
    return out


def run_key(path: str | Path, fingerprint: list, cfg: EstimateConfig, extra: dict) -> str:
    """The checkpoints' folder name: a hash of what the run's result depends on."""
    doc = {
        "version": __version__,
        "input": str(Path(path).resolve()),
        "files": fingerprint,
        "config": to_mapping(cfg),
        **extra,
    }
    blob = json.dumps(doc, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:20]


def checkpoint_dir(out: Path, key: str, resume: bool) -> Path:
    """``out/.partial/<key>``, created; other runs' checkpoints removed (all of them unless
    ``resume``)."""
    partial_root = out / PARTIAL_DIR
    if partial_root.is_symlink() or not resume:  # a link is never followed: only unlinked
        remove_tree(partial_root)
    elif partial_root.is_dir():
        for d in partial_root.iterdir():
            if d.name != key:  # another input/config: useless now
                remove_tree(d)
    ck_dir = partial_root / key
    if ck_dir.is_symlink():
        remove_tree(ck_dir)
    ck_dir.mkdir(parents=True, exist_ok=True)
    return ck_dir


def load_done(tasks: list[Task], ck_dir: Path, resume: bool) -> dict[int, TaskResult]:
    """The saved results of ``tasks`` (by index) that can be reused (none unless ``resume``)."""
    if not resume:
        return {}
    results = {}
    for i, t in enumerate(tasks):
        r = load_checkpoint(ck_dir / task_file(t), t)
        if r is not None:
            results[i] = r
    log.info(
        "estimate --resume: %d of %d tasks already done (%s)", len(results), len(tasks), ck_dir
    )
    return results


def run_and_save_job(job: tuple) -> TaskResult:
    """:func:`~uwfuse.estimate.tasks.run_task` of one picklable job for an executor, ``(path,
    cfg, topics, task, max_gap_ns, checkpoint)``, its result saved to the file ``checkpoint``
    before it is returned; its tracks go to a file beside it (so memory stays flat in mission
    length) and the result names that file."""
    *args, checkpoint = job
    task = args[3]
    r = run_task(*args)
    if r.tracks:
        kept = tracks_file(Path(checkpoint))
        save_tracks(kept, r.tracks)
        r = dataclasses.replace(r, tracks=str(kept))
    save_checkpoint(Path(checkpoint), task, r)
    return r


def task_file(task: Task) -> str:
    """A task's checkpoint file name."""
    return f"{task.kind}-{task.w0_ns}-{task.w1_ns}-{task.end_ns}.json"


def tracks_file(checkpoint: Path) -> Path:
    """The file beside a checkpoint holding its pair tracks."""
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
    """The pair tracks of a :class:`~uwfuse.estimate.tasks.TaskResult` (its list, or read
    from its file)."""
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


def save_checkpoint(path: Path, task: Task, r: TaskResult) -> None:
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


def load_checkpoint(path: Path, task: Task) -> TaskResult | None:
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
