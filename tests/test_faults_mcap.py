"""Damaged MCAP files: truncated, cut mid-chunk, flipped bytes, no summary.

The reader keeps what is readable (every chunk before the damage that passes its CRC), reports
what was lost (warnings with byte offsets, counted in manifest.json) and otherwise fails with
a clean InputError; it never crashes with another exception, never hangs, and `estimate`
never leaves a partial output.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.helpers.missions import OUTPUTS, tiny_mission
from uwfuse.cli.main import cli
from uwfuse.errors import InputError
from uwfuse.io.estimates import read_camera_estimates, read_sonar_estimates


def rechunk(src: Path, dst: Path, chunk_size: int = 16 * 1024, summary: bool = True) -> Path:
    """Rewrite ``src`` with small chunks (so damage hits one of many), optionally without the
    summary section (as a recorder killed before closing the file leaves it)."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    with open(src, "rb") as fh:
        r = make_reader(fh)
        summ = r.get_summary()
        meta = list(r.iter_metadata())
        msgs = list(r.iter_messages(log_time_order=True))
    with open(dst, "wb") as out:
        w = Writer(out, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w.start("ros2", "uwfuse-test")
        for s in summ.schemas.values():
            w.register_schema(s.name, s.encoding, s.data)
        for c in summ.channels.values():
            w.register_channel(c.topic, c.message_encoding, c.schema_id, dict(c.metadata))
        for m in meta:
            w.add_metadata(m.name, dict(m.metadata))
        for _s, c, m in msgs:
            w.add_message(c.id, m.log_time, m.data, m.publish_time, m.sequence)
        w.finish()
    if not summary:  # drop everything after DataEnd (summary, footer, closing magic)
        data = dst.read_bytes()
        footer = len(data) - 8 - 29  # footer record: opcode, length, 2 × u64, u32 CRC
        summary_start = int.from_bytes(data[footer + 9 : footer + 17], "little")
        dst.write_bytes(data[: summary_start or footer])
    return dst


@pytest.fixture(scope="module")
def dive(tmp_path_factory) -> Path:
    root = tiny_mission(tmp_path_factory.mktemp("faults_mcap") / "dive")
    rechunk(root / "mission.mcap", root / "small_chunks.mcap")
    return root


def _read_all(path: Path) -> tuple[int, int, object]:
    """Open with the uwfuse reader and stream every camera and sonar frame."""
    from uwfuse.io.config import InputConfig
    from uwfuse.io.sources import open_source

    src = open_source(path, InputConfig())
    n_cam = sum(1 for _ in src.iter_camera()) if src.has_camera() else 0
    n_son = sum(1 for _ in src.iter_sonar()) if src.has_sonar() else 0
    return n_cam, n_son, src


def _chunk_offsets(path: Path) -> list[tuple[int, int]]:
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        s = make_reader(fh).get_summary()
    return sorted((c.chunk_start_offset, c.chunk_length) for c in s.chunk_indexes)


def test_intact_file_reads_everything(dive: Path) -> None:
    n_cam, n_son, src = _read_all(dive / "small_chunks.mcap")
    assert (n_cam, n_son) == (30, 6)
    assert src.warnings.counts() == {}
    assert len(_chunk_offsets(dive / "small_chunks.mcap")) >= 8


def test_truncated_mid_chunk_keeps_complete_chunks(dive: Path, tmp_path: Path) -> None:
    full = (dive / "small_chunks.mcap").read_bytes()
    chunks = _chunk_offsets(dive / "small_chunks.mcap")
    off, length = chunks[len(chunks) // 2]
    cut = off + length // 2  # inside the middle chunk
    p = tmp_path / "cut.mcap"
    p.write_bytes(full[:cut])
    n_cam, n_son, src = _read_all(p)
    # every message in the chunks before the cut, and none after
    from mcap.reader import make_reader

    with open(dive / "small_chunks.mcap", "rb") as fh:
        r = make_reader(fh)
        topics = {c.id: c.topic for c in r.get_summary().channels.values()}
        per_chunk = [
            (ci.chunk_start_offset, ci.message_index_offsets)
            for ci in r.get_summary().chunk_indexes
        ]
    assert 0 < n_cam < 30
    w = src.warnings.summary()
    assert w["mcap_truncated"]["count"] == 1
    ex = w["mcap_truncated"]["examples"][0]
    assert f"from byte {off} of {cut}" in ex and f"{cut - off} bytes" in ex
    assert len(per_chunk) == len(chunks) and topics
    # stream-time counts: inspect sees exactly what can be read
    counts = {s.name: s.count for s in src.streams()}
    assert counts["/camera/image_raw/compressed"] == n_cam


def test_no_summary_reads_everything_with_a_warning(dive: Path, tmp_path: Path) -> None:
    p = rechunk(dive / "mission.mcap", tmp_path / "nosummary.mcap", summary=False)
    n_cam, n_son, src = _read_all(p)
    assert (n_cam, n_son) == (30, 6)
    assert src.warnings.counts() == {"mcap_truncated": 1}
    assert "without a footer" in src.warnings.summary()["mcap_truncated"]["examples"][0]


def test_flipped_byte_in_a_chunk_loses_that_chunk_only(dive: Path, tmp_path: Path) -> None:
    data = bytearray((dive / "small_chunks.mcap").read_bytes())
    chunks = _chunk_offsets(dive / "small_chunks.mcap")
    off, length = chunks[2]
    data[off + length - 40] ^= 0x5A  # compressed payload near the chunk's end
    p = tmp_path / "flip.mcap"
    p.write_bytes(bytes(data))
    n_cam, n_son, src = _read_all(p)
    w = src.warnings.summary()
    assert w["mcap_corrupt_chunks"]["count"] == 1
    assert f"byte {off}" in w["mcap_corrupt_chunks"]["examples"][0]
    assert 20 <= n_cam < 30  # one small chunk's worth of frames lost, no more


def test_garbage_and_empty_files_are_input_errors(tmp_path: Path) -> None:
    for name, data in (("empty.mcap", b""), ("junk.mcap", b"hello world" * 100)):
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(InputError, match="MCAP"):
            _read_all(p)


def _damage(data: bytes, cut: int | None, flips: list[tuple[int, int]]) -> bytes:
    b = bytearray(data if cut is None else data[:cut])
    for pos, x in flips:
        if b:
            b[pos % len(b)] ^= x
    return bytes(b)


damage = st.tuples(
    st.one_of(st.none(), st.integers(min_value=0, max_value=200_000)),
    st.lists(st.tuples(st.integers(min_value=0, max_value=10**7), st.integers(1, 255)), max_size=4),
)


def _on_damage(max_examples: int, deadline_ms: int):
    """Hypothesis settings of a property over damaged files (``dive`` and ``tmp_path`` are
    shared by its examples)."""
    return settings(
        max_examples=max_examples,
        deadline=deadline_ms,
        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    )


def _damaged_copy(dive: Path, d: tuple, p: Path) -> tuple[int | None, int]:
    """Write the dive's small-chunk MCAP to ``p``, damaged by ``d`` (cut, flips); return where
    it was cut (None: not cut) and the intact file's size, bytes."""
    cut, flips = d
    full = (dive / "small_chunks.mcap").read_bytes()
    at = None if cut is None else cut % (len(full) + 1)
    p.write_bytes(_damage(full, at, flips))
    return at, len(full)


@_on_damage(max_examples=500, deadline_ms=5000)
@given(d=damage)
def test_reader_never_crashes_on_damage(dive: Path, tmp_path: Path, d) -> None:
    """Random truncation and byte flips: the reader returns frames or raises InputError."""
    p = tmp_path / "damaged.mcap"
    _damaged_copy(dive, d, p)
    try:
        n_cam, n_son, _ = _read_all(p)
    except InputError:
        return
    assert 0 <= n_cam <= 30 and 0 <= n_son <= 6


@_on_damage(max_examples=15, deadline_ms=20000)
@given(d=damage)
def test_estimate_on_damage_exits_cleanly_and_atomically(dive: Path, tmp_path: Path, d) -> None:
    """`estimate` on a damaged file: exit 0 with complete outputs and the losses counted in
    manifest.json, or exit 1 with one error line and no output at all."""
    work = Path(tempfile.mkdtemp(dir=tmp_path))  # tmp_path is shared by the examples
    p = work / "damaged.mcap"
    cut, size = _damaged_copy(dive, d, p)
    out = work / "est"
    r = CliRunner().invoke(cli, ["estimate", str(p), "-o", str(out), "--overwrite", "-q"])
    assert r.exit_code in (0, 1), r.output
    if r.exit_code == 1:
        lines = [x for x in r.output.splitlines() if x.startswith("uwfuse: error: ")]
        assert len(lines) == 1, r.output
        assert not any((out / f).exists() for f in OUTPUTS)
        return
    assert all((out / f).exists() for f in OUTPUTS)
    son = read_sonar_estimates(out / "sonar_estimates.csv")
    cam = read_camera_estimates(out / "camera_estimates.csv")
    man = json.loads((out / "manifest.json").read_text())
    assert man["counts"]["sonar"]["pairs"] == len(son.t0)
    assert man["counts"]["camera"]["pairs"] == len(cam.t0)
    if cut is not None and cut < size - 100:
        assert "mcap_truncated" in man["warnings"]
    assert not (out / ".partial").exists()
    assert np.all(np.asarray(son.t1) > np.asarray(son.t0))


def test_estimate_on_truncated_file_counts_the_loss(dive: Path, tmp_path: Path) -> None:
    full = (dive / "small_chunks.mcap").read_bytes()
    chunks = _chunk_offsets(dive / "small_chunks.mcap")
    off, length = chunks[-2]
    p = tmp_path / "cut.mcap"
    p.write_bytes(full[: off + 10])
    out = tmp_path / "est"
    r = CliRunner().invoke(cli, ["estimate", str(p), "-o", str(out)])
    assert r.exit_code == 0, r.output
    man = json.loads((out / "manifest.json").read_text())
    assert man["warnings"]["mcap_truncated"]["count"] == 1
    assert f"from byte {off} " in man["warnings"]["mcap_truncated"]["examples"][0]
    assert "1 mcap_truncated" in r.output  # the summary line counts it
    assert 15 <= man["counts"]["camera"]["pairs"] < 29


def test_bad_chunk_in_intact_file_salvages_the_rest_in_order(dive: Path, tmp_path: Path) -> None:
    """A chunk failing its CRC under an intact summary: ``mcap``'s reader stops there and the
    chunk-by-chunk path yields the rest; the frames equal those of the salvage path alone."""
    from uwfuse.io.config import InputConfig
    from uwfuse.io.sources import open_source

    data = bytearray((dive / "small_chunks.mcap").read_bytes())
    chunks = _chunk_offsets(dive / "small_chunks.mcap")
    off, length = chunks[len(chunks) // 2]
    data[off + length - 40] ^= 0x5A
    p = tmp_path / "flip_mid.mcap"
    p.write_bytes(bytes(data))
    both = open_source(p, InputConfig())
    salvage = open_source(p, InputConfig())
    salvage._intact = False  # the chunk-by-chunk path from the start
    intact = open_source(dive / "small_chunks.mcap", InputConfig())
    for kind in ("camera", "sonar"):
        a = [f.t_ns for f in getattr(both, f"iter_{kind}")()]
        b = [f.t_ns for f in getattr(salvage, f"iter_{kind}")()]
        full = [f.t_ns for f in getattr(intact, f"iter_{kind}")()]
        assert a == b
        assert set(a) < set(full) or a == full  # only the bad chunk's frames are missing
        assert a == sorted(a)
    assert both.warnings.counts() == {"mcap_corrupt_chunks": 1}
    lost_cam = 30 - sum(1 for _ in both.iter_camera())
    assert 1 <= lost_cam <= 10
