"""Counted, de-duplicated warnings of one run (faults in the input that do not stop it)."""

from __future__ import annotations

import logging
from typing import Any

#: (kind, key) pairs already logged by this process: a fault seen by several tasks (or by the
#: reader and again by the pipeline) is logged once
_LOGGED: set[tuple[str, str]] = set()
_PER_KIND: dict[str, int] = {}
#: warnings of one kind logged at WARNING before the rest go to DEBUG
LOG_PER_KIND = 5


def reset_warning_log() -> None:
    """Forget which warnings were logged (at the start of each run)."""
    _LOGGED.clear()
    _PER_KIND.clear()


class Warnings:
    """Counted, de-duplicated warnings of one run: ``kind`` → {``key``: message}.

    ``key`` identifies the fault (e.g. the frame time or the byte offset), so a fault seen by
    two overlapping tasks counts once and merging is order-independent. Kinds used:
    ``skipped_frames``, ``duplicate_timestamps``, ``backwards_timestamps``,
    ``reordered_timestamps``, ``outlier_timestamp``, ``oversized_frames``, ``gaps``,
    ``sonar_geometry_changes``, ``mcap_truncated``, ``mcap_corrupt_chunks``,
    ``mcap_corrupt_summary``, ``mcap_oversized_chunks``, ``assumed_mounts``,
    ``camera_frame_not_optical``, ``mount_disagrees_with_tf``, ``dvl_frame_by_name``.
    """

    def __init__(self) -> None:
        self.items: dict[str, dict[str, str]] = {}

    def add(self, kind: str, key: Any, message: str, level: int = 30) -> None:
        """Record (and log once per process, at ``level``, default WARNING) one fault."""
        k = str(key)
        self.items.setdefault(kind, {}).setdefault(k, message)
        if (kind, k) not in _LOGGED:
            _LOGGED.add((kind, k))
            n = _PER_KIND[kind] = _PER_KIND.get(kind, 0) + 1
            lg = logging.getLogger("uwfuse")
            if n <= LOG_PER_KIND:
                lg.log(level, "%s", message)
            else:  # an hour of dropped frames must not flood stderr: the count is in the summary
                lg.debug("%s", message)
            if n == LOG_PER_KIND:
                lg.log(level, "(further %s warnings at -v only; all are counted)", kind)

    def merge(self, other: Warnings | dict[str, dict[str, str]] | None) -> None:
        """Union with another run's warnings (no logging)."""
        if other is None:
            return
        items = other.items if isinstance(other, Warnings) else other
        for kind, d in items.items():
            mine = self.items.setdefault(kind, {})
            for k, msg in d.items():
                mine.setdefault(k, msg)

    def counts(self) -> dict[str, int]:
        return {k: len(v) for k, v in sorted(self.items.items())}

    def summary(self, examples: int = 3) -> dict[str, dict[str, Any]]:
        """``{kind: {"count": n, "examples": [first few messages by key]}}`` (manifest.json)."""

        def order(k: str):
            try:
                return (0, int(k), k)
            except ValueError:
                return (1, 0, k)

        return {
            kind: {"count": len(d), "examples": [d[k] for k in sorted(d, key=order)[:examples]]}
            for kind, d in sorted(self.items.items())
        }
