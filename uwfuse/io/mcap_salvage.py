"""Damaged MCAP files: find what still reads, and read it chunk by chunk.

Used where the summary section cannot be (truncated file, cut mid-chunk, corrupt footer or
summary: :func:`scan` streams the file once, keeping every chunk that reads and passes its CRC
up to the first unreadable record) and where a chunk is bad (:func:`salvage_messages` reads
the chunks one at a time and skips those that fail). Lost data is reported with byte offsets
and log times (warnings ``mcap_truncated``, ``mcap_corrupt_chunks``).
"""

from __future__ import annotations

import heapq
from collections.abc import Iterator
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np

from uwfuse.io.mcap_index import ChunkRef, McapIndex
from uwfuse.io.warnings import Warnings


@dataclass(frozen=True)
class Scan:
    """What a linear scan found, and what was lost (:attr:`Warnings.items`)."""

    index: McapIndex
    lost: dict[str, dict[str, str]]


#: (path, size, mtime_ns, max_chunk) → result of a linear scan, so tasks in one process
#: scan once
_SCAN_CACHE: dict[tuple[str, int, int, int], Scan] = {}


def cached_scan(
    fh: Any, path: Path, size: int, mtime_ns: int, why: str, max_chunk: int = 256 << 20
) -> Scan:
    """:func:`scan`, once per file version, chunk cap and process."""
    key = (str(path.resolve()), size, mtime_ns, max_chunk)
    if key not in _SCAN_CACHE:
        _SCAN_CACHE.clear()
        _SCAN_CACHE[key] = scan(fh, path, size, why, max_chunk)
    return _SCAN_CACHE[key]


class OversizedChunk(ValueError):
    """A chunk declares more uncompressed bytes than the ``max_chunk_mib`` cap."""


def chunk_records(chunk: Any, max_bytes: int) -> list:
    """The records of a Chunk, decompressed to at most its declared size (itself at most
    ``max_bytes``: else :class:`OversizedChunk`, nothing allocated), CRC checked."""
    import dataclasses

    from mcap.stream_reader import breakup_chunk

    n = int(chunk.uncompressed_size)
    if n > max_bytes:
        raise OversizedChunk(
            f"declares {n} uncompressed bytes ({n / 2**20:.0f} MiB), over the max_chunk_mib "
            f"cap of {max_bytes / 2**20:g} MiB; not decompressed"
        )
    if chunk.compression == "zstd":
        import zstandard

        reader = zstandard.ZstdDecompressor().stream_reader(chunk.data, read_across_frames=True)
        parts, got = [], 0
        while got <= n:
            b = reader.read(n + 1 - got)
            if not b:
                break
            parts.append(b)
            got += len(b)
        data = b"".join(parts)
    elif chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=n + 1)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise ValueError(f"unknown chunk compression {chunk.compression[:20]!r}")
    if len(data) != n:
        raise ValueError(f"decompresses to {len(data)} bytes, not the declared {n}")
    plain = dataclasses.replace(chunk, compression="", data=data)
    return breakup_chunk(plain, validate_crc=True)


def read_record_at(fh: Any, off: int, size: int) -> tuple[int, int, Any]:
    """(opcode, length, stream) of the record at byte ``off``; raises on a record that would
    run past the end of the file."""
    from mcap.data_stream import ReadDataStream

    fh.seek(off)
    stream = ReadDataStream(fh)
    opcode = stream.read1()
    length = stream.read8()
    if off + 9 + length > size:
        raise EOFError(f"record at byte {off} runs past the end of the file")
    return opcode, length, stream


def chunk_messages(fh: Any, ref: ChunkRef, size: int, max_chunk: int = 256 << 20) -> list:
    """Message records of one chunk, its CRC checked (raises on any corruption;
    :class:`OversizedChunk` over the cap)."""
    from mcap.opcode import Opcode
    from mcap.records import Chunk, Message

    opcode, length, stream = read_record_at(fh, ref.offset, size)
    if ref.is_message:
        if opcode != Opcode.MESSAGE:
            raise ValueError(f"no message record at byte {ref.offset}")
        return [Message.read(stream, length)]
    if opcode != Opcode.CHUNK:
        raise ValueError(f"no chunk record at byte {ref.offset}")
    chunk = Chunk.read(stream)
    return [r for r in chunk_records(chunk, max_chunk) if isinstance(r, Message)]


def _read_record(fh: Any, off: int, size: int, wanted: tuple[int, ...]) -> tuple[int, int, bytes]:
    """(opcode, length, body) of the record at byte ``off``; the body of a record not
    ``wanted`` (indexes, statistics, attachments) is skipped unread (empty). Raises
    :class:`EOFError` on a record cut by the end of the file."""
    fh.seek(off)
    head = fh.read(9)
    if len(head) < 9:
        raise EOFError("record header cut")
    opcode, length = head[0], int.from_bytes(head[1:], "little")
    if off + 9 + length > size:
        raise EOFError(f"record of {length} bytes runs past the end")
    body = fh.read(length) if opcode in wanted else b""
    if len(body) < (length if opcode in wanted else 0):
        raise EOFError("record cut")
    return opcode, length, body


class _Found:
    """What a linear scan has read so far: chunk references, message times per channel,
    channels, schemas, metadata, the latest log time (ns), and the losses."""

    def __init__(self) -> None:
        self.lost = Warnings()
        self.chunks: list[ChunkRef] = []
        self.times: dict[int, list[int]] = {}
        self.channels: dict[int, Any] = {}
        self.schemas: dict[int, Any] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.last_t: int | None = None

    def note(self, rec: Any) -> None:
        """Keep a Schema or Channel record."""
        from mcap.records import Channel, Schema

        if isinstance(rec, Schema):
            self.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            self.channels[rec.id] = rec

    def messages(self, rec_off: int, msgs: list, is_message: bool) -> None:
        """Index the messages ``msgs`` of the record at byte ``rec_off`` (if any)."""
        if not msgs:
            return
        ts = [m.log_time for m in msgs]
        self.chunks.append(
            ChunkRef(rec_off, min(ts), max(ts), frozenset(m.channel_id for m in msgs), is_message)
        )
        for m in msgs:
            self.times.setdefault(m.channel_id, []).append(m.log_time)
        self.last_t = max(ts) if self.last_t is None else max(self.last_t, max(ts))

    def record(self, opcode: int, body: bytes, length: int, rec_off: int, max_chunk: int) -> None:
        """Read one wanted record (chunk, message, metadata, schema or channel); raises
        on a corrupt one."""
        from mcap.data_stream import ReadDataStream
        from mcap.opcode import Opcode
        from mcap.records import Channel, Chunk, Message, Metadata, Schema

        sub = ReadDataStream(BytesIO(body))
        if opcode == Opcode.CHUNK:
            recs = chunk_records(Chunk.read(sub), max_chunk)
            for r in recs:
                self.note(r)
            self.messages(rec_off, [r for r in recs if isinstance(r, Message)], False)
        elif opcode == Opcode.MESSAGE:
            self.messages(rec_off, [Message.read(sub, length)], True)
        elif opcode == Opcode.METADATA:
            md = Metadata.read(sub)
            self.metadata[md.name] = dict(md.metadata)
        else:
            self.note((Schema if opcode == Opcode.SCHEMA else Channel).read(sub))

    def index(self) -> McapIndex:
        """The index of everything read, chunks sorted by start time, then offset."""
        self.chunks.sort(key=lambda c: (c.start_ns, c.offset))
        index = {cid: np.sort(np.asarray(v, dtype=np.int64)) for cid, v in self.times.items()}
        return McapIndex(self.chunks, index, self.channels, self.schemas, self.metadata)


def scan(fh: Any, path: Path, size: int, why: str, max_chunk: int = 256 << 20) -> Scan:
    """Stream the whole file once: every readable chunk up to the first unreadable record
    (chunks declaring more than ``max_chunk`` bytes are skipped unread).

    ``why`` (the reason the summary is not used) goes into the warnings."""
    from mcap.opcode import Opcode

    found = _Found()
    lost = found.lost
    off = 8
    clean_end = False
    wanted = (Opcode.CHUNK, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE, Opcode.METADATA)
    while off < size:
        try:
            opcode, length, body = _read_record(fh, off, size, wanted)
        except Exception as e:
            last_t = found.last_t
            lost.add(
                "mcap_truncated",
                off,
                f"{path}: unreadable from byte {off} of {size} ({type(e).__name__}: "
                f"{e}): {size - off} bytes ({100.0 * (size - off) / size:.1f}%) lost"
                + (f", after log time {last_t / 1e9:.3f} s" if last_t is not None else "")
                + f" (summary not used: {why})",
            )
            break
        rec_off, off = off, off + 9 + length
        if opcode == Opcode.FOOTER:
            clean_end = True
            break
        if opcode not in wanted:
            continue  # indexes, statistics, attachments: not needed
        try:
            found.record(opcode, body, length, rec_off, max_chunk)
        except Exception as e:  # CRC mismatch, bad compression, garbage fields
            last_t = found.last_t
            lost.add(
                "mcap_oversized_chunks" if isinstance(e, OversizedChunk) else "mcap_corrupt_chunks",
                rec_off,
                f"{path}: record at byte {rec_off} ({length} bytes) is corrupt "
                f"({type(e).__name__}: {e}); its messages are skipped"
                + (f" (after log time {last_t / 1e9:.3f} s)" if last_t is not None else ""),
            )
    if not clean_end and "mcap_truncated" not in lost.items and off >= size:
        lost.add(
            "mcap_truncated",
            size,
            f"{path}: ends at byte {size} without a footer; read every complete record "
            f"(summary not used: {why})",
        )
    return Scan(found.index(), lost.items)


def salvage_messages(
    path: Path,
    refs: list[ChunkRef],
    cids: frozenset[int],
    t0: int,
    size: int,
    warnings: Warnings,
    max_chunk: int = 256 << 20,
) -> Iterator[tuple[int, int, bytes]]:
    """(log_time, channel id, payload) of the channels ``cids`` from ``t0`` on, read from the
    chunks ``refs`` (sorted by start time, then offset) one at a time, each CRC checked; a
    corrupt chunk is skipped (warning ``mcap_corrupt_chunks``), one declaring more than
    ``max_chunk`` uncompressed bytes too, unread (``mcap_oversized_chunks``).

    Order: log time, then the chunk's byte offset, then the position in the chunk, as
    ``mcap``'s ``SeekingReader.iter_messages(log_time_order=True)``."""
    heap: list[tuple[int, int, int, int, bytes]] = []
    with path.open("rb") as fh:
        for i, ref in enumerate(refs):
            try:
                msgs = chunk_messages(fh, ref, size, max_chunk)
            except Exception as e:  # McapError (CRC), struct.error, ValueError, zstd, ...
                big = isinstance(e, OversizedChunk)
                warnings.add(
                    "mcap_oversized_chunks" if big else "mcap_corrupt_chunks",
                    ref.offset,
                    f"{path}: chunk at byte {ref.offset} (log times "
                    f"{ref.start_ns / 1e9:.3f}–{ref.end_ns / 1e9:.3f} s) "
                    + (f"{e}" if big else f"is corrupt ({type(e).__name__}: {e})")
                    + "; its messages are skipped",
                )
                msgs = []
            for k, m in enumerate(msgs):
                if m.channel_id in cids and m.log_time >= t0:
                    heapq.heappush(heap, (m.log_time, ref.offset, k, m.channel_id, m.data))
            nxt = (refs[i + 1].start_ns, refs[i + 1].offset) if i + 1 < len(refs) else None
            while heap and (nxt is None or heap[0][:2] < nxt):
                log_t, _, _, cid, data = heapq.heappop(heap)
                yield log_t, cid, data
