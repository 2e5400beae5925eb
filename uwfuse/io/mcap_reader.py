"""ROS 2 MCAP reader (``mcap`` + ``mcap-ros2-support``), streaming one message at a time.

Topics are found by schema name:

- camera: ``sensor_msgs/msg/Image`` (mono8, mono16, rgb8, bgr8, bgra8, rgba8) or
  ``sensor_msgs/msg/CompressedImage`` (jpeg, png); intrinsics from ``sensor_msgs/msg/CameraInfo``
  (K, D, plumb_bob); an Image topic whose name contains "sonar" is taken as a sonar.
- sonar: ``marine_acoustic_msgs/msg/ProjectedSonarImage`` (every SonarImageData dtype, data
  range-major as ``sonar_image_proc`` reads it: ``data[(range * n_beams + beam) * size]``), or a
  Cartesian fan ``sensor_msgs/msg/Image`` (BlueView ``image_mono``, mono16) with the geometry of
  the ``[estimate.fan]`` config / ``uwfuse.sonar`` metadata.
- ground truth: ``geometry_msgs/msg/PoseStamped`` (body FRD in world NED).

Beam directions: current convention X forward, Z down (bearing = atan2(y, x)); the older
convention has Z forward, X up (bearing = atan2(y, z)); detected per message from which of |x|,
|z| dominates. In both, +y is starboard, so bearings are positive to starboard.

Frame times: ``header.stamp``, or the log time where the stamp is zero. Extrinsics from the
metadata records ``uwfuse.camera`` / ``uwfuse.sonar`` (keys as camera.yaml / sonar.yaml).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cached_property
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np

from uwfuse.errors import InputError
from uwfuse.geometry import matrix_to_rpy_batch, quat_wxyz_to_matrix_batch
from uwfuse.io.frames import (
    CameraFrame,
    CameraInfo,
    GroundTruth,
    SonarFrame,
    SonarGeometry,
    StreamInfo,
)
from uwfuse.io.sources import (
    Warnings,
    camera_info_from_mapping,
    extrinsic_matrix,
    no_stream_error,
    parse_metadata_values,
    require_intrinsics,
    sonar_geometry_from_mapping,
    to_gray,
)

log = logging.getLogger("uwfuse")

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
SONAR = "marine_acoustic_msgs/msg/ProjectedSonarImage"
POSE = "geometry_msgs/msg/PoseStamped"

#: SonarImageData.dtype → numpy dtype (little-endian; byte-swapped when is_bigendian)
SONAR_DTYPES = {
    0: np.uint8,
    1: np.int8,
    2: np.uint16,
    3: np.int16,
    4: np.uint32,
    5: np.int32,
    6: np.uint64,
    7: np.int64,
    8: np.float32,
    9: np.float64,
}

#: sensor_msgs/Image encodings: (numpy dtype, channels, channel order)
IMAGE_ENCODINGS = {
    "mono8": (np.uint8, 1, ""),
    "8uc1": (np.uint8, 1, ""),
    "mono16": (np.uint16, 1, ""),
    "16uc1": (np.uint16, 1, ""),
    "rgb8": (np.uint8, 3, "rgb"),
    "bgr8": (np.uint8, 3, "bgr"),
    "8uc3": (np.uint8, 3, "bgr"),
    "bgra8": (np.uint8, 4, "bgra"),
    "rgba8": (np.uint8, 4, "rgba"),
}


class BadFrame(InputError):
    """One message's payload is corrupt (too short, undecodable): the frame is skipped with a
    warning. Unsupported encodings / dtypes stay :class:`InputError` (the stream is unusable)."""


#: what decoding a message of a damaged-but-parsable schema raises: the frame is skipped
_MALFORMED = (BadFrame, AttributeError, TypeError, KeyError, IndexError, ValueError, OverflowError)


def normalize_schema(name: str) -> str:
    """'sensor_msgs/Image' and 'sensor_msgs/msg/Image' → 'sensor_msgs/msg/Image';
    the pre-rename package 'acoustic_msgs' counts as 'marine_acoustic_msgs'."""
    parts = name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if parts[0] == "acoustic_msgs":
        parts[0] = "marine_acoustic_msgs"
    return "/".join(parts)


def stamp_ns(msg: Any, log_time: int) -> int:
    """``header.stamp`` in ns, or the log time when the stamp is zero."""
    st = msg.header.stamp
    t = int(st.sec) * 1_000_000_000 + int(st.nanosec)
    return t if t != 0 else int(log_time)


def decode_image(msg: Any, where: str) -> np.ndarray:
    """sensor_msgs/Image → grayscale array (uint8 or uint16)."""
    enc = msg.encoding.lower()
    if enc not in IMAGE_ENCODINGS:
        raise InputError(f"{where}: unsupported image encoding {msg.encoding!r}")
    dt, ch, order = IMAGE_ENCODINGS[enc]
    dtype = np.dtype(dt).newbyteorder(">" if msg.is_bigendian else "<")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    buf = np.frombuffer(msg.data, dtype=np.uint8)
    if step < w * ch * dtype.itemsize or len(buf) < step * h:
        raise BadFrame(f"{where}: image data too short for {w}×{h} {msg.encoding}")
    rows = buf[: step * h].reshape(h, step)[:, : w * ch * dtype.itemsize]
    img = np.ascontiguousarray(rows).view(dtype).reshape((h, w, ch) if ch > 1 else (h, w))
    if dtype.byteorder == ">":
        img = img.astype(dtype.newbyteorder("="))
    return to_gray(img, order) if ch > 1 else img


def decode_compressed(msg: Any, where: str) -> np.ndarray:
    """sensor_msgs/CompressedImage (jpeg, png) → grayscale array."""
    import cv2

    fmt = msg.format.lower()
    if fmt and not any(k in fmt for k in ("jpeg", "jpg", "png")):
        raise InputError(f"{where}: unsupported compressed format {msg.format!r}")
    img = cv2.imdecode(np.frombuffer(msg.data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise BadFrame(f"{where}: cannot decode {msg.format or 'compressed'} image")
    order = "rgb" if fmt.startswith("rgb") else "bgr"
    return to_gray(img, order)


def beam_bearings(dirs: np.ndarray) -> np.ndarray:
    """(n, 3) beam direction vectors → bearings (rad, positive to starboard), detecting the
    X-forward/Z-down or the older Z-forward/X-up convention."""
    if len(dirs) == 0:
        return np.zeros(0)
    ax, az = np.abs(dirs[:, 0]).mean(), np.abs(dirs[:, 2]).mean()
    fwd = dirs[:, 2] if az > ax else dirs[:, 0]
    return np.arctan2(dirs[:, 1], fwd)


def decode_sonar(msg: Any, where: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ProjectedSonarImage → (image (n_ranges, n_beams), ranges_m, bearings_rad)."""
    im = msg.image
    if int(im.dtype) not in SONAR_DTYPES:
        raise InputError(f"{where}: unknown SonarImageData dtype {im.dtype}")
    dtype = np.dtype(SONAR_DTYPES[int(im.dtype)]).newbyteorder(">" if im.is_bigendian else "<")
    ranges = np.asarray(msg.ranges, dtype=float)
    dirs = np.array([(d.x, d.y, d.z) for d in msg.beam_directions], dtype=float).reshape(-1, 3)
    n_b = int(im.beam_count) or len(dirs)
    n_r = len(ranges)
    if len(dirs) != n_b:
        raise BadFrame(f"{where}: beam_count {n_b} but {len(dirs)} beam_directions")
    if len(im.data) % dtype.itemsize:
        raise BadFrame(f"{where}: {len(im.data)} data bytes is not a whole number of samples")
    data = np.frombuffer(im.data, dtype=dtype)
    if data.size != n_r * n_b:
        raise BadFrame(
            f"{where}: {data.size} samples, expected {n_r} ranges × {n_b} beams = {n_r * n_b}"
        )
    img = data.reshape(n_r, n_b)
    if dtype.byteorder == ">":
        img = img.astype(dtype.newbyteorder("="))
    bearings = beam_bearings(dirs)
    if n_b > 1 and bearings[-1] < bearings[0]:  # beams listed port-last: flip to increasing
        img, bearings = img[:, ::-1], bearings[::-1]
    return img, ranges, bearings


MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class _Chunk:
    """A readable chunk (or, in an unchunked file, one top-level message record):
    byte ``offset`` of its record, log-time span, channel ids inside."""

    offset: int
    start_ns: int
    end_ns: int
    channels: frozenset[int]
    is_message: bool = False


class _NeedScan(Exception):
    """The summary cannot be used: stream the file once instead (the reason is the text)."""


#: (path, size, mtime_ns) → result of a linear scan, so tasks in one process scan once
_SCAN_CACHE: dict[tuple[str, int, int], tuple] = {}


def _read_record_at(fh: Any, off: int, size: int) -> tuple[int, int, Any]:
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


def _chunk_messages(fh: Any, ref: _Chunk, size: int) -> list:
    """Message records of one chunk, its CRC checked (raises on any corruption)."""
    from mcap.opcode import Opcode
    from mcap.records import Chunk, Message
    from mcap.stream_reader import breakup_chunk

    opcode, length, stream = _read_record_at(fh, ref.offset, size)
    if ref.is_message:
        if opcode != Opcode.MESSAGE:
            raise ValueError(f"no message record at byte {ref.offset}")
        return [Message.read(stream, length)]
    if opcode != Opcode.CHUNK:
        raise ValueError(f"no chunk record at byte {ref.offset}")
    chunk = Chunk.read(stream)
    return [r for r in breakup_chunk(chunk, validate_crc=True) if isinstance(r, Message)]


class McapSource:
    """An MCAP file opened for reading (implements :class:`~uwfuse.io.frames.Source`).

    Damaged files: with an intact summary the chunk and message indexes are used (no
    decompression); without one (truncated file, cut mid-chunk, corrupt footer/summary) the
    file is streamed once, keeping every chunk that reads and passes its CRC up to the first
    unreadable record. Lost data goes to :attr:`warnings` (``mcap_truncated``,
    ``mcap_corrupt_chunks``, ``mcap_corrupt_summary``) with byte offsets and log times; a
    chunk whose CRC fails while streaming frames is skipped the same way. A file with no
    readable channel at all is an :class:`~uwfuse.errors.InputError`.
    """

    def __init__(
        self,
        path: Path,
        config: Any,
        camera_topic: str | None = None,
        sonar_topic: str | None = None,
    ):
        self.path = Path(path)
        self.cfg = config
        self.warnings = Warnings()
        try:
            st = self.path.stat()
            self._size = st.st_size
            with self.path.open("rb") as fh:
                if fh.read(8) != MAGIC:
                    raise InputError(f"{self.path}: not an MCAP file (no MCAP magic at byte 0)")
                try:
                    self._open_indexed(fh)
                except _NeedScan as why:
                    key = (str(self.path.resolve()), st.st_size, st.st_mtime_ns)
                    if key not in _SCAN_CACHE:
                        _SCAN_CACHE.clear()
                        _SCAN_CACHE[key] = self._scan(fh, str(why))
                    scan = _SCAN_CACHE[key]
                    self._chunks, self._index, self._channels, self._schemas = scan[:4]
                    self._metadata, lost = scan[4], scan[5]
                    self._statistics = None
                    for kind, d in lost.items():
                        for k, msg in d.items():
                            self.warnings.add(kind, k, msg)
        except OSError as e:
            raise InputError(f"{self.path}: cannot read: {e}") from None
        if not self._channels:
            why = [m for d in self.warnings.items.values() for m in d.values()]
            detail = why[0].removeprefix(f"{self.path}: ") if why else "no channel records"
            raise InputError(f"{self.path}: not a readable MCAP file: {detail}")
        self._decoders: dict[int, Any] = {}
        self.camera_topic = self._choose("camera", camera_topic)
        self.sonar_topic = self._choose("sonar", sonar_topic)

    # -------------------------------------------------------------- index
    def _open_indexed(self, fh: Any) -> None:
        """Use the summary section and message indexes; :class:`_NeedScan` if unusable."""
        from mcap.reader import SeekingReader

        size = self._size
        if size < 8 + 9 + 8:
            raise _NeedScan("file too short for a footer")
        fh.seek(size - 8)
        if fh.read(8) != MAGIC:
            raise _NeedScan("no closing MCAP magic (file truncated?)")
        try:
            fh.seek(0)
            reader = SeekingReader(fh, validate_crcs=True, record_size_limit=size)
            summary = reader.get_summary()
            if summary is None:
                raise _NeedScan("no summary section")
            if not summary.chunk_indexes:
                raise _NeedScan("no chunk index")
            for ci in summary.chunk_indexes:
                if ci.chunk_start_offset + ci.chunk_length > size:
                    raise _NeedScan(
                        f"chunk index points past the end (byte {ci.chunk_start_offset})"
                    )
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            index = self._scan_index(fh, summary)
        except _NeedScan:
            raise
        except Exception as e:  # McapError, struct.error, ValueError, UnicodeDecodeError, ...
            self.warnings.add(
                "mcap_corrupt_summary",
                0,
                f"{self.path}: summary/index section unreadable ({type(e).__name__}: {e}); "
                "streaming the file instead",
            )
            raise _NeedScan(str(e)) from None
        self._metadata = metadata
        self._index = index
        self._channels = dict(summary.channels)
        self._schemas = dict(summary.schemas)
        self._statistics = summary.statistics
        self._chunks = sorted(
            (
                _Chunk(
                    int(ci.chunk_start_offset),
                    int(ci.message_start_time),
                    int(ci.message_end_time),
                    frozenset(ci.message_index_offsets),
                )
                for ci in summary.chunk_indexes
            ),
            key=lambda c: (c.start_ns, c.offset),
        )

    @staticmethod
    def _scan_index(fh: Any, summary: Any) -> dict[int, np.ndarray]:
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

    def _scan(self, fh: Any, why: str) -> tuple:
        """Stream the whole file once: every readable chunk up to the first unreadable record.

        Returns (chunks, index, channels, schemas, metadata, lost-warnings dict)."""
        from mcap.data_stream import ReadDataStream
        from mcap.opcode import Opcode
        from mcap.records import Channel, Chunk, Message, Metadata, Schema
        from mcap.stream_reader import breakup_chunk

        size = self._size
        lost = Warnings()
        chunks: list[_Chunk] = []
        times: dict[int, list[int]] = {}
        channels: dict[int, Any] = {}
        schemas: dict[int, Any] = {}
        metadata: dict[str, dict[str, str]] = {}
        last_t: int | None = None
        off = 8
        n_bad = 0
        clean_end = False

        def note(rec: Any) -> None:
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec

        wanted = (Opcode.CHUNK, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE, Opcode.METADATA)
        while off < size:
            try:
                fh.seek(off)
                head = fh.read(9)
                if len(head) < 9:
                    raise EOFError("record header cut")
                opcode, length = head[0], int.from_bytes(head[1:], "little")
                if off + 9 + length > size:
                    raise EOFError(f"record of {length} bytes runs past the end")
                # records not needed (indexes, statistics, attachments) are skipped unread
                body = fh.read(length) if opcode in wanted else b""
                if len(body) < (length if opcode in wanted else 0):
                    raise EOFError("record cut")
            except Exception as e:
                lost.add(
                    "mcap_truncated",
                    off,
                    f"{self.path}: unreadable from byte {off} of {size} ({type(e).__name__}: "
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
            sub = ReadDataStream(BytesIO(body))
            try:
                if opcode == Opcode.CHUNK:
                    recs = breakup_chunk(Chunk.read(sub), validate_crc=True)
                    msgs = [r for r in recs if isinstance(r, Message)]
                    for r in recs:
                        note(r)
                    if msgs:
                        ts = [m.log_time for m in msgs]
                        chunks.append(
                            _Chunk(rec_off, min(ts), max(ts), frozenset(m.channel_id for m in msgs))
                        )
                        for m in msgs:
                            times.setdefault(m.channel_id, []).append(m.log_time)
                        last_t = max(ts) if last_t is None else max(last_t, max(ts))
                elif opcode == Opcode.MESSAGE:
                    m = Message.read(sub, length)
                    chunks.append(
                        _Chunk(rec_off, m.log_time, m.log_time, frozenset([m.channel_id]), True)
                    )
                    times.setdefault(m.channel_id, []).append(m.log_time)
                    last_t = m.log_time if last_t is None else max(last_t, m.log_time)
                elif opcode == Opcode.METADATA:
                    md = Metadata.read(sub)
                    metadata[md.name] = dict(md.metadata)
                else:
                    note((Schema if opcode == Opcode.SCHEMA else Channel).read(sub))
            except Exception as e:  # CRC mismatch, bad compression, garbage fields
                n_bad += 1
                lost.add(
                    "mcap_corrupt_chunks",
                    rec_off,
                    f"{self.path}: record at byte {rec_off} ({length} bytes) is corrupt "
                    f"({type(e).__name__}: {e}); its messages are skipped"
                    + (f" (after log time {last_t / 1e9:.3f} s)" if last_t is not None else ""),
                )
        if not clean_end and "mcap_truncated" not in lost.items and off >= size:
            lost.add(
                "mcap_truncated",
                size,
                f"{self.path}: ends at byte {size} without a footer; read every complete record "
                f"(summary not used: {why})",
            )
        chunks.sort(key=lambda c: (c.start_ns, c.offset))
        index = {cid: np.sort(np.asarray(v, dtype=np.int64)) for cid, v in times.items()}
        return chunks, index, channels, schemas, metadata, lost.items

    def _schema_name(self, cid: int) -> str:
        ch = self._channels[cid]
        s = self._schemas.get(ch.schema_id)
        return normalize_schema(s.name) if s is not None else "(no schema)"

    def _count(self, cid: int) -> int:
        if self._index and cid in self._index:
            return len(self._index[cid])
        st = self._statistics
        return int(st.channel_message_counts.get(cid, 0)) if st is not None else 0

    def _kind(self, cid: int) -> str:
        name = self._schema_name(cid)
        topic = self._channels[cid].topic
        if name == SONAR:
            return "sonar"
        if name in (IMAGE, COMPRESSED):
            return "sonar" if (name == IMAGE and "sonar" in topic.lower()) else "camera"
        if name == CAMERA_INFO:
            return "camera_info"
        if name == POSE:
            return "ground_truth"
        return "other"

    def _topic_cid(self, topic: str) -> int | None:
        for cid, ch in self._channels.items():
            if ch.topic == topic:
                return cid
        return None

    def _choose(self, kind: str, topic: str | None) -> str | None:
        if topic is not None:
            cid = self._topic_cid(topic)
            if cid is None:
                raise no_stream_error(f"topic {topic}", self.path, self.streams(mark=False))
            name = self._schema_name(cid)
            ok = (SONAR, IMAGE) if kind == "sonar" else (IMAGE, COMPRESSED)
            if name not in ok:
                raise InputError(
                    f"{self.path}: topic {topic} is {name}, not a {kind} type ({', '.join(ok)})"
                )
            return topic
        cands = [cid for cid in self._channels if self._kind(cid) == kind and self._count(cid) > 0]
        if not cands:
            return None
        # prefer ProjectedSonarImage over fan images, then the most messages
        cands.sort(
            key=lambda c: (self._schema_name(c) != SONAR, -self._count(c), self._channels[c].topic)
        )
        if len(cands) > 1:
            log.warning(
                "%s: several %s topics (%s); using %s (choose with --%s-topic)",
                self.path,
                kind,
                ", ".join(self._channels[c].topic for c in cands),
                self._channels[cands[0]].topic,
                kind,
            )
        return self._channels[cands[0]].topic

    # -------------------------------------------------------------- Source API
    def streams(self, mark: bool = True) -> list[StreamInfo]:
        out = []
        used = (
            {getattr(self, "camera_topic", None), getattr(self, "sonar_topic", None)}
            if mark
            else set()
        )
        info_topic = (
            self._camera_info_topic() if mark and getattr(self, "camera_topic", None) else None
        )
        for cid in sorted(self._channels, key=lambda c: self._channels[c].topic):
            ch = self._channels[cid]
            t = self._index.get(cid) if self._index else None
            n = self._count(cid)
            kind = self._kind(cid)
            if mark and kind == "camera" and ch.topic == getattr(self, "sonar_topic", None):
                kind = "sonar"
            out.append(
                StreamInfo(
                    ch.topic,
                    kind,
                    self._schema_name(cid),
                    n,
                    int(t[0]) if t is not None and len(t) else None,
                    int(t[-1]) if t is not None and len(t) else None,
                    used=ch.topic in used or ch.topic == info_topic,
                )
            )
        return out

    def has_camera(self) -> bool:
        return self.camera_topic is not None

    def has_sonar(self) -> bool:
        return self.sonar_topic is not None

    def _times(self, topic: str | None, what: str) -> np.ndarray:
        if topic is None:
            raise no_stream_error(what, self.path, self.streams())
        cid = self._topic_cid(topic)
        if self._index and cid in self._index:
            return self._index[cid]
        return np.asarray([t for t, _ in self._iter_raw(topic)], dtype=np.int64)

    def camera_times(self) -> np.ndarray:
        """Log times (ns) of the camera messages (header stamps may differ slightly)."""
        return self._times(self.camera_topic, "camera")

    def sonar_times(self) -> np.ndarray:
        return self._times(self.sonar_topic, "sonar")

    def _decoder(self, schema: Any) -> Any:
        dec = self._decoders.get(schema.id)
        if dec is None:
            from mcap_ros2.decoder import DecoderFactory

            try:
                dec = DecoderFactory().decoder_for("cdr", schema)
            except Exception as e:  # a corrupt schema text: the parser raises anything
                raise InputError(
                    f"{self.path}: schema {schema.name!r} is unreadable ({type(e).__name__}: "
                    f"{str(e)[:80]})"
                ) from None
            if dec is None:
                raise InputError(f"{self.path}: cannot decode schema {schema.name}")
            self._decoders[schema.id] = dec
        return dec

    def _iter_raw(self, topic: str, start_log_ns: int | None = None) -> Iterator[tuple[int, Any]]:
        """(log_time, decoded message) of ``topic`` in log-time order, from ``start_log_ns``.

        Chunks are read one at a time with their CRC checked; a corrupt chunk is skipped
        (warning ``mcap_corrupt_chunks``), a message the CDR decoder rejects too
        (``skipped_frames``)."""
        import heapq

        cid = self._topic_cid(topic)
        t0 = -1 if start_log_ns is None else int(start_log_ns)
        refs = [c for c in self._chunks if cid in c.channels and c.end_ns >= t0]
        ch = self._channels[cid]
        schema = self._schemas.get(ch.schema_id)
        if schema is None:
            raise InputError(f"{self.path}: topic {topic} has no schema")
        decoder = self._decoder(schema)
        heap: list[tuple[int, int, bytes]] = []
        seq = 0
        with self.path.open("rb") as fh:
            for i, ref in enumerate(refs):
                try:
                    msgs = _chunk_messages(fh, ref, self._size)
                except Exception as e:  # McapError (CRC), struct.error, ValueError, zstd, ...
                    self.warnings.add(
                        "mcap_corrupt_chunks",
                        ref.offset,
                        f"{self.path}: chunk at byte {ref.offset} (log times "
                        f"{ref.start_ns / 1e9:.3f}–{ref.end_ns / 1e9:.3f} s) is corrupt "
                        f"({type(e).__name__}: {e}); its messages are skipped",
                    )
                    msgs = []
                for m in msgs:
                    if m.channel_id == cid and m.log_time >= t0:
                        heapq.heappush(heap, (m.log_time, seq, m.data))
                        seq += 1
                nxt = refs[i + 1].start_ns if i + 1 < len(refs) else None
                while heap and (nxt is None or heap[0][0] < nxt):
                    log_t, _, data = heapq.heappop(heap)
                    try:
                        msg = decoder(data)
                    except Exception as e:  # the CDR decoder raises plain exceptions
                        self.warnings.add(
                            "skipped_frames",
                            log_t,
                            f"{self.path}: {topic}: message at log time {log_t} ns cannot be "
                            f"decoded ({type(e).__name__}: {e}); skipped",
                        )
                        continue
                    yield log_t, msg

    def _iter_window(self, topic: str, start_ns: int | None, end_ns: int | None):
        slack = int(self.cfg.stamp_slack_s * 1e9)
        start_log = None if start_ns is None else max(0, start_ns - slack)
        for log_t, msg in self._iter_raw(topic, start_log):
            t = stamp_ns(msg, log_t)
            if start_ns is not None and t < start_ns:
                continue
            if end_ns is not None and t >= end_ns:
                if log_t >= end_ns + slack:
                    return
                continue
            yield t, msg

    def _metadata_values(self, name: str) -> dict[str, Any] | None:
        d = self._metadata.get(name)
        return parse_metadata_values(d) if d is not None else None

    def _camera_info_topic(self) -> str | None:
        cands = [
            cid
            for cid in self._channels
            if self._kind(cid) == "camera_info" and self._count(cid) > 0
        ]
        if not cands:
            return None
        ns = self.camera_topic.rsplit("/", 1)[0] if self.camera_topic else ""
        cands.sort(
            key=lambda c: (
                not self._channels[c].topic.startswith(ns + "/"),
                self._channels[c].topic,
            )
        )
        return self._channels[cands[0]].topic

    @cached_property
    def _camera_info(self) -> CameraInfo:
        if self.camera_topic is None:
            raise no_stream_error("camera", self.path, self.streams())
        meta = self._metadata_values("uwfuse.camera") or {}
        first = next(self.iter_camera(), None)
        if first is None:
            raise InputError(f"{self.path}: camera topic {self.camera_topic}: no readable frame")
        h, w = self.first_camera_shape = first.image.shape[:2]
        info_topic = self._camera_info_topic()
        d = dict(meta)
        m = next(self._iter_raw(info_topic), (None, None))[1] if info_topic else None
        if info_topic is not None and m is None:
            log.warning("%s: %s: no readable CameraInfo message", self.path, info_topic)
        if m is not None:
            try:
                K = np.asarray(m.k, dtype=float).reshape(3, 3)
                model = str(m.distortion_model or "plumb_bob").lower()
            except _MALFORMED as e:
                raise InputError(f"{self.path}: {info_topic}: malformed CameraInfo: {e}") from None
            if model not in ("plumb_bob", "rational_polynomial", ""):
                raise InputError(
                    f"{self.path}: {info_topic}: distortion model "
                    f"{m.distortion_model!r} not supported"
                )
            d.update(fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2], distortion=list(m.d))
            if m.width and m.height:
                d.update(width=int(m.width), height=int(m.height))
        elif "fx" not in meta:
            require_intrinsics(
                self.cfg,
                f"{self.path}: camera {self.camera_topic}: no intrinsics (no "
                f"{CAMERA_INFO} topic and no uwfuse.camera metadata)",
            )
        return camera_info_from_mapping(d, w, h, self.cfg, where=f"{self.path}: camera: ")

    def camera_info(self) -> CameraInfo:
        return self._camera_info

    @cached_property
    def _sonar_geometry(self) -> SonarGeometry:
        first = next(self.iter_sonar(), None)
        if first is None:
            raise InputError(f"{self.path}: sonar topic {self.sonar_topic} has no messages")
        return first.geometry

    def sonar_geometry(self) -> SonarGeometry:
        return self._sonar_geometry

    def iter_camera(
        self, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[CameraFrame]:
        """Grayscale camera frames with ``start_ns ≤ stamp < end_ns``."""
        topic = self.camera_topic
        if topic is None:
            raise no_stream_error("camera", self.path, self.streams())
        compressed = self._schema_name(self._topic_cid(topic)) == COMPRESSED
        i = 0
        for t, msg in self._iter_window(topic, start_ns, end_ns):
            where = f"{self.path}: {topic} at {t} ns"
            try:
                img = decode_compressed(msg, where) if compressed else decode_image(msg, where)
            except _MALFORMED as e:
                e = e if isinstance(e, BadFrame) else BadFrame(f"{where}: malformed message: {e}")
                self.warnings.add("skipped_frames", t, f"{e}; frame skipped")
                continue
            yield CameraFrame(i, t, img)
            i += 1

    def iter_sonar(
        self, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[SonarFrame]:
        """Sonar pings with ``start_ns ≤ stamp < end_ns`` (polar, or a Cartesian fan image)."""
        topic = self.sonar_topic
        if topic is None:
            raise no_stream_error("sonar", self.path, self.streams())
        is_fan = self._schema_name(self._topic_cid(topic)) == IMAGE
        meta = self._metadata_values("uwfuse.sonar") or {}
        T = extrinsic_matrix(
            meta.get("T_body_sensor"), self.cfg.sonar_extrinsic, f"{self.path}: uwfuse.sonar: "
        )
        geom: SonarGeometry | None = None
        i = -1
        for t, msg in self._iter_window(topic, start_ns, end_ns):
            where = f"{self.path}: {topic} at {t} ns"
            i += 1
            if is_fan:
                try:
                    img = decode_image(msg, where)
                except _MALFORMED as e:
                    e = e if isinstance(e, BadFrame) else BadFrame(f"{where}: malformed: {e}")
                    self.warnings.add("skipped_frames", t, f"{e}; frame skipped")
                    continue
                if geom is None:
                    geom = sonar_geometry_from_mapping(
                        meta, img.shape[:2], self.cfg, where + ": ", self.cfg.sonar_image_layout
                    )
                yield SonarFrame(i, t, img, geom)
                continue
            try:
                img, ranges, bearings = decode_sonar(msg, where)
            except _MALFORMED as e:
                e = e if isinstance(e, BadFrame) else BadFrame(f"{where}: malformed: {e}")
                self.warnings.add("skipped_frames", t, f"{e}; frame skipped")
                continue
            if (
                geom is None
                or not np.array_equal(geom.ranges_m, ranges)
                or not np.array_equal(geom.bearings_rad, bearings)
            ):
                if len(ranges) > 1 and np.any(np.diff(ranges) <= 0):
                    raise InputError(f"{where}: ranges must increase")
                tx = list(getattr(msg.ping_info, "tx_beamwidths", []) or [])
                ap = (
                    float(tx[0])
                    if tx and tx[0] > 0
                    else math.radians(float(meta.get("vertical_aperture_deg", 20.0)))
                )
                geom = SonarGeometry(ranges, bearings, T, vertical_aperture_rad=ap)
            yield SonarFrame(i, t, img, geom)

    def ground_truth(self) -> GroundTruth | None:
        cands = [
            cid
            for cid in self._channels
            if self._kind(cid) == "ground_truth" and self._count(cid) > 0
        ]
        if not cands:
            return None
        cands.sort(
            key=lambda c: ("ground_truth" not in self._channels[c].topic, self._channels[c].topic)
        )
        topic = self._channels[cands[0]].topic
        t, p, q = [], [], []
        for log_t, m in self._iter_raw(topic):
            try:
                pos, o = m.pose.position, m.pose.orientation
                row = (stamp_ns(m, log_t), (pos.x, pos.y, pos.z), (o.w, o.x, o.y, o.z))
            except _MALFORMED:
                continue
            t.append(row[0])
            p.append(row[1])
            q.append(row[2])
        if not t:
            return None
        rpy = matrix_to_rpy_batch(quat_wxyz_to_matrix_batch(np.asarray(q, dtype=float)))
        order = np.argsort(np.asarray(t), kind="stable")
        return GroundTruth(
            np.asarray(t, dtype=np.int64)[order], np.asarray(p, dtype=float)[order], rpy[order]
        )
