"""The public estimates CSVs between ``estimate`` and ``fuse`` (docs/design.md, "Public file
formats").

``sonar_estimates.csv``: ``t0, t1, dx_m, dy_m, dyaw_deg, inliers`` and, optionally,
``heave_dx, heave_dy, heave_dyaw_deg``: what the pair's x, y, yaw read per metre of body heave
(m/m, m/m, deg/m; ``uwfuse estimate`` writes them for a tilted fan, ``fuse`` removes that with
the camera's heave), and ``keyframe`` (0/1): 1 where ``t0`` is the keyframe the ping at
``t1`` was registered against (``[estimate.sonar] registration = "keyframe"``); rows of one
keyframe share its ``t0`` (their ``t1`` increasing), and ``fuse`` uses the last of them, the
one that ends at the next keyframe (docs/design.md, "Keyframe sonar pairs")
``camera_estimates.csv``: ``t0, t1, ux, uy, uz, droll_deg, dpitch_deg, dyaw_deg, inliers``

One row per consecutive frame pair (sonar keyframe rows: one per ping, against its keyframe),
times in decimal seconds printed from the integer ns exactly (nine fraction digits; read back
exactly, any number of digits), motion of t1 seen from the body frame at t0, angles in degrees
in the file and radians in memory. A pair whose estimation failed has ``inliers = 0`` and
empty motion fields (NaN in memory); a pair may also carry a motion with 0 inliers (an
unreliable estimate, weighted as such). Users write these files from their own front ends, so
the reader validates every row and names the first bad one.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uwfuse.errors import InputError
from uwfuse.io.atomic import atomic_open
from uwfuse.io.stamps import ns_to_seconds, ns_to_seconds_text, seconds_to_ns, seconds_to_ns_array

SONAR_FILE = "sonar_estimates.csv"
#: the sonar's own motion, without the camera's aid (``estimate``'s first pass; same columns):
#: what a sonar-only run fuses, so that baseline is the sonar alone
SONAR_ONLY_FILE = "sonar_only_estimates.csv"
CAMERA_FILE = "camera_estimates.csv"
#: the estimates folder's manifest (tool version, input, config, counts, the sensor mounts used)
MANIFEST_FILE = "manifest.json"
SONAR_COLUMNS = ("t0", "t1", "dx_m", "dy_m", "dyaw_deg", "inliers")
#: optional sonar columns: the pair's apparent (dx m, dy m, dyaw deg) per metre of body heave
HEAVE_COLUMNS = ("heave_dx", "heave_dy", "heave_dyaw_deg")
#: optional sonar column: 1 = the row's t0 is a keyframe other rows may share
KEYFRAME_COLUMN = "keyframe"
CAMERA_COLUMNS = ("t0", "t1", "ux", "uy", "uz", "droll_deg", "dpitch_deg", "dyaw_deg", "inliers")


@dataclass(frozen=True)
class SonarEstimates:
    """Sonar frame-to-frame motion (paper Eq. 5), body frame at t0.

    ``t0``, ``t1`` (N,) seconds, for arithmetic; ``dxy_m`` (N, 2) surge/sway metres;
    ``dyaw_rad`` (N,); ``inliers`` (N,) int. Failed pairs: inliers 0 and NaN motion.
    ``t0_ns``, ``t1_ns`` (N,) int64: the frames' stamps, exact (the files' times); None:
    ``t0``, ``t1`` rounded to the ns.
    """

    t0: np.ndarray
    t1: np.ndarray
    dxy_m: np.ndarray
    dyaw_rad: np.ndarray
    inliers: np.ndarray
    #: (N, 3) apparent (dx m, dy m, dyaw rad) per metre of body heave, or None (not given)
    heave: np.ndarray | None = None
    #: (N,) bool: t0 is a keyframe the row may share with others (None: no column, all
    #: consecutive pairs)
    keyframe: np.ndarray | None = None
    t0_ns: np.ndarray = None  # type: ignore[assignment]  # filled in __post_init__
    t1_ns: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        _fill_ns(self)

    def __len__(self) -> int:
        return len(self.t0)


@dataclass(frozen=True)
class CameraEstimates:
    """Camera frame-to-frame motion (paper Eq. 4), body frame at t0.

    ``u`` (N, 3) unit translation direction (NaN rows where failed); ``drpy_rad`` (N, 3)
    change of roll, pitch, yaw (Z-Y-X, rad); ``inliers`` (N,) int; ``t0``, ``t1`` (N,) s and
    ``t0_ns``, ``t1_ns`` (N,) int64 ns as in :class:`SonarEstimates`.
    """

    t0: np.ndarray
    t1: np.ndarray
    u: np.ndarray
    drpy_rad: np.ndarray
    inliers: np.ndarray
    t0_ns: np.ndarray = None  # type: ignore[assignment]  # filled in __post_init__
    t1_ns: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        _fill_ns(self)

    def __len__(self) -> int:
        return len(self.t0)

    def take(self, k: np.ndarray) -> CameraEstimates:
        """The rows ``k`` (indices or a mask)."""
        return CameraEstimates(
            self.t0[k], self.t1[k], self.u[k], self.drpy_rad[k], self.inliers[k],
            self.t0_ns[k], self.t1_ns[k],
        )  # fmt: skip


def _fill_ns(est: SonarEstimates | CameraEstimates) -> None:
    """Give a table built from seconds alone its ns stamps (the seconds rounded)."""
    for name in ("t0", "t1"):
        if getattr(est, name + "_ns") is None:
            object.__setattr__(est, name + "_ns", seconds_to_ns_array(getattr(est, name)))


def from_ns(t0_ns: np.ndarray, t1_ns: np.ndarray) -> dict[str, np.ndarray]:
    """The four time fields of an estimates table from int ns stamps: ``t0``, ``t1`` s
    (for arithmetic) and ``t0_ns``, ``t1_ns``; pass as keywords."""
    a, b = np.asarray(t0_ns, dtype=np.int64), np.asarray(t1_ns, dtype=np.int64)
    return {"t0": ns_to_seconds(a), "t1": ns_to_seconds(b), "t0_ns": a, "t1_ns": b}


def _fmt(x: float, spec: str) -> str:
    return "" if not math.isfinite(x) else format(x, spec)


def _printable(text: str) -> str:
    """``text`` with control characters escaped (an error message stays one line)."""
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in text)


def _write_rows(path: str | Path, columns: tuple[str, ...], rows: list[list[str]]) -> None:
    with atomic_open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(columns)
        w.writerows(rows)


def write_sonar_estimates(path: str | Path, est: SonarEstimates) -> None:
    """Atomically write ``sonar_estimates.csv`` (angles converted rad → deg here), with the
    heave and keyframe columns when ``est`` has them."""
    cols = SONAR_COLUMNS + (HEAVE_COLUMNS if est.heave is not None else ())
    cols += (KEYFRAME_COLUMN,) if est.keyframe is not None else ()
    _write_rows(path, cols, sonar_rows(est))


def sonar_rows(est: SonarEstimates) -> list[list[str]]:
    """Formatted CSV rows of sonar estimates (with the heave columns if it has them)."""
    rows = []
    for i in range(len(est)):
        ok = bool(np.isfinite(est.dxy_m[i]).all() and np.isfinite(est.dyaw_rad[i]))
        row = [
            ns_to_seconds_text(est.t0_ns[i]),
            ns_to_seconds_text(est.t1_ns[i]),
            _fmt(est.dxy_m[i, 0], ".6f") if ok else "",
            _fmt(est.dxy_m[i, 1], ".6f") if ok else "",
            _fmt(math.degrees(est.dyaw_rad[i]), ".6f") if ok else "",
            str(int(est.inliers[i]) if ok else 0),  # no motion: no inliers
        ]
        if est.heave is not None:
            h = est.heave[i]
            row += (
                [_fmt(h[0], ".6f"), _fmt(h[1], ".6f"), _fmt(math.degrees(h[2]), ".6f")]
                if ok
                else ["", "", ""]
            )
        if est.keyframe is not None:
            row.append("1" if est.keyframe[i] else "0")
        rows.append(row)
    return rows


def camera_rows(est: CameraEstimates) -> list[list[str]]:
    """Formatted CSV rows of camera estimates."""
    rows = []
    for i in range(len(est)):
        ok = bool(np.isfinite(est.u[i]).all() and np.isfinite(est.drpy_rad[i]).all())
        d = np.degrees(est.drpy_rad[i])
        rows.append(
            [ns_to_seconds_text(est.t0_ns[i]), ns_to_seconds_text(est.t1_ns[i])]
            + ([f"{v:.8f}" for v in est.u[i]] if ok else ["", "", ""])
            + ([f"{v:.6f}" for v in d] if ok else ["", "", ""])
            + [str(int(est.inliers[i]) if ok else 0)]
        )
    return rows


def write_camera_estimates(path: str | Path, est: CameraEstimates) -> None:
    """Atomically write ``camera_estimates.csv`` (angles converted rad → deg here)."""
    _write_rows(path, CAMERA_COLUMNS, camera_rows(est))


#: largest inlier count a row may carry (int32: a count of matched features)
MAX_INLIERS = 2**31 - 1


@dataclass(frozen=True)
class _Layout:
    """Where an estimates CSV keeps its columns: the ``header`` as read, the ``columns`` to
    read and their indices ``idx``, the ``motion`` columns (empty only where inliers = 0)
    and the columns that may be empty."""

    header: list[str]
    columns: tuple[str, ...]
    idx: list[int]
    motion: list[str]
    may_be_empty: set[str]


def _layout(
    path: Path, header: list[str], columns: tuple[str, ...], optional: tuple[str, ...]
) -> _Layout:
    """The :class:`_Layout` of a file with ``header``; :class:`InputError` when a required
    column is missing."""
    missing = [c for c in columns if c not in header]
    if missing:
        shown = _printable(", ".join(header))
        raise InputError(f"{path}: missing column(s) {', '.join(missing)} (header: {shown})")
    motion = [c for c in columns if c not in ("t0", "t1", "inliers")]
    if optional and all(c in header for c in optional):
        columns = columns + optional
    may_be_empty = set(motion) | set(optional)
    idx = [header.index(c) for c in columns]
    return _Layout(header, columns, idx, motion, may_be_empty)


def _cell(at: str, c: str, s: str, may_be_empty: set[str]) -> float:
    """The value of cell ``s`` (stripped) of column ``c``: a finite float, NaN where empty
    and allowed to be; ``at`` names file and line in the :class:`InputError`."""
    if s == "":
        if c not in may_be_empty:
            raise InputError(f"{at}: column {c} is empty")
        return math.nan
    try:
        v = float(s)
    except ValueError:
        raise InputError(f"{at}: column {c}: not a number: {s!r}") from None
    if not math.isfinite(v):
        raise InputError(f"{at}: column {c}: {s} is not finite")
    return v


def _time_cell(at: str, c: str, s: str) -> int:
    """The time in cell ``s`` (stripped) of column ``c`` as exact integer ns."""
    if s == "":
        raise InputError(f"{at}: column {c} is empty")
    try:
        return seconds_to_ns(s)
    except ValueError as e:
        raise InputError(f"{at}: column {c}: {e}") from None


def _row_values(at: str, row: list[str], lay: _Layout) -> dict[str, float]:
    """Column → value of one non-blank data row, validated: field count, numbers, an
    inlier count, t1 > t0, motion present where inliers > 0. The times ``t0``, ``t1`` are
    exact integer ns."""
    if len(row) < len(lay.header):
        raise InputError(f"{at}: {len(row)} fields, expected {len(lay.header)}")
    vals: dict[str, float] = {
        c: _time_cell(at, c, row[j].strip())
        if c in ("t0", "t1")
        else _cell(at, c, row[j].strip(), lay.may_be_empty)
        for c, j in zip(lay.columns, lay.idx, strict=True)
    }
    n = vals["inliers"]
    if not 0 <= n <= MAX_INLIERS or n != int(n):
        raw = row[lay.header.index("inliers")]
        raise InputError(f"{at}: column inliers: {raw!r} is not a count in 0…{MAX_INLIERS}")
    if vals["t1"] <= vals["t0"]:
        t0, t1 = (ns_to_seconds_text(int(vals[c])) for c in ("t0", "t1"))
        raise InputError(f"{at}: t1 ≤ t0 ({t1} ≤ {t0})")
    if n > 0 and any(math.isnan(vals[c]) for c in lay.motion):
        empty = [c for c in lay.motion if math.isnan(vals[c])]
        raise InputError(f"{at}: column {empty[0]} is empty but inliers = {int(n)}")
    return vals


def _check_t0_increasing(
    path: Path, t0_ns: np.ndarray, lines: list[int], t1_ns: np.ndarray, shared: np.ndarray | None
) -> None:
    """:class:`InputError` naming the first row whose t0 (ns) is not after the previous row's
    (equal is fine between two rows ``shared`` marks, a keyframe's, if t1 increases)."""
    if len(t0_ns) > 1:
        ok = np.zeros(len(t0_ns) - 1, dtype=bool)
        if shared is not None:
            ok = shared[1:] & shared[:-1] & (np.diff(t0_ns) == 0) & (np.diff(t1_ns) > 0)
        bad = np.nonzero((np.diff(t0_ns) <= 0) & ~ok)[0]
        if len(bad):
            k = bad[0] + 1
            now, before = ns_to_seconds_text(t0_ns[k]), ns_to_seconds_text(t0_ns[k - 1])
            raise InputError(f"{path}: line {lines[k]}: t0 not increasing ({now} after {before})")


def _read_table(
    path: Path, columns: tuple[str, ...], optional: tuple[str, ...] = (), flag: str = ""
) -> dict[str, np.ndarray]:
    """Read a CSV with the given columns (extra columns ignored), validating every row.

    Motion columns may be empty only where ``inliers`` is 0; ``optional`` columns are read
    when the header has all of them (empty cells: NaN). Raises :class:`InputError` naming
    file, line (of the file, 1-based: the header is line 1; blank lines count) and column.
    The returned ``"line"`` array holds each row's line number; ``"t0"``, ``"t1"`` are
    seconds and ``"t0_ns"``, ``"t1_ns"`` the exact int64 ns they were read as. ``flag``: a
    0/1 column read when the header has it (rows it marks may share t0).
    """
    if not path.exists():
        raise InputError(f"{path}: file not found")
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:  # a leading BOM is dropped
            reader = csv.reader(fh)
            try:
                header = [h.strip() for h in next(reader)]
            except StopIteration:
                raise InputError(f"{path}: empty file (no header)") from None
            lay = _layout(path, header, columns, optional)
            if flag in header:
                lay = _Layout(header, lay.columns + (flag,), lay.idx + [header.index(flag)],
                              lay.motion, lay.may_be_empty)  # fmt: skip
            data: dict[str, list[float]] = {c: [] for c in lay.columns}
            lines: list[int] = []
            for row in reader:
                if not row or all(not x.strip() for x in row):
                    continue
                at = f"{path}: line {reader.line_num}"
                vals = _row_values(at, row, lay)
                if flag in vals and vals[flag] not in (0.0, 1.0):
                    raise InputError(f"{at}: column {flag}: {vals[flag]!r} is not 0 or 1")
                for c in lay.columns:
                    data[c].append(vals[c])
                lines.append(reader.line_num)
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text CSV file") from None
    except csv.Error as e:
        raise InputError(f"{path}: malformed CSV: {e}") from None
    out = {c: np.asarray(v, dtype=float) for c, v in data.items() if c not in ("t0", "t1")}
    for c in ("t0", "t1"):
        out[c + "_ns"] = np.asarray(data[c], dtype=np.int64)
        out[c] = ns_to_seconds(out[c + "_ns"])
    out["line"] = np.asarray(lines, dtype=np.int64)
    shared = out[flag] == 1 if flag in out else None
    _check_t0_increasing(path, out["t0_ns"], lines, out["t1_ns"], shared)
    return out


def read_sonar_estimates(path: str | Path) -> SonarEstimates:
    """Read and validate ``sonar_estimates.csv`` (degrees → radians here)."""
    d = _read_table(Path(path), SONAR_COLUMNS, HEAVE_COLUMNS, KEYFRAME_COLUMN)
    inl = d["inliers"].astype(np.int64)
    dxy = np.stack([d["dx_m"], d["dy_m"]], axis=1) if len(inl) else np.zeros((0, 2))
    dyaw = np.radians(d["dyaw_deg"])
    failed = ~(np.isfinite(dxy).all(axis=1) & np.isfinite(dyaw))
    dxy[failed] = np.nan
    dyaw[failed] = np.nan
    heave = None
    if HEAVE_COLUMNS[0] in d:  # empty cells: no correction
        heave = np.nan_to_num(
            np.column_stack([d["heave_dx"], d["heave_dy"], np.radians(d["heave_dyaw_deg"])])
        ).reshape(-1, 3)
    keyframe = d[KEYFRAME_COLUMN] == 1 if KEYFRAME_COLUMN in d else None
    return SonarEstimates(
        d["t0"], d["t1"], dxy, dyaw, inl, heave, keyframe, t0_ns=d["t0_ns"], t1_ns=d["t1_ns"]
    )


def read_camera_estimates(path: str | Path) -> CameraEstimates:
    """Read and validate ``camera_estimates.csv`` (degrees → radians here).

    The direction ``u`` is renormalised to unit length; a zero vector with inliers > 0 is an
    error.
    """
    path = Path(path)
    d = _read_table(path, CAMERA_COLUMNS)
    inl = d["inliers"].astype(np.int64)
    n = len(inl)
    u = np.stack([d["ux"], d["uy"], d["uz"]], axis=1) if n else np.zeros((0, 3))
    drpy = (
        np.radians(np.stack([d["droll_deg"], d["dpitch_deg"], d["dyaw_deg"]], axis=1))
        if n
        else np.zeros((0, 3))
    )
    with np.errstate(over="ignore"):
        norm = np.linalg.norm(u, axis=1)
    finite = np.isfinite(u).all(axis=1)
    bad = np.nonzero(finite & ~(norm > 1e-9))[0]
    if len(bad):
        line = int(d["line"][bad[0]])
        raise InputError(f"{path}: line {line}: direction (ux, uy, uz) has zero length")
    big = np.nonzero(finite & ~np.isfinite(norm))[0]
    if len(big):
        line = int(d["line"][big[0]])
        raise InputError(f"{path}: line {line}: direction (ux, uy, uz) is too long (overflows)")
    with np.errstate(invalid="ignore", divide="ignore"):
        u = u / norm[:, None]
    failed = ~(np.isfinite(u).all(axis=1) & np.isfinite(drpy).all(axis=1))
    u[failed] = np.nan
    drpy[failed] = np.nan
    return CameraEstimates(d["t0"], d["t1"], u, drpy, inl, d["t0_ns"], d["t1_ns"])
