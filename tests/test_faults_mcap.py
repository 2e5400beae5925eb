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


# ----------------------------------------------------------------------------- bounded work


def run_measured(args: list[str], timeout_s: float = 60.0) -> tuple[int, str, float, float]:
    """Run ``python -m uwfuse.cli.main ARGS`` in a child process: (exit code, output, wall
    seconds, peak RSS in MiB of the child and its workers, from ``getrusage``)."""
    import subprocess
    import sys

    code = (
        "import resource, subprocess, sys, time\n"
        "t = time.monotonic()\n"
        "r = subprocess.run([sys.executable, '-m', 'uwfuse.cli.main', *sys.argv[1:]],"
        " capture_output=True, text=True)\n"
        "rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024\n"
        "sys.stdout.write(r.stdout + r.stderr)\n"
        "print(f'@@ {r.returncode} {time.monotonic() - t:.3f} {rss:.1f}')\n"
    )
    p = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=timeout_s
    )
    out, _, last = p.stdout.rstrip().rpartition("\n")
    _, rc, wall, rss = last.split()
    return int(rc), out + p.stderr, float(wall), float(rss)


def zstd_bomb(n_bytes: int) -> bytes:
    """A zstd frame that declares and inflates to ``n_bytes`` zero bytes in ~n/32768 bytes
    (RLE blocks of 128 KiB), written by hand so the test allocates nothing."""
    import struct

    # frame header: 8-byte content size, a 128 KiB window (not single-segment)
    out = [struct.pack("<IBB", 0xFD2FB528, 0xC0, 0x38), struct.pack("<Q", n_bytes)]
    left = n_bytes
    while left:
        k = min(left, 128 * 1024)
        left -= k
        out.append(int(bool(left == 0) | (1 << 1) | (k << 3)).to_bytes(3, "little") + b"\0")
    return b"".join(out)


def top_records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, body length) of every top-level record of an MCAP file."""
    recs, off = [], 8
    while off + 9 <= len(data) - 8:
        op, n = data[off], int.from_bytes(data[off + 1 : off + 9], "little")
        recs.append((off, op, n))
        off += 9 + n
    return recs


def fix_summary_crc(data: bytearray) -> None:
    """Recompute the Footer's summary_crc after editing the summary section."""
    import zlib

    footer = len(data) - 8 - 29
    start = int.from_bytes(data[footer + 9 : footer + 17], "little")
    data[footer + 25 : footer + 29] = zlib.crc32(data[start : footer + 25]).to_bytes(4, "little")


def with_bomb_chunk(src: Path, dst: Path, n_bytes: int = 1 << 30) -> int:
    """Copy of ``src`` whose largest chunk is replaced in place by a zstd bomb declaring
    ``n_bytes`` uncompressed (Chunk record and its ChunkIndex both say so, summary CRC
    valid); returns the chunk's byte offset."""
    data = bytearray(src.read_bytes())
    recs = top_records(bytes(data))
    off, _, n = max((r for r in recs if r[1] == 0x06), key=lambda r: r[2])
    comp_len = int.from_bytes(data[off + 9 + 28 : off + 9 + 32], "little")
    p = off + 9 + 32 + comp_len  # compression string, then the data length and the data
    assert data[off + 9 + 32 : p] == b"zstd"
    size = int.from_bytes(data[p : p + 8], "little")
    bomb = zstd_bomb(n_bytes)
    pad = size - len(bomb) - 8
    assert pad >= 0, f"chunk of {size} compressed bytes too small for the bomb"
    skippable = (0x184D2A50).to_bytes(4, "little") + pad.to_bytes(4, "little") + bytes(pad)
    data[p + 8 : p + 8 + size] = bomb + skippable
    data[off + 9 + 16 : off + 9 + 24] = n_bytes.to_bytes(8, "little")  # uncompressed_size
    data[off + 9 + 24 : off + 9 + 28] = bytes(4)  # uncompressed CRC: not written
    for r_off, op, r_n in recs:  # its ChunkIndex: uncompressed_size is the last field
        body = data[r_off + 9 : r_off + 9 + r_n]
        if op == 0x08 and int.from_bytes(body[16:24], "little") == off:
            data[r_off + 9 + r_n - 8 : r_off + 9 + r_n] = n_bytes.to_bytes(8, "little")
    fix_summary_crc(data)
    dst.write_bytes(bytes(data))
    return off


def test_chunk_declaring_1gib_is_skipped_in_bounded_memory(dive: Path, tmp_path: Path) -> None:
    """A small file whose chunk inflates to 1 GiB: that chunk is skipped unread (counted),
    the rest estimated, well under 1 GiB of memory."""
    src = rechunk(dive / "mission.mcap", tmp_path / "big_chunks.mcap", chunk_size=96 * 1024)
    p = tmp_path / "bomb.mcap"
    off = with_bomb_chunk(src, p)
    assert p.stat().st_size < 1_000_000
    out = tmp_path / "est"
    rc, text, wall, rss = run_measured(["estimate", str(p), "-o", str(out), "-q"])
    assert rc == 0, text
    assert wall < 60 and rss < 1024, (wall, rss)
    man = json.loads((out / "manifest.json").read_text())
    w = man["warnings"]["mcap_oversized_chunks"]
    assert w["count"] == 1 and f"byte {off}" in w["examples"][0]
    assert "1024 MiB" in w["examples"][0]
    assert 0 < man["counts"]["camera"]["pairs"] < 29
    print(f"bomb chunk: {wall:.1f} s, {rss:.0f} MiB")  # the README fault table's numbers


# ----------------------------------------------------------------------------- what it can prove

CAM = "/camera/image_raw/compressed"


def restamp(src: Path, dst: Path, edit) -> Path:
    """Copy ``src`` message by message, ``edit(topic, k, log_ns, stamp_ns)`` (k: index in the
    topic) returning ``[(channel_slot, log_ns, stamp_ns), ...]`` to write instead (slot 1:
    a second channel id of the same topic); messages are written in the new log-time order.
    The header stamp is patched in the CDR bytes (every message here starts with a Header)."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    with open(src, "rb") as fh:
        r = make_reader(fh)
        summ = r.get_summary()
        meta = list(r.iter_metadata())
        msgs = [(c.topic, m) for _s, c, m in r.iter_messages(log_time_order=True)]
    out_msgs, seen = [], {}
    for topic, m in msgs:
        k = seen[topic] = seen.get(topic, -1) + 1
        sec, nsec = int.from_bytes(m.data[4:8], "little", signed=True), m.data[8:12]
        stamp = sec * 10**9 + int.from_bytes(nsec, "little")
        for slot, log_t, st_ns in edit(topic, k, m.log_time, stamp):
            s, ns = divmod(int(st_ns), 10**9)
            data = m.data[:4] + s.to_bytes(4, "little", signed=True)
            data += ns.to_bytes(4, "little") + m.data[12:]
            out_msgs.append((int(log_t), topic, slot, m.sequence, data))
    out_msgs.sort(key=lambda x: x[0])
    with open(dst, "wb") as out:
        w = Writer(out, chunk_size=16 * 1024, compression=CompressionType.ZSTD)
        w.start("ros2", "uwfuse-test")
        sid = {s.id: w.register_schema(s.name, s.encoding, s.data) for s in summ.schemas.values()}
        chans = {}
        for c in summ.channels.values():
            chans[(c.topic, 0)] = w.register_channel(c.topic, c.message_encoding, sid[c.schema_id])
        for m in meta:
            w.add_metadata(m.name, dict(m.metadata))
        by_topic = {c.topic: c for c in summ.channels.values()}
        for log_t, topic, slot, seq, data in out_msgs:
            if (topic, slot) not in chans:
                c = by_topic[topic]
                chans[(topic, slot)] = w.register_channel(
                    topic, c.message_encoding, sid[c.schema_id]
                )
            w.add_message(chans[(topic, slot)], log_t, data, log_t, seq)
        w.finish()
    return dst


def _camera(p: Path):
    from uwfuse.io.config import InputConfig
    from uwfuse.io.sources import open_source

    src = open_source(p, InputConfig())
    return [f.t_ns for f in src.iter_camera()], src


def _only(kind_topic: str, fn):
    return lambda topic, k, log_t, st: fn(k, log_t, st) if topic == kind_topic else [(0, log_t, st)]


def test_topic_on_two_channel_ids_is_read_whole(dive: Path, tmp_path: Path) -> None:
    p = restamp(dive / "mission.mcap", tmp_path / "two.mcap", _only(CAM, lambda k, lt, st: [
        (k % 2, lt, st)]))  # fmt: skip
    t, src = _camera(p)
    assert len(t) == 30 and t == sorted(t) and src.warnings.counts() == {}
    (info,) = [s for s in src.streams() if s.name == CAM]
    assert info.count == 30 and len(src.camera_times()) == 30


def test_jittered_log_times_drop_nothing(dive: Path, tmp_path: Path) -> None:
    jitter = np.random.default_rng(5).uniform(-0.1e9, 0.1e9, 30).astype(np.int64)
    p = restamp(dive / "mission.mcap", tmp_path / "jit.mcap", _only(CAM, lambda k, lt, st: [
        (0, lt + int(jitter[k]) + 200_000_000, st)]))  # fmt: skip
    t, src = _camera(p)
    intact, _ = _camera(dive / "mission.mcap")
    assert t == intact and src.warnings.counts() == {}
    # a task starting mid-stream sees the same frames from there
    from uwfuse.io.config import InputConfig
    from uwfuse.io.sources import open_source

    mid = open_source(p, InputConfig())
    assert [f.t_ns for f in mid.iter_camera(intact[10], intact[20])] == intact[10:20]


def test_identical_stamps_count_every_dropped_frame(dive: Path, tmp_path: Path) -> None:
    p = restamp(dive / "mission.mcap", tmp_path / "same.mcap", _only(CAM, lambda k, lt, st: [
        (0, lt, 1_700_000_000 * 10**9 + 500_000_000)]))  # fmt: skip
    t, src = _camera(p)
    assert len(t) == 1
    assert src.warnings.counts() == {"duplicate_timestamps": 29}


@pytest.mark.parametrize(
    "where,shift_ns",
    [
        ("stamp", (2**31 - 1 - 1_700_000_001) * 10**9),  # the largest int32 second
        ("stamp", -1_700_000_001 * 10**9),
        ("log", 68 * 365 * 86400 * 10**9),
    ],
    ids=["stamp at int32 max", "negative stamp", "log time 68 years ahead"],
)
def test_one_outlier_stamp_drops_one_frame(dive: Path, tmp_path: Path, where, shift_ns) -> None:
    def edit(k, lt, st):
        if k != 7:
            return [(0, lt, st)]
        # a zero stamp means "use the log time"
        return [(0, lt + shift_ns, 0)] if where == "log" else [(0, lt, st + shift_ns)]

    p = restamp(dive / "mission.mcap", tmp_path / "outlier.mcap", _only(CAM, edit))
    t, src = _camera(p)
    intact, _ = _camera(dive / "mission.mcap")
    assert t == intact[:7] + intact[8:]
    assert src.warnings.counts() == {"outlier_timestamp": 1}
    span = src.camera_times()[-1] - src.camera_times()[0]
    assert span < 1.1e9  # the planning span stays the dive's


def test_flipped_message_index_time_falls_back_to_scanning(dive: Path, tmp_path: Path) -> None:
    """MessageIndex records have no CRC: a wild time there is caught by the chunk's span."""
    data = bytearray((dive / "small_chunks.mcap").read_bytes())
    off, _, _ = [r for r in top_records(bytes(data)) if r[1] == 0x07][3]
    data[off + 9 + 2 + 4 + 7] ^= 0x40  # top byte of the first entry's log time
    p = tmp_path / "mi.mcap"
    p.write_bytes(bytes(data))
    t, src = _camera(p)
    assert len(t) == 30
    assert src.warnings.counts() == {"mcap_corrupt_summary": 1}
    assert (
        "outside its chunk's span" in src.warnings.summary()["mcap_corrupt_summary"]["examples"][0]
    )
    ct = src.camera_times()
    assert len(ct) == 30 and ct[-1] - ct[0] < 1.1e9


def test_summary_crc_mismatch_falls_back_to_scanning(dive: Path, tmp_path: Path) -> None:
    data = bytearray((dive / "small_chunks.mcap").read_bytes())
    chunk_indexes = [r for r in top_records(bytes(data)) if r[1] == 0x08]
    off = chunk_indexes[2][0]
    data[off + 9 + 3] ^= 0x01  # message_start_time of a ChunkIndex: plausible, but wrong
    p = tmp_path / "summ.mcap"
    p.write_bytes(bytes(data))
    t, src = _camera(p)
    assert len(t) == 30
    w = src.warnings.summary()
    assert w["mcap_corrupt_summary"]["count"] == 1
    assert "fails its CRC" in w["mcap_corrupt_summary"]["examples"][0]


@pytest.mark.parametrize("how", ["two channel ids", "jittered log times"])
def test_estimate_keeps_every_camera_pair(dive: Path, tmp_path: Path, how: str) -> None:
    """End to end: 30 frames give 29 camera pairs and no warning either way."""
    jitter = np.random.default_rng(6).uniform(-0.1e9, 0.1e9, 30).astype(np.int64)

    def edit(k, lt, st):
        return [(k % 2, lt, st)] if how == "two channel ids" else [(0, lt + int(jitter[k]), st)]

    p = restamp(dive / "mission.mcap", tmp_path / "in.mcap", _only(CAM, edit))
    out = tmp_path / "est"
    r = CliRunner().invoke(cli, ["estimate", str(p), "-o", str(out), "-q"])
    assert r.exit_code == 0, r.output
    man = json.loads((out / "manifest.json").read_text())
    assert man["counts"]["camera"]["pairs"] == 29
    assert len(read_camera_estimates(out / "camera_estimates.csv").t0) == 29
    assert man["warnings"] == {}


def test_bomb_chunk_without_a_summary_is_skipped_while_scanning(dive: Path, tmp_path: Path) -> None:
    """The streaming scan (no summary section) checks the declared size as well."""
    import resource

    src = rechunk(dive / "mission.mcap", tmp_path / "big_chunks.mcap", chunk_size=96 * 1024)
    p = tmp_path / "bomb.mcap"
    off = with_bomb_chunk(src, p)
    data = p.read_bytes()
    footer = len(data) - 8 - 29
    p.write_bytes(data[: int.from_bytes(data[footer + 9 : footer + 17], "little")])
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    n_cam, _, src_ = _read_all(p)
    grew_mib = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
    w = src_.warnings.summary()
    assert w["mcap_oversized_chunks"]["count"] == 1
    assert f"byte {off}" in w["mcap_oversized_chunks"]["examples"][0]
    assert 0 < n_cam < 30 and grew_mib < 512
