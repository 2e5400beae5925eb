"""Trajectory and ground-truth files: ``trajectory.csv``, ``trajectory_cov.npy``, TUM, and
``ground_truth.csv`` (docs/design.md, "Public file formats").

In memory a :class:`Trajectory` holds its stamps as int64 ns (and float seconds for
arithmetic), NED metres, roll/pitch/yaw in radians and
the N×6×6 marginal covariances in GTSAM's tangent order and (body) frame. The files carry
degrees and the world-frame position covariance (m²); conversion happens here only. Times
in the files are decimal seconds printed from the ns exactly (nine fraction digits) and read
back exactly (:func:`~uwfuse.io.stamps.seconds_to_ns`), so a stamp survives a round trip.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from uwfuse.errors import InputError
from uwfuse.geodesy import Origin, world_to_latlon
from uwfuse.geometry import (
    ROT,
    matrix_to_quat_wxyz_batch,
    matrix_to_rpy_batch,
    quat_wxyz_to_matrix_batch,
    rpy_to_matrix_batch,
    world_position_covariance,
)
from uwfuse.io.atomic import atomic_open, atomic_path
from uwfuse.io.stamps import (
    MAX_ABS_S,
    ns_to_seconds,
    ns_to_seconds_text,
    seconds_to_ns,
    seconds_to_ns_array,
)

TRAJECTORY_COLUMNS = (
    "t", "x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg", "qw", "qx", "qy", "qz",
    "cov_xx", "cov_xy", "cov_xz", "cov_yy", "cov_yz", "cov_zz",
    "sd_roll_deg", "sd_pitch_deg", "sd_yaw_deg",
)  # fmt: skip
GROUND_TRUTH_COLUMNS = ("t", "x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg")
#: columns ``trajectory.csv`` gains when the world frame's origin on Earth is known: WGS84
#: degrees (uwfuse.geodesy), printed to 1e-9° (0.1 mm)
LATLON_COLUMNS = ("latitude_deg", "longitude_deg")


@dataclass(frozen=True)
class Trajectory:
    """A 6-DOF trajectory: body FRD in world NED.

    ``t`` (N,) s, for arithmetic; ``positions_xyz`` (N, 3) m; ``orientations_rpy`` (N, 3)
    rad (Z-Y-X); ``cov6`` (N, 6, 6) GTSAM tangent order [rx, ry, rz, tx, ty, tz], body frame,
    or None; ``t_ns`` (N,) int64: the stamps, exact, what the files carry (None: ``t``
    rounded to the ns). Build one from ns stamps with :meth:`from_ns`.
    """

    t: np.ndarray
    positions_xyz: np.ndarray
    orientations_rpy: np.ndarray
    cov6: np.ndarray | None = None
    t_ns: np.ndarray = None  # type: ignore[assignment]  # filled in __post_init__

    def __post_init__(self) -> None:
        if self.t_ns is None:
            object.__setattr__(self, "t_ns", seconds_to_ns_array(self.t))
        if len(self.t_ns) != len(self.t):
            raise ValueError(f"trajectory: {len(self.t_ns)} ns stamps for {len(self.t)} times")

    @classmethod
    def from_ns(
        cls,
        t_ns: np.ndarray,
        positions_xyz: np.ndarray,
        orientations_rpy: np.ndarray,
        cov6: np.ndarray | None = None,
    ) -> Trajectory:
        """A trajectory stamped ``t_ns`` (int ns); ``t`` is their seconds."""
        t_ns = np.asarray(t_ns, dtype=np.int64)
        return cls(ns_to_seconds(t_ns), positions_xyz, orientations_rpy, cov6, t_ns)

    def take(self, idx: np.ndarray) -> Trajectory:
        """The nodes ``idx`` (indices or a mask), covariances and stamps kept."""
        cov = None if self.cov6 is None else self.cov6[idx]
        return Trajectory(
            self.t[idx], self.positions_xyz[idx], self.orientations_rpy[idx], cov, self.t_ns[idx]
        )

    def __len__(self) -> int:
        return len(self.t)

    @property
    def rotations(self) -> np.ndarray:
        """(N, 3, 3) body → world rotation matrices."""
        return rpy_to_matrix_batch(self.orientations_rpy)

    @property
    def orientations_quat_wxyz(self) -> np.ndarray:
        return matrix_to_quat_wxyz_batch(self.rotations)

    @property
    def position_cov_world(self) -> np.ndarray | None:
        """(N, 3, 3) world-frame position covariance, m²."""
        if self.cov6 is None:
            return None
        return world_position_covariance(self.rotations, self.cov6)

    def check(self) -> None:
        """Raise InputError unless timestamps are strictly increasing and values finite."""
        if len(self.t) > 1 and not np.all(np.diff(self.t_ns) > 0):
            i = int(np.nonzero(np.diff(self.t_ns) <= 0)[0][0])
            raise InputError(f"trajectory: timestamps not increasing at node {i + 1}")
        if not (np.isfinite(self.positions_xyz).all() and np.isfinite(self.orientations_rpy).all()):
            raise InputError("trajectory: non-finite pose values")


def trajectory_frame(traj: Trajectory, origin: Origin | None = None) -> pd.DataFrame:
    """The ``trajectory.csv`` table of a trajectory (degrees, world position covariance),
    with :data:`LATLON_COLUMNS` at the end where the world frame's ``origin`` is given."""
    n = len(traj)
    q = traj.orientations_quat_wxyz if n else np.zeros((0, 4))
    d = {
        "t": traj.t,
        "x_m": traj.positions_xyz[:, 0],
        "y_m": traj.positions_xyz[:, 1],
        "z_m": traj.positions_xyz[:, 2],
        # + 0.0 turns -0.0 into 0.0
        "roll_deg": np.degrees(traj.orientations_rpy[:, 0]) + 0.0,
        "pitch_deg": np.degrees(traj.orientations_rpy[:, 1]) + 0.0,
        "yaw_deg": np.degrees(traj.orientations_rpy[:, 2]) + 0.0,
        "qw": q[:, 0],
        "qx": q[:, 1],
        "qy": q[:, 2],
        "qz": q[:, 3],
    }
    P = traj.position_cov_world if n else None
    if traj.cov6 is not None and P is not None:
        sd = np.degrees(
            np.sqrt(np.maximum(np.diagonal(traj.cov6[:, ROT, ROT], axis1=1, axis2=2), 0))
        )
        for name, (i, j) in zip(
            ("cov_xx", "cov_xy", "cov_xz", "cov_yy", "cov_yz", "cov_zz"),
            ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)),
            strict=True,
        ):
            d[name] = P[:, i, j]
        d["sd_roll_deg"], d["sd_pitch_deg"], d["sd_yaw_deg"] = sd[:, 0], sd[:, 1], sd[:, 2]
    else:
        for name in TRAJECTORY_COLUMNS[11:]:
            d[name] = np.full(n, np.nan)
    columns = list(TRAJECTORY_COLUMNS)
    if origin is not None:
        d["latitude_deg"], d["longitude_deg"] = world_to_latlon(traj.positions_xyz, origin)
        columns += LATLON_COLUMNS
    return pd.DataFrame(d, columns=columns)


def _write_table(path: str | Path, df: pd.DataFrame, t_ns: np.ndarray, time_col: str = "t") -> None:
    """Atomically write a numeric table: ``time_col`` the stamps ``t_ns`` in seconds, exactly
    (:func:`~uwfuse.io.stamps.ns_to_seconds_text`, docs/design.md), the rest at ``%.9g``,
    NaN as an empty field. One format string per row: ~3× faster than pandas."""
    cols = list(df.columns)
    a = df.to_numpy(dtype=float)
    nan_cols = [j for j in range(a.shape[1]) if np.isnan(a[:, j]).all()]
    fmt = ",".join(
        ""
        if j in nan_cols
        else ("%s" if c == time_col else "%.9f" if c in LATLON_COLUMNS else "%.9g")
        for j, c in enumerate(cols)
    )
    keep = [j for j in range(a.shape[1]) if j not in nan_cols]
    rows = a[:, keep].astype(object)
    if time_col in cols:
        rows[:, keep.index(cols.index(time_col))] = [ns_to_seconds_text(v) for v in t_ns]
    with atomic_open(path, "w", newline="", encoding="utf-8") as fh:
        fh.write(",".join(cols) + "\n")
        if len(rows):
            fh.write("\n".join([fmt % tuple(r) for r in rows.tolist()]))
            fh.write("\n")


def cov_path_for(trajectory_path: str | Path) -> Path:
    """``…/trajectory.csv`` → ``…/trajectory_cov.npy`` beside it (``<stem>_cov.npy``)."""
    p = Path(trajectory_path)
    return p.with_name(p.stem + "_cov.npy")


def write_trajectory(
    path: str | Path,
    traj: Trajectory,
    cov_path: str | Path | None = None,
    origin: Origin | None = None,
) -> None:
    """Atomically write ``trajectory.csv`` (with latitude and longitude where the world
    frame's ``origin`` is given) and, if ``cov_path``, ``trajectory_cov.npy``."""
    _write_table(path, trajectory_frame(traj, origin), traj.t_ns)
    if cov_path is not None and traj.cov6 is not None:
        with atomic_path(cov_path) as tmp:
            with open(tmp, "wb") as fh:
                np.save(fh, np.ascontiguousarray(traj.cov6, dtype=np.float64))


def read_trajectory(path: str | Path, cov_path: str | Path | None = None) -> Trajectory:
    """Read ``trajectory.csv`` (and optionally its ``trajectory_cov.npy``)."""
    df = _read_csv(Path(path), TRAJECTORY_COLUMNS[:7])
    cov6 = None
    if cov_path is not None and Path(cov_path).exists():
        cov6 = np.load(cov_path)
        if cov6.shape != (len(df), 6, 6):
            raise InputError(f"{cov_path}: shape {cov6.shape}, expected ({len(df)}, 6, 6)")
    return _checked_trajectory(df, cov6)


def _checked_trajectory(df: pd.DataFrame, cov6: np.ndarray | None = None) -> Trajectory:
    """The checked :class:`Trajectory` of a table from :func:`_read_csv` (degrees → radians;
    the ``t`` column's exact ns in ``df.attrs["t_ns"]``)."""
    traj = Trajectory.from_ns(
        df.attrs["t_ns"],
        df[["x_m", "y_m", "z_m"]].to_numpy(float),
        np.radians(df[["roll_deg", "pitch_deg", "yaw_deg"]].to_numpy(float)),
        cov6,
    )
    traj.check()
    return traj


def _read_csv(path: Path, required: tuple[str, ...]) -> pd.DataFrame:
    if not path.exists():
        raise InputError(f"{path}: file not found")
    try:
        df = pd.read_csv(path, encoding="utf-8-sig", dtype={"t": str})
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
        why = " ".join(str(e).split())
        raise InputError(f"{path}: not a readable CSV: {why}") from None
    df.columns = [str(c).strip() for c in df.columns]
    missing = [c for c in required if c not in df.columns]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)}")
    raw_t = df["t"].astype(str).tolist() if "t" in required else []
    for c in required:
        col = pd.to_numeric(df[c], errors="coerce")
        v = col.to_numpy(float)
        bad = np.nonzero(~np.isfinite(v))[0]
        if len(bad):
            line = _file_line(path, int(bad[0]))
            raise InputError(f"{path}: line {line}: column {c}: not a finite number")
        far = np.nonzero(np.abs(v) > (MAX_ABS_S if c == "t" else 1e12))[0]
        if len(far):
            line = _file_line(path, int(far[0]))
            raise InputError(f"{path}: line {line}: column {c}: {v[far[0]]:g} is out of range")
        df[c] = col
        if c == "t":  # the exact stamps, from the text (the float column is checked above)
            df.attrs["t_ns"] = _exact_ns(path, raw_t, lambda i: _file_line(path, i))
    return df


def _exact_ns(path: Path, texts: list[str], line_of) -> np.ndarray:
    """(N,) int64 ns of time texts, exactly; InputError naming the file line
    (``line_of(row)``) of the first that is not a time."""
    out = np.empty(len(texts), dtype=np.int64)
    for i, text in enumerate(texts):
        try:
            out[i] = seconds_to_ns(text)
        except ValueError as e:
            raise InputError(f"{path}: line {line_of(i)}: column t: {e}") from None
    return out


def _file_line(path: Path, row: int) -> int:
    """File line (1-based, the header is line 1) of data row ``row`` (0-based) of a CSV that
    pandas read, which skips blank lines."""
    with path.open(encoding="utf-8", errors="replace") as fh:
        filled = (n for n, text in enumerate(fh, start=1) if text.strip())
        next(filled, None)  # the header
        for i, n in enumerate(filled):
            if i == row:
                return n
    return row + 2  # pragma: no cover (pandas read that row)


def write_ground_truth(path: str | Path, traj: Trajectory) -> None:
    """Atomically write ``ground_truth.csv`` (t, position m, roll/pitch/yaw degrees)."""
    _write_table(path, trajectory_frame(traj)[list(GROUND_TRUTH_COLUMNS)], traj.t_ns)


def read_ground_truth(path: str | Path) -> Trajectory:
    """Read ``ground_truth.csv`` into a :class:`Trajectory` without covariances."""
    return _checked_trajectory(_read_csv(Path(path), GROUND_TRUTH_COLUMNS))


def write_tum(path: str | Path, traj: Trajectory) -> None:
    """Atomically write a TUM trajectory (``t tx ty tz qx qy qz qw``) that evo reads."""
    q = traj.orientations_quat_wxyz
    with atomic_open(path, "w", encoding="utf-8") as fh:
        for i in range(len(traj)):
            p = traj.positions_xyz[i]
            fh.write(
                f"{ns_to_seconds_text(traj.t_ns[i])} {p[0]:.9f} {p[1]:.9f} {p[2]:.9f} "
                f"{q[i, 1]:.9f} {q[i, 2]:.9f} {q[i, 3]:.9f} {q[i, 0]:.9f}\n"
            )


def load_columns(path: str | Path, n_cols: int, what: str) -> np.ndarray:
    """A whitespace-separated numeric table with exactly ``n_cols`` columns ('#' comments),
    as (N, n_cols); InputError naming the file otherwise (TUM, KITTI)."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: file not found")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
            a = np.loadtxt(path, comments="#", ndmin=2, encoding="utf-8-sig")
    except (ValueError, UnicodeDecodeError) as e:
        why = " ".join(str(e).split())
        raise InputError(f"{path}: not a {what} file: {why}") from None
    if a.size == 0:
        raise InputError(f"{path}: no data rows ({what})")
    if a.shape[1] != n_cols:
        raise InputError(f"{path}: {a.shape[1]} columns, {what} has {n_cols}")
    bad = np.nonzero(~np.isfinite(a).all(axis=1) | (np.abs(a) > 1e12).any(axis=1))[0]
    if len(bad):
        raise InputError(
            f"{path}: line {_text_line(path, int(bad[0]))}: not finite numbers in range"
        )
    return a


def _text_line(path: Path, row: int) -> int:
    """File line (1-based) of data row ``row`` of a whitespace table (comments, blank lines
    skipped as ``np.loadtxt`` does)."""
    with path.open(encoding="utf-8-sig", errors="replace") as fh:
        data = (n for n, text in enumerate(fh, 1) if text.split("#", 1)[0].strip())
        for i, n in enumerate(data):
            if i == row:
                return n
    return row + 1  # pragma: no cover


def read_tum(path: str | Path) -> Trajectory:
    """Read a TUM trajectory file (``t tx ty tz qx qy qz qw``; '#' comments allowed)."""
    a = load_columns(path, 8, "TUM trajectory")
    qn = np.linalg.norm(a[:, 4:8], axis=1)
    bad = np.nonzero(~(qn > 1e-9))[0]
    if len(bad):
        line = _text_line(Path(path), int(bad[0]))
        raise InputError(f"{path}: line {line}: quaternion (qx, qy, qz, qw) has zero length")
    R = quat_wxyz_to_matrix_batch(a[:, [7, 4, 5, 6]])
    path = Path(path)
    firsts = _first_tokens(path)
    if len(firsts) != len(a):  # pragma: no cover (loadtxt read the same lines)
        raise InputError(f"{path}: {len(firsts)} time fields for {len(a)} rows")
    t_ns = _exact_ns(path, firsts, lambda i: _text_line(path, i))
    traj = Trajectory.from_ns(t_ns, a[:, 1:4], matrix_to_rpy_batch(R))
    traj.check()
    return traj


def _first_tokens(path: Path) -> list[str]:
    """The first field of every data row of a whitespace table (comments and blank lines
    skipped as ``np.loadtxt`` does): the times of a TUM file as written."""
    with path.open(encoding="utf-8-sig", errors="replace") as fh:
        rows = (text.split("#", 1)[0].split() for text in fh)
        return [r[0] for r in rows if r]
