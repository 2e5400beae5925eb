"""The vehicle's own navigation sensors: depth and attitude samples and their CSV files.

The same two files are a mission folder's optional inputs and the estimates folder's
navigation tables (``uwfuse estimate`` copies what the input has, in its time window, so
``fuse`` reads every measurement from one folder):

- ``depth.csv``: ``t, depth_m[, sigma_m]``: ``t`` seconds since the UNIX epoch (``%.9f``);
  ``depth_m`` the depth of the vehicle's body origin below the surface, m, positive down
  (world NED z); ``sigma_m`` its standard deviation, m (optional; else ``[fuse.depth]``).
- ``attitude.csv``: ``t, roll_deg, pitch_deg[, yaw_deg]``: the body (FRD) in the world (NED)
  as Z-Y-X Euler angles, deg, as ``ground_truth.csv``; ``yaw_deg`` optional (an AHRS's
  magnetic heading, unusable near the poles; an empty cell is no heading).

Rows in time order; a row that is not numbers, not finite, or out of order is an
:class:`~uwfuse.errors.InputError` naming its line. In memory times are int ns, angles rad.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uwfuse.errors import InputError
from uwfuse.io.atomic import atomic_open
from uwfuse.io.stamps import seconds_to_ns

DEPTH_FILE = "depth.csv"
ATTITUDE_FILE = "attitude.csv"
DEPTH_COLUMNS = ("t", "depth_m")
DEPTH_OPTIONAL = ("sigma_m",)
ATTITUDE_COLUMNS = ("t", "roll_deg", "pitch_deg")
ATTITUDE_OPTIONAL = ("yaw_deg",)
#: the navigation sensors, in the order ``--sensors`` lists them
NAV_SENSORS = ("depth", "attitude")


@dataclass(frozen=True)
class DepthSamples:
    """Depth of the body origin, ``depth_m`` (N,) m positive down (NED z), at ``t_ns`` (N,)
    int64; ``sigma_m`` (N,) m or None (the config's)."""

    t_ns: np.ndarray
    depth_m: np.ndarray
    sigma_m: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t_ns)

    def window(self, start_ns: int | None, end_ns: int | None) -> DepthSamples:
        """The samples with ``start_ns ≤ t < end_ns``."""
        k = _in_window(self.t_ns, start_ns, end_ns)
        s = None if self.sigma_m is None else self.sigma_m[k]
        return DepthSamples(self.t_ns[k], self.depth_m[k], s)


@dataclass(frozen=True)
class AttitudeSamples:
    """Roll and pitch (N,) rad of the body (FRD) in the world (NED), Z-Y-X, at ``t_ns``;
    ``yaw_rad`` (N,) or None (no heading; NaN where a sample has none)."""

    t_ns: np.ndarray
    roll_rad: np.ndarray
    pitch_rad: np.ndarray
    yaw_rad: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t_ns)

    def window(self, start_ns: int | None, end_ns: int | None) -> AttitudeSamples:
        """The samples with ``start_ns ≤ t < end_ns``."""
        k = _in_window(self.t_ns, start_ns, end_ns)
        y = None if self.yaw_rad is None else self.yaw_rad[k]
        return AttitudeSamples(self.t_ns[k], self.roll_rad[k], self.pitch_rad[k], y)

    def gravity_body(self) -> np.ndarray:
        """(N, 3) unit direction of gravity (world down) in the body frame: the third row of
        R_world_body, ``(−sin p, sin r cos p, cos r cos p)``; independent of yaw."""
        r, p = self.roll_rad, self.pitch_rad
        return np.column_stack([-np.sin(p), np.sin(r) * np.cos(p), np.cos(r) * np.cos(p)])


@dataclass(frozen=True)
class NavInputs:
    """The navigation samples a dive log (or an estimates folder) holds; None: not there."""

    depth: DepthSamples | None = None
    attitude: AttitudeSamples | None = None

    def sensors(self) -> tuple[str, ...]:
        """The navigation sensors with samples, in :data:`NAV_SENSORS` order."""
        n = {"depth": len(self.depth or ()), "attitude": len(self.attitude or ())}
        return tuple(s for s in NAV_SENSORS if n[s] > 0)

    def window(self, start_ns: int | None, end_ns: int | None) -> NavInputs:
        d, a = self.depth, self.attitude
        return NavInputs(
            None if d is None else d.window(start_ns, end_ns),
            None if a is None else a.window(start_ns, end_ns),
        )


def _in_window(t: np.ndarray, start_ns: int | None, end_ns: int | None) -> np.ndarray:
    k = np.ones(len(t), dtype=bool)
    if start_ns is not None:
        k &= t >= start_ns
    if end_ns is not None:
        k &= t < end_ns
    return k


def _fmt_t(t_ns: int) -> str:
    t_ns = int(t_ns)
    sign = "-" if t_ns < 0 else ""
    a = abs(t_ns)
    return f"{sign}{a // 1_000_000_000}.{a % 1_000_000_000:09d}"


def _write(path: str | Path, columns: list[str], rows: list[list[str]]) -> None:
    with atomic_open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(columns)
        w.writerows(rows)


def write_depth(path: str | Path, d: DepthSamples) -> None:
    """Atomically write ``depth.csv`` (with ``sigma_m`` where ``d`` has it)."""
    cols = list(DEPTH_COLUMNS) + (["sigma_m"] if d.sigma_m is not None else [])
    rows = []
    for i in range(len(d)):
        row = [_fmt_t(d.t_ns[i]), f"{d.depth_m[i]:.6f}"]
        if d.sigma_m is not None:
            row.append(f"{d.sigma_m[i]:.6f}")
        rows.append(row)
    _write(path, cols, rows)


def write_attitude(path: str | Path, a: AttitudeSamples) -> None:
    """Atomically write ``attitude.csv`` (deg; ``yaw_deg`` where ``a`` has a heading)."""
    cols = list(ATTITUDE_COLUMNS) + (["yaw_deg"] if a.yaw_rad is not None else [])
    rows = []
    for i in range(len(a)):
        row = [
            _fmt_t(a.t_ns[i]),
            f"{math.degrees(a.roll_rad[i]):.6f}",
            f"{math.degrees(a.pitch_rad[i]):.6f}",
        ]
        if a.yaw_rad is not None:
            y = float(a.yaw_rad[i])
            row.append(f"{math.degrees(y):.6f}" if math.isfinite(y) else "")
        rows.append(row)
    _write(path, cols, rows)


def _read_table(
    path: Path, required: tuple[str, ...], optional: tuple[str, ...]
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(t_ns (N,), column → float array) of a nav CSV; optional columns where present (NaN
    for an empty cell); InputError naming the first bad line."""
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read: {e}") from None
    if not rows:
        raise InputError(f"{path}: empty file (header {', '.join(required)} expected)")
    head = [c.strip() for c in rows[0]]
    missing = [c for c in required if c not in head]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)} (has {', '.join(head)})")
    cols = [c for c in required[1:] + optional if c in head]
    idx = {c: head.index(c) for c in ("t", *cols)}
    t = np.empty(len(rows) - 1, dtype=np.int64)
    vals = {c: np.empty(len(rows) - 1) for c in cols}
    for i, row in enumerate(rows[1:]):
        line = i + 2
        try:
            t[i] = seconds_to_ns(row[idx["t"]])
            for c in cols:
                cell = row[idx[c]].strip() if idx[c] < len(row) else ""
                if cell == "" and c in optional:
                    vals[c][i] = math.nan
                    continue
                v = float(cell)
                if not math.isfinite(v):
                    raise ValueError(f"{c} not finite")
                vals[c][i] = v
        except (ValueError, IndexError) as e:
            raise InputError(f"{path}: line {line}: bad row {row!r}: {e}") from None
        if i and t[i] <= t[i - 1]:
            raise InputError(f"{path}: line {line}: time does not increase")
    return t, vals


def read_depth(path: str | Path) -> DepthSamples:
    """Read ``depth.csv`` (see the module doc)."""
    p = Path(path)
    t, v = _read_table(p, DEPTH_COLUMNS, DEPTH_OPTIONAL)
    sigma = v.get("sigma_m")
    if sigma is not None and np.isnan(sigma).all():
        sigma = None
    if sigma is not None and not (sigma > 0).all():  # NaN (an empty cell) fails too
        raise InputError(f"{p}: sigma_m must be > 0 on every row (or empty on all)")
    return DepthSamples(t, v["depth_m"], sigma)


def read_attitude(path: str | Path) -> AttitudeSamples:
    """Read ``attitude.csv`` (see the module doc); degrees → rad."""
    p = Path(path)
    t, v = _read_table(p, ATTITUDE_COLUMNS, ATTITUDE_OPTIONAL)
    yaw = v.get("yaw_deg")
    if yaw is not None and np.isnan(yaw).all():
        yaw = None
    return AttitudeSamples(
        t,
        np.radians(v["roll_deg"]),
        np.radians(v["pitch_deg"]),
        None if yaw is None else np.radians(yaw),
    )


def read_nav_dir(folder: str | Path) -> NavInputs:
    """The ``depth.csv`` / ``attitude.csv`` of a folder, each None where absent."""
    d = Path(folder)
    dp, ap = d / DEPTH_FILE, d / ATTITUDE_FILE
    return NavInputs(
        read_depth(dp) if dp.is_file() else None,
        read_attitude(ap) if ap.is_file() else None,
    )


def write_nav_dir(folder: str | Path, nav: NavInputs) -> list[str]:
    """Write the non-empty tables of ``nav`` into ``folder``; returns the file names."""
    d = Path(folder)
    out = []
    if nav.depth is not None and len(nav.depth):
        write_depth(d / DEPTH_FILE, nav.depth)
        out.append(DEPTH_FILE)
    if nav.attitude is not None and len(nav.attitude):
        write_attitude(d / ATTITUDE_FILE, nav.attitude)
        out.append(ATTITUDE_FILE)
    return out
