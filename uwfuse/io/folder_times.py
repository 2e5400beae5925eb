"""Frame times of a mission folder's streams: ``times.csv`` (file or frame, t) and
camera.yaml's ``start_time + i / fps`` (docs/design.md, "Folder input").

Times in the CSVs are float seconds; the arrays returned hold integer nanoseconds.
"""

from __future__ import annotations

import csv
import logging
from pathlib import Path
from typing import Any

import numpy as np

from uwfuse.errors import InputError
from uwfuse.io.config import InputConfig
from uwfuse.io.sensors import number
from uwfuse.io.stamps import drop_outliers, seconds_to_ns

__all__ = ["fps_times", "listed_files", "read_times", "video_frame_times"]

log = logging.getLogger("uwfuse")

#: one parsed CSV row: (1-based file line, cells)
Row = tuple[int, list[str]]


def read_times(
    path: Path, key: str, warnings: Any = None, cfg: InputConfig | None = None
) -> tuple[list[str], np.ndarray]:
    """times.csv → (keys, t_ns). ``key`` is the first column name ('file' or 'frame').

    Times are exact decimal seconds (:func:`~uwfuse.io.stamps.seconds_to_ns`); one that is
    not a finite number in range is an :class:`InputError` naming its line. With
    ``warnings``, times far outside the stream's are dropped (``outlier_timestamp``, the rule
    of :mod:`uwfuse.io.stamps`). Rows out of time order are sorted (stable; warning
    ``reordered_timestamps``), rows with a time equal to an earlier row's are dropped, the
    first kept (``duplicate_timestamps``).
    Without ``warnings`` (video frame numbers) such times are an error. Messages name file
    lines (1-based, the header is line 1, blank lines count)."""
    rows = _csv_rows(path)
    ik, it = _columns(path, rows[0][1], key)
    keys, t, lines = _parse_rows(path, rows[1:], ik, it)
    if warnings is not None:
        keys, t, lines = _drop_outlier_rows(path, keys, t, lines, warnings, cfg)
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        if warnings is None:
            first = int(np.nonzero(np.diff(t) <= 0)[0][0]) + 1
            raise InputError(f"{path}: line {lines[first]}: times must increase")
        keys, t, lines = _sort_rows(path, keys, t, lines, warnings)
        keys, t = _drop_repeats(path, keys, t, lines, warnings)
    return keys, t


def _csv_rows(path: Path) -> list[Row]:
    """Every row of the CSV file ``path`` with its line number (at least the header)."""
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            rows = [(reader.line_num, r) for r in reader]
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text CSV file") from None
    if not rows:
        raise InputError(f"{path}: empty file")
    return rows


def _columns(path: Path, cells: list[str], key: str) -> tuple[int, int]:
    """Indices of columns ``key`` and ``t`` in the header ``cells``."""
    header = [h.strip().lstrip("\ufeff").strip() for h in cells]
    if key not in header or "t" not in header:
        raise InputError(f"{path}: need columns {key}, t (header: {', '.join(header)})")
    return header.index(key), header.index("t")


def _parse_rows(
    path: Path, rows: list[Row], ik: int, it: int
) -> tuple[list[str], np.ndarray, list[int]]:
    """(keys, t_ns, file lines) of the non-blank data ``rows``, in file order."""
    keys, ts, lines = [], [], []
    for line, r in rows:
        if not r or all(not x.strip() for x in r):
            continue
        try:
            ts.append(seconds_to_ns(r[it]))
        except IndexError:
            raise InputError(f"{path}: line {line}: no column t in {r!r}") from None
        except ValueError as e:
            raise InputError(f"{path}: line {line}: bad time: {e}") from None
        keys.append(r[ik].strip())
        lines.append(line)
    return keys, np.asarray(ts, dtype=np.int64), lines


def _drop_outlier_rows(
    path: Path,
    keys: list[str],
    t: np.ndarray,
    lines: list[int],
    warnings: Any,
    cfg: InputConfig | None,
) -> tuple[list[str], np.ndarray, list[int]]:
    """The rows whose times are not outliers (:func:`~uwfuse.io.stamps.drop_outliers`)."""
    names = [f"line {n}" for n in lines]
    keep = drop_outliers(t, cfg or InputConfig(), warnings, str(path), names)
    if not keep.all():
        t, lines = t[keep], [n for n, ok in zip(lines, keep, strict=True) if ok]
        keys = [k for k, ok in zip(keys, keep, strict=True) if ok]
    return keys, t, lines


def _sort_rows(
    path: Path, keys: list[str], t: np.ndarray, lines: list[int], warnings: Any
) -> tuple[list[str], np.ndarray, list[int]]:
    """The rows sorted by time (stable), a ``reordered_timestamps`` warning for each row
    earlier than the one before it in the file."""
    order = np.argsort(t, kind="stable")
    back = np.nonzero(np.diff(t) < 0)[0]
    for j in back:
        warnings.add(
            "reordered_timestamps",
            int(t[j + 1]),
            f"{path}: line {lines[j + 1]}: time {t[j + 1] / 1e9:.9f} s is before the "
            f"previous row's ({t[j] / 1e9:.9f} s); frames sorted by time",
        )
    return [keys[i] for i in order], t[order], [lines[i] for i in order]


def _drop_repeats(
    path: Path, keys: list[str], t: np.ndarray, lines: list[int], warnings: Any
) -> tuple[list[str], np.ndarray]:
    """The sorted rows without those repeating the previous row's time (warning
    ``duplicate_timestamps``), the first of each time kept."""
    dup = np.nonzero(np.diff(t) == 0)[0] + 1
    for j in dup:
        warnings.add(
            "duplicate_timestamps",
            f"{path.parent.name}:{lines[j]}",
            f"{path}: {keys[j]}: time {t[j] / 1e9:.9f} s repeats {keys[j - 1]}'s; dropped",
        )
    keep = np.ones(len(t), bool)
    keep[dup] = False
    return [k for k, ok in zip(keys, keep, strict=True) if ok], t[keep]


def listed_files(
    d: Path, times: Path, warnings: Any, cfg: InputConfig
) -> tuple[list[Path], np.ndarray]:
    """The frame files of ``d`` that ``times`` (file, t) lists, and their times (ns)."""
    keys, t = read_times(times, "file", warnings, cfg)
    files = [d / k for k in keys]
    missing = [f for f in files if not f.exists()]
    if missing:
        raise InputError(f"{times}: listed file not found: {missing[0]}")
    return files, t


def video_frame_times(times: Path, n: int) -> np.ndarray:
    """Times (ns) of a video's frames from ``times`` (frame, t); frames numbered 0, 1, 2, ...
    in order. Of more times than the video's ``n`` frames (0: unknown) the extra are
    ignored, with a warning."""
    keys, t = read_times(times, "frame")
    try:
        idx = [int(k) for k in keys]
    except ValueError:
        raise InputError(f"{times}: column frame must hold frame numbers") from None
    if idx != list(range(len(idx))):
        raise InputError(f"{times}: frames must be 0, 1, 2, ... in order")
    if n and len(t) > n:
        log.warning("%s: %d times for %d video frames; extra times ignored", times, len(t), n)
        t = t[:n]
    return t


def fps_times(y: dict[str, Any], n: int, no_fps: str, where: Path) -> np.ndarray:
    """Times (ns) of ``n`` frames at camera.yaml's ``start_time + i / fps``; ``no_fps`` is
    the error when camera.yaml has no fps."""
    if "fps" not in y:
        raise InputError(no_fps)
    fps = number(y, "fps", f"{where}: ")
    t0 = number(y, "start_time", f"{where}: ", 0.0)
    if not 0 < fps <= 1e6 or abs(t0) > 9e9:
        raise InputError(
            f"{where}: need 0 < fps ≤ 1e6 and |start_time| ≤ 9e9 s, got fps {fps}, start_time {t0}"
        )
    return np.round((t0 + np.arange(n) / fps) * 1e9).astype(np.int64)
