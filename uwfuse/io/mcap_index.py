"""The index of an intact MCAP file: its summary section and message indexes, read without
decompressing any chunk."""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uwfuse.io.warnings import Warnings

MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class ChunkRef:
    """A readable chunk (or, in an unchunked file, one top-level message record):
    byte ``offset`` of its record, log-time span, channel ids inside."""

    offset: int
    start_ns: int
    end_ns: int
    channels: frozenset[int]
    is_message: bool = False
    #: uncompressed size the chunk declares (bytes; 0 if unknown)
    uncompressed_size: int = 0


class NeedScan(Exception):
    """The summary cannot be used: stream the file once instead (the reason is the text)."""


@dataclass(frozen=True)
class McapIndex:
    """Chunks sorted by (start, offset), per-channel sorted log times (ns), channel and schema
    records by id, metadata records by name, and the summary's statistics (if read)."""

    chunks: list[ChunkRef]
    times: dict[int, np.ndarray]
    channels: dict[int, Any]
    schemas: dict[int, Any]
    metadata: dict[str, dict[str, str]]
    statistics: Any = None


def read_index(fh: Any, path: Path, size: int, warnings: Warnings) -> McapIndex:
    """The summary section and message indexes of the open file ``fh`` (``size`` bytes);
    :class:`NeedScan` if unusable (an unreadable one also warns ``mcap_corrupt_summary``)."""
    from mcap.reader import SeekingReader

    if size < 8 + 9 + 8:
        raise NeedScan("file too short for a footer")
    fh.seek(size - 8)
    if fh.read(8) != MAGIC:
        raise NeedScan("no closing MCAP magic (file truncated?)")
    _check_summary_crc(fh, path, size, warnings)
    try:
        fh.seek(0)
        reader = SeekingReader(fh, validate_crcs=True, record_size_limit=size)
        summary = reader.get_summary()
        if summary is None:
            raise NeedScan("no summary section")
        if not summary.chunk_indexes:
            raise NeedScan("no chunk index")
        for ci in summary.chunk_indexes:
            if ci.chunk_start_offset + ci.chunk_length > size:
                raise NeedScan(f"chunk index points past the end (byte {ci.chunk_start_offset})")
            if ci.message_start_time > ci.message_end_time:
                raise NeedScan(f"chunk index at byte {ci.chunk_start_offset}: start after end")
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        times = _message_index_times(fh, summary)
    except NeedScan:
        raise
    except Exception as e:  # McapError, struct.error, ValueError, UnicodeDecodeError, ...
        warnings.add(
            "mcap_corrupt_summary",
            0,
            f"{path}: summary/index section unreadable ({type(e).__name__}: {e}); "
            "streaming the file instead",
        )
        raise NeedScan(str(e)) from None
    chunks = sorted(
        (
            ChunkRef(
                int(ci.chunk_start_offset),
                int(ci.message_start_time),
                int(ci.message_end_time),
                frozenset(ci.message_index_offsets),
                uncompressed_size=int(ci.uncompressed_size),
            )
            for ci in summary.chunk_indexes
        ),
        key=lambda c: (c.start_ns, c.offset),
    )
    return McapIndex(
        chunks, times, dict(summary.channels), dict(summary.schemas), metadata, summary.statistics
    )


def _check_summary_crc(fh: Any, path: Path, size: int, warnings: Warnings) -> None:
    """:class:`NeedScan` (and warning ``mcap_corrupt_summary``) if the Footer's
    ``summary_crc`` (CRC32 of the summary section through the footer's
    ``summary_offset_start``) is set and does not match."""
    footer = size - 8 - 29  # opcode, length, summary_start, summary_offset_start, crc
    fh.seek(footer)
    head = fh.read(29)
    if len(head) < 29 or head[0] != 0x02:
        raise NeedScan("no footer record before the closing magic")
    start = int.from_bytes(head[9:17], "little")
    want = int.from_bytes(head[25:29], "little")
    if start == 0 or want == 0:
        return  # no summary, or its CRC not written
    if not 8 <= start <= footer:
        raise NeedScan(f"footer points the summary at byte {start}, outside the file")
    fh.seek(start)
    crc, left = 0, footer + 25 - start
    while left > 0:
        block = fh.read(min(left, 1 << 20))
        if not block:
            break
        crc = zlib.crc32(block, crc)
        left -= len(block)
    if crc != want:
        warnings.add(
            "mcap_corrupt_summary",
            start,
            f"{path}: summary section (from byte {start}) fails its CRC "
            f"({crc:08x} != {want:08x}); streaming the file instead",
        )
        raise NeedScan("summary CRC mismatch")


def _message_index_times(fh: Any, summary: Any) -> dict[int, np.ndarray]:
    """Per-channel sorted log times from the chunks' MessageIndex records (no decompression).

    MessageIndex records carry no CRC: a time outside its chunk's (CRC-checked summary)
    ``message_start_time``…``message_end_time`` makes the index unusable (``ValueError``)."""
    from mcap.data_stream import ReadDataStream
    from mcap.opcode import Opcode
    from mcap.records import MessageIndex

    times: dict[int, list[int]] = {}
    for ci in summary.chunk_indexes:
        for cid, off in ci.message_index_offsets.items():
            fh.seek(off)
            stream = ReadDataStream(fh)
            if stream.read1() != Opcode.MESSAGE_INDEX:
                raise ValueError(f"no message index at byte {off}")
            stream.read8()  # record length
            mi = MessageIndex.read(stream)
            ts = [t for t, _ in mi.records]
            if ts and (min(ts) < ci.message_start_time or max(ts) > ci.message_end_time):
                raise ValueError(f"message index at byte {off} has times outside its chunk's span")
            times.setdefault(cid, []).extend(ts)
    return {cid: np.sort(np.asarray(v, dtype=np.int64)) for cid, v in times.items()}
