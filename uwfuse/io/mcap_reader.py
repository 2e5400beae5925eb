"""ROS 2 MCAP reader (``mcap`` + ``mcap-ros2-support``), streaming one message at a time.

Topics and frames as :mod:`uwfuse.io.ros_log_source` describes them; extrinsics and what
else the messages lack from the metadata records ``uwfuse.camera`` / ``uwfuse.sonar`` (keys as
camera.yaml / sonar.yaml).

Chunks are read one at a time through :mod:`uwfuse.io.mcap_salvage` (log-time order, each
CRC checked, its declared size capped by ``[input] max_chunk_mib``), every channel of a topic
merged; frames are yielded in header-stamp order with outliers, duplicates and late stamps
dropped and counted (:mod:`uwfuse.io.stamps`).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

from uwfuse.errors import InputError
from uwfuse.io.config import InputConfig
from uwfuse.io.mcap_index import MAGIC, NeedScan, read_index
from uwfuse.io.mcap_salvage import cached_scan, salvage_messages
from uwfuse.io.ros_log_source import RosLogSource
from uwfuse.io.sensors import parse_metadata_values


class McapSource(RosLogSource):
    """An MCAP file opened for reading (implements :class:`~uwfuse.io.frames.Source`).

    Damaged files: with an intact summary (its CRC, and message-index times inside their
    chunk's span) the chunk and message indexes are used (no decompression); without one
    (truncated file, cut mid-chunk, corrupt footer/summary/index) the file is streamed once,
    keeping every chunk that reads and passes its CRC up to the first unreadable record.
    Lost data goes to :attr:`warnings` (``mcap_truncated``, ``mcap_corrupt_chunks``,
    ``mcap_corrupt_summary``, ``mcap_oversized_chunks``) with byte offsets and log times; a
    chunk whose CRC fails while streaming frames is skipped the same way. Dropped frames are
    counted once each (``outlier_timestamp``, ``duplicate_timestamps``,
    ``backwards_timestamps``, ``oversized_frames``, ``skipped_frames``). A file with no
    readable channel at all is an :class:`~uwfuse.errors.InputError`.
    """

    def __init__(
        self,
        path: Path,
        config: InputConfig,
        camera_topic: str | None = None,
        sonar_topic: str | None = None,
    ):
        super().__init__(path, config)
        #: the summary and its chunk index are usable (else the file was scanned)
        self._intact = True
        try:
            st = self.path.stat()
            self._size = st.st_size
            with self.path.open("rb") as fh:
                if fh.read(8) != MAGIC:
                    raise InputError(f"{self.path}: not an MCAP file (no MCAP magic at byte 0)")
                try:
                    idx = read_index(fh, self.path, self._size, self.warnings)
                except NeedScan as why:
                    scan = cached_scan(
                        fh, self.path, st.st_size, st.st_mtime_ns, str(why), config.max_chunk_bytes
                    )
                    idx, self._intact = scan.index, False
                    for kind, d in scan.lost.items():
                        for k, msg in d.items():
                            self.warnings.add(kind, k, msg)
        except OSError as e:
            raise InputError(f"{self.path}: cannot read: {e}") from None
        self._chunks, self._index = idx.chunks, idx.times
        self._channels, self._schemas = idx.channels, idx.schemas
        self._metadata, self._statistics = idx.metadata, idx.statistics
        if not self._channels:
            lost = [m for d in self.warnings.items.values() for m in d.values()]
            detail = lost[0].removeprefix(f"{self.path}: ") if lost else "no channel records"
            raise InputError(f"{self.path}: not a readable MCAP file: {detail}")
        self._decoders: dict[int, Any] = {}
        self._choose_topics(camera_topic, sonar_topic)

    # -------------------------------------------------------------- messages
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
        """(log_time, decoded message) of ``topic`` (every channel of it) in log-time order,
        from ``start_log_ns``.

        A message the CDR decoder rejects is skipped (warning ``skipped_frames``)."""
        self._cid(topic)
        cids = self._cids(topic)
        decoders = {}
        for cid in cids:
            schema = self._schemas.get(self._channels[cid].schema_id)
            if schema is None:
                raise InputError(f"{self.path}: topic {topic} has no schema")
            decoders[cid] = self._decoder(schema)
        t0 = -1 if start_log_ns is None else int(start_log_ns)
        for log_t, cid, data in self._payloads(cids, t0):
            try:
                msg = decoders[cid](data)
            except Exception as e:  # the CDR decoder raises plain exceptions
                self.warnings.add(
                    "skipped_frames",
                    log_t,
                    f"{self.path}: {topic}: message at log time {log_t} ns cannot be "
                    f"decoded ({type(e).__name__}: {e}); skipped",
                )
                continue
            yield log_t, msg

    def _payloads(self, cids: frozenset[int], t0: int) -> Iterator[tuple[int, int, bytes]]:
        """(log_time, channel id, payload) of the channels ``cids`` from log time ``t0``,
        chunk by chunk (:func:`~uwfuse.io.mcap_salvage.salvage_messages`), in the order of
        ``mcap``'s ``iter_messages(log_time_order=True)``."""
        refs = [c for c in self._chunks if cids & c.channels and c.end_ns >= t0]
        yield from salvage_messages(
            self.path, refs, cids, t0, self._size, self.warnings, self.cfg.max_chunk_bytes
        )

    def _metadata_values(self, name: str) -> dict[str, Any] | None:
        d = self._metadata.get(name)
        return parse_metadata_values(d) if d is not None else None

    def _sensor_keys(self, sensor: str) -> tuple[dict[str, Any] | None, str, str]:
        """The metadata record ``uwfuse.<sensor>``."""
        name = f"uwfuse.{sensor}"
        return self._metadata_values(name), f"{self.path}: {name}: ", f"mcap metadata {name}"
