"""The index of an intact MCAP file: its summary section and message indexes, read without
decompressing any chunk."""

from __future__ import annotations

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
            )
            for ci in summary.chunk_indexes
        ),
        key=lambda c: (c.start_ns, c.offset),
    )
    return McapIndex(
        chunks, times, dict(summary.channels), dict(summary.schemas), metadata, summary.statistics
    )


def _message_index_times(fh: Any, summary: Any) -> dict[int, np.ndarray]:
    """Per-channel sorted log times from the chunks' MessageIndex records (no decompression)."""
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
            times.setdefault(cid, []).extend(t for t, _ in mi.records)
    return {cid: np.sort(np.asarray(v, dtype=np.int64)) for cid, v in times.items()}
