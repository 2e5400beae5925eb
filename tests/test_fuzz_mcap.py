"""Hypothesis fuzz of the MCAP reader: byte flips in every record kind and truncations.

Property: opening and streaming a damaged file either gives frames (strictly increasing
stamps, no more than the intact file has, and any loss counted in ``warnings``) or raises
an :class:`~uwfuse.errors.UwfuseError` (an InputError); never another exception, never a
hang (a deadline per example). The default run is bounded (``max_examples`` 40); the
``slow`` profile runs ten times as many.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.test_faults_mcap import rechunk, tiny_mission, top_records
from uwfuse.errors import UwfuseError

#: MCAP opcodes → record names, every kind the writer puts at the top level
KINDS = {
    0x01: "header", 0x02: "footer", 0x03: "schema", 0x04: "channel", 0x06: "chunk",
    0x07: "message_index", 0x08: "chunk_index", 0x0B: "statistics", 0x0C: "metadata",
    0x0D: "metadata_index", 0x0E: "summary_offset", 0x0F: "data_end",
}  # fmt: skip


@pytest.fixture(scope="module")
def mcap_file(tmp_path_factory) -> tuple[bytes, dict[str, list[tuple[int, int]]], tuple]:
    """The tiny dive with small chunks: its bytes, (offset, length) of each record by kind,
    and what the intact file reads (camera stamps, sonar stamps)."""
    root = tiny_mission(tmp_path_factory.mktemp("fuzz_mcap") / "dive")
    p = rechunk(root / "mission.mcap", root / "small.mcap")
    data = p.read_bytes()
    by_kind: dict[str, list[tuple[int, int]]] = {}
    for off, op, n in top_records(data):
        by_kind.setdefault(KINDS.get(op, f"op{op}"), []).append((off, 9 + n))
    by_kind["magic"] = [(0, 8), (len(data) - 8, 8)]
    return data, by_kind, _read(p)


def _read(p: Path):
    from uwfuse.io.config import InputConfig
    from uwfuse.io.sources import open_source

    src = open_source(p, InputConfig())
    cam = [f.t_ns for f in src.iter_camera()] if src.has_camera() else []
    son = [f.t_ns for f in src.iter_sonar()] if src.has_sonar() else []
    for s in (src.camera_times, src.sonar_times):
        try:
            t = s()
        except UwfuseError:
            continue
        assert len(t) == 0 or int(t[-1]) - int(t[0]) < 10**12  # no wild span from the index
    src.streams()
    src.ground_truth()
    return cam, son, src


damage = st.tuples(
    st.sampled_from(sorted(KINDS.values()) + ["magic"]),
    st.integers(0, 10**6),  # which record of that kind
    st.lists(st.tuples(st.integers(0, 10**6), st.integers(1, 255)), min_size=1, max_size=3),
    st.one_of(st.none(), st.integers(0, 10**7)),  # truncation point
)


def _check(mcap_file, tmp_path: Path, d) -> None:
    data, by_kind, (cam0, son0, _) = mcap_file
    kind, which, flips, cut = d
    recs = by_kind.get(kind)
    b = bytearray(data)
    if recs:
        off, n = recs[which % len(recs)]
        for pos, x in flips:
            b[off + pos % n] ^= x
    if cut is not None:
        b = b[: cut % (len(b) + 1)]
    p = tmp_path / "fuzz.mcap"
    p.write_bytes(bytes(b))
    try:
        cam, son, src = _read(p)
    except UwfuseError:
        return
    for got, full in ((cam, cam0), (son, son0)):
        assert got == sorted(set(got))  # strictly increasing
        assert len(got) <= len(full)
        if len(got) < len(full):
            assert src.warnings.counts(), (kind, flips, cut, len(got), len(full))


#: the fixtures are built once per test, not per example, and a damaged file may read slowly
HEALTH = dict(suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@settings(max_examples=40, deadline=5000, **HEALTH)
@given(d=damage)
def test_mcap_reader_fuzz(mcap_file, tmp_path: Path, d) -> None:
    _check(mcap_file, tmp_path, d)


@pytest.mark.slow
@settings(max_examples=400, deadline=10000, **HEALTH)
@given(d=damage)
def test_mcap_reader_fuzz_long(mcap_file, tmp_path: Path, d) -> None:
    _check(mcap_file, tmp_path, d)


@pytest.mark.parametrize("kind", sorted(KINDS.values()) + ["magic"])
def test_every_record_kind_is_present_and_survives_a_flip(mcap_file, tmp_path, kind) -> None:
    """Each kind exists in the fuzzed file (so the fuzz reaches it) and one flip in the
    middle of each of its records keeps the property."""
    _, by_kind, _ = mcap_file
    assert by_kind.get(kind), f"no {kind} record in the test file"
    for i, (_off, n) in enumerate(by_kind[kind][:8]):
        _check(mcap_file, tmp_path, (kind, i, [(n // 2, 0x5A)], None))
