"""Frame times a reader can prove: exact text seconds, outlier stamps, header-stamp order.

Rules (every dropped frame is counted once, by a key naming that frame):

- **Outliers** (``outlier_timestamp``): a time more than ``max(outlier_factor × IQR,
  outlier_min_s)`` below the first or above the third quartile of its stream's times
  (``[input]`` config) is dropped. Far-off stamps (negative, 68 years ahead) then cannot
  stretch the span of a dive or push the frames after them out of order. In an MCAP file a
  header stamp more than ``stamp_slack_s`` from its own log time is an outlier too.
- **Order**: frames are released in header-stamp order from a window of
  :data:`WINDOW_S` seconds of log time or :data:`WINDOW_MSGS` messages; a frame whose stamp
  equals the one before is dropped (``duplicate_timestamps``), one still before it (later
  than the window allows) too (``backwards_timestamps``).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterable, Iterator
from decimal import Decimal, InvalidOperation
from typing import Any

import numpy as np

from uwfuse.io.config import InputConfig
from uwfuse.io.warnings import Warnings

#: log-time span (s) and message count of the window header stamps are sorted in
WINDOW_S = 2.0
WINDOW_MSGS = 256
#: |time| limit of a stamp (s): int64 nanoseconds reach year 2262
MAX_ABS_S = 9.2e9


def seconds_to_ns(text: str) -> int:
    """Decimal seconds text → integer ns, exactly (``1700000000.033333333`` keeps every
    digit; exponent notation too), rounded half away from zero to the ns.

    ``ValueError`` for text that is not a finite number or is beyond ±:data:`MAX_ABS_S`."""
    try:
        d = Decimal(text.strip())
    except InvalidOperation:
        raise ValueError(f"not a number: {text!r}") from None
    if not d.is_finite():
        raise ValueError(f"not a finite time: {text!r}")
    if abs(d) > Decimal(MAX_ABS_S):
        raise ValueError(f"time {text.strip()} s is out of range (|t| ≤ {MAX_ABS_S:g} s)")
    ns = (d * 1_000_000_000).quantize(Decimal(1), rounding="ROUND_HALF_UP")
    return int(ns)


def outlier_fence(t: np.ndarray, cfg: InputConfig) -> tuple[float, float]:
    """(lo, hi) ns: the times of a stream outside which a frame is an outlier (module
    docstring); everything is kept for fewer than 4 times."""
    if len(t) < 4:
        return -math.inf, math.inf
    q1, q3 = np.percentile(np.asarray(t, dtype=np.float64), [25.0, 75.0])
    margin = max(cfg.outlier_factor * (q3 - q1), cfg.outlier_min_s * 1e9)
    return q1 - margin, q3 + margin


def drop_outliers(
    t: np.ndarray, cfg: InputConfig, warnings: Warnings, where: str, keys: list[str]
) -> np.ndarray:
    """Mask of the times in ``t`` (ns) to keep; each outlier warns ``outlier_timestamp``
    under ``keys[i]`` (a name of that frame, e.g. its file line)."""
    lo, hi = outlier_fence(t, cfg)
    keep = (t >= lo) & (t <= hi)
    for i in np.nonzero(~keep)[0]:
        warnings.add(
            "outlier_timestamp",
            keys[i],
            f"{where}: {keys[i]}: time {t[i] / 1e9:.9f} s is far outside the stream's "
            f"({lo / 1e9:.3f} … {hi / 1e9:.3f} s); dropped",
        )
    return keep


def in_stamp_order(
    items: Iterable[tuple[int, int, str, Any]], warnings: Warnings, where: str, kind: str
) -> Iterator[tuple[int, str, Any]]:
    """``(log_ns, stamp_ns, key, payload)`` in log-time order → ``(stamp_ns, key, payload)``
    in stamp order, sorted within the window of the module docstring; equal or late stamps
    dropped and counted under the frame's ``key``."""
    heap: list[tuple[int, int, str, Any]] = []
    window = int(WINDOW_S * 1e9)
    last: int | None = None
    seq = 0

    def release() -> Iterator[tuple[int, str, Any]]:
        nonlocal last
        t, _, key, payload = heapq.heappop(heap)
        if last is not None and t <= last:
            same = t == last
            warnings.add(
                "duplicate_timestamps" if same else "backwards_timestamps",
                key,
                f"{where}: {kind} frame at {t / 1e9:.9f} s is "
                + ("at the same time as" if same else "before")
                + f" the previous frame ({last / 1e9:.9f} s); dropped",
            )
            return
        last = t
        yield t, key, payload

    for log_t, t, key, payload in items:
        heapq.heappush(heap, (t, seq, key, payload))
        seq += 1
        while heap and (heap[0][0] < log_t - window or len(heap) > WINDOW_MSGS):
            yield from release()
    while heap:
        yield from release()


def offset_ns(seconds: float) -> int:
    """A sensor's clock offset (``[input] camera_time_offset_s`` / ``sonar_time_offset_s``)
    in integer ns: added to each of that sensor's times as read."""
    return int(round(float(seconds) * 1e9))


def unshifted_window(
    start_ns: int | None, end_ns: int | None, off_ns: int
) -> tuple[int | None, int | None]:
    """A window of shifted times (``stamp + off_ns``) as a window of the stamps read."""
    return (
        None if start_ns is None else start_ns - off_ns,
        None if end_ns is None else end_ns - off_ns,
    )
