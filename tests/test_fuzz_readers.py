"""Hypothesis fuzz of the text readers: estimates CSVs, camera/sonar times.csv, ground
truth CSV and TUM, config TOML (including binary garbage).

Property: each reader returns a result or raises an :class:`~uwfuse.errors.UwfuseError`
(InputError / ConfigError) whose message is one line; never another exception (no
UnicodeDecodeError, OverflowError, ZeroDivisionError, ...), never a hang (a deadline per
example). Default run: 40 examples per reader; ``slow``: ten times as many.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uwfuse.errors import UwfuseError

CFG = dict(deadline=3000, suppress_health_check=[HealthCheck.function_scoped_fixture])
FAST = settings(max_examples=40, **CFG)
LONG = settings(max_examples=400, **CFG)

#: cell text: numbers as a careless or hostile writer might put them
numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**25), 10**25).map(str),
    st.sampled_from(["", " ", "nan", "-inf", "1e30", "1e-400", "0x10", "1_000", "--1", "١"]),
    st.text(max_size=6),
)


def rows_of(header: list[str]) -> st.SearchStrategy[str]:
    """CSV text: a (sometimes BOM-prefixed, sometimes altered) header and 0–6 rows."""
    row = st.lists(numbers, min_size=max(len(header) - 2, 0), max_size=len(header) + 1)
    head = st.one_of(
        st.just(",".join(header)),
        st.just("\ufeff" + ",".join(header)),
        st.lists(st.sampled_from([*header, "x", ""]), max_size=len(header) + 1).map(",".join),
    )
    return st.tuples(head, st.lists(row.map(",".join), max_size=6)).map(
        lambda hr: "\n".join([hr[0], *hr[1]]) + "\n"
    )


def _write(tmp_path: Path, name: str, content: str | bytes) -> Path:
    p = tmp_path / name
    if isinstance(content, str):
        p.write_text(content, encoding="utf-8", errors="surrogatepass")
    else:
        p.write_bytes(content)
    return p


def _holds(fn, p: Path) -> None:
    try:
        fn(p)
    except UwfuseError as e:
        assert "\n" not in str(e), str(e)


def _cam(p: Path) -> None:
    from uwfuse.io.estimates import read_camera_estimates

    est = read_camera_estimates(p)
    assert np.all(est.inliers >= 0)
    ok = est.inliers > 0
    assert np.allclose(np.linalg.norm(est.u[ok], axis=1), 1.0)


def _son(p: Path) -> None:
    from uwfuse.io.estimates import read_sonar_estimates

    assert np.all(read_sonar_estimates(p).inliers >= 0)


def _times(p: Path) -> None:
    from uwfuse.io.folder_times import read_times
    from uwfuse.io.warnings import Warnings

    _keys, t = read_times(p, "file", Warnings())
    assert t.dtype == np.int64 and np.all(np.diff(t) > 0)


def _gt(p: Path) -> None:
    from uwfuse.io.trajectory import read_ground_truth

    tr = read_ground_truth(p)
    assert np.isfinite(tr.positions_xyz).all() and np.isfinite(tr.orientations_rpy).all()


def _tum(p: Path) -> None:
    from uwfuse.io.trajectory import read_tum

    tr = read_tum(p)
    assert np.isfinite(tr.orientations_rpy).all()


def _toml(p: Path) -> None:
    from uwfuse.config import load_config

    load_config(p)


CAM_H = ["t0", "t1", "ux", "uy", "uz", "droll_deg", "dpitch_deg", "dyaw_deg", "inliers"]
SON_H = ["t0", "t1", "dx_m", "dy_m", "dyaw_deg", "inliers"]
GT_H = ["t", "x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg"]

tum_text = st.lists(st.lists(numbers, min_size=7, max_size=9).map(" ".join), max_size=5).map(
    "\n".join
)
toml_text = st.one_of(
    st.binary(max_size=200),
    st.tuples(
        st.sampled_from(["input", "fuse", "estimate", "sim", "input.fan", "bogus"]),
        st.sampled_from(
            ["max_chunk_mib", "max_image_mpx", "stamp_slack_s", "outlier_factor", "range_max_m"]
        ),
        st.sampled_from(["0", "-1", "inf", "nan", "1e308", '"x"', "[1]", "9223372036854775807"]),
    ).map(lambda t: f"[{t[0]}]\n{t[1]} = {t[2]}\n"),
    st.text(max_size=80),
)

READERS = {
    "camera_estimates.csv": (_cam, rows_of(CAM_H)),
    "sonar_estimates.csv": (_son, rows_of(SON_H)),
    "times.csv": (_times, rows_of(["file", "t"])),
    "ground_truth.csv": (_gt, rows_of(GT_H)),
    "gt.tum": (_tum, tum_text),
    "cfg.toml": (_toml, toml_text),
}


def _case(name: str, long: bool):
    fn, text = READERS[name]

    @(LONG if long else FAST)
    @given(content=st.one_of(text, st.binary(max_size=200)))
    def test(tmp_path: Path, content) -> None:
        _holds(fn, _write(tmp_path, name, content))

    return test


for _name in READERS:
    _id = _name.replace(".", "_")
    globals()[f"test_fuzz_{_id}"] = _case(_name, False)
    globals()[f"test_fuzz_{_id}_long"] = pytest.mark.slow(_case(_name, True))
