"""ROS 1 bags and rosbag2 recordings read through ``rosbags`` (pure Python, no ROS).

Inputs: a ROS 1 ``.bag`` file; a rosbag2 directory (``metadata.yaml`` with ``.db3`` or
``.mcap`` storage files) or a single ``.db3`` file. Messages are deserialized with the types
of :mod:`uwfuse.io.bag_types` and read as :mod:`uwfuse.io.ros_log_source` describes
(the same decoders as MCAP input). ROS 1 messages are seen with their ROS 2 field names
(``CameraInfo`` ``K``/``D`` as ``k``/``d``); ROS 1 ``time`` is ``sec``/``nanosec``.

Bags have no metadata records: the mounts and what else the messages lack come from
``camera.yaml`` / ``sonar.yaml`` (keys as a mission folder's) beside the bag file or inside
the rosbag2 directory, else from the ``[input]`` config. Log times are the bag's receive
times (ns).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uwfuse.errors import InputError
from uwfuse.io.bag_types import bag_typestores
from uwfuse.io.config import InputConfig
from uwfuse.io.folder_reader import read_yaml
from uwfuse.io.ros_log_source import RosLogSource
from uwfuse.io.ros_messages import CAMERA_INFO, normalize_schema

#: suffixes of the bag files this reader opens (a rosbag2 directory has ``metadata.yaml``)
BAG_SUFFIXES = (".bag", ".db3")


def is_bag(path: Path) -> bool:
    """``path`` is a ``.bag`` / ``.db3`` file or a rosbag2 directory."""
    if path.is_dir():
        return (path / "metadata.yaml").is_file()
    return path.suffix.lower() in BAG_SUFFIXES


def bag_sidecars(path: Path) -> list[Path]:
    """The sensor descriptions (``camera.yaml``, ``sonar.yaml``) a bag is read with, where
    they exist: beside the bag file, or inside the rosbag2 directory."""
    d = path if path.is_dir() else path.parent
    return [d / n for n in ("camera.yaml", "sonar.yaml") if (d / n).is_file()]


@dataclass(frozen=True)
class _Channel:
    """A bag connection as :class:`~uwfuse.io.mcap_channels.McapChannels` sees a channel."""

    topic: str
    schema_id: int


@dataclass(frozen=True)
class _Schema:
    id: int
    name: str


class _Ros2Names:
    """A ROS 1 message read by its ROS 2 field names (``CameraInfo.K`` as ``k``)."""

    def __init__(self, msg: Any):
        self._msg = msg

    def __getattr__(self, name: str) -> Any:
        try:
            return getattr(self._msg, name)
        except AttributeError:
            return getattr(self._msg, name.upper())


def _read_errors() -> tuple[type[BaseException], ...]:
    """What ``rosbags`` readers raise for a damaged file (the ROS 1 reader checks some of
    its records with ``assert``)."""
    import apsw
    from rosbags.rosbag1 import ReaderError as ReaderError1
    from rosbags.rosbag2 import ReaderError as ReaderError2

    errors = (ReaderError1, ReaderError2, apsw.Error, OSError, EOFError, ValueError, KeyError)
    return (*errors, AssertionError)


def _open_reader(path: Path, ros1: bool) -> Any:
    """An opened ``rosbags`` reader; :class:`InputError` saying why it cannot be opened."""
    from rosbags.rosbag1 import Reader as Reader1
    from rosbags.rosbag2 import Reader as Reader2

    kind = "ROS 1 bag" if ros1 else "rosbag2 recording"
    try:
        reader = Reader1(path) if ros1 else Reader2(path)
        reader.open()
    except _read_errors() as e:
        why = " ".join(str(e).split()) or type(e).__name__
        hint = " (an unindexed or cut bag: `rosbag reindex` it)" if ros1 else ""
        raise InputError(f"{path}: not a readable {kind}: {why}{hint}") from None
    return reader


def _connection_times(reader: Any, conns: list[Any], ros1: bool) -> dict[int, np.ndarray]:
    """Sorted log times (ns) of each connection, without reading the payloads where the
    storage allows: ROS 1 from the bag's index, rosbag2 sqlite3 from the ``messages``
    table's timestamps; else by reading the messages once."""
    if ros1:
        return {c.id: np.asarray([e.time for e in reader.indexes[c.id]], np.int64) for c in conns}
    from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader

    storage = reader.storage
    parts = getattr(storage, "storages", [storage])
    times: dict[int, list[int]] = {c.id: [] for c in conns}
    if parts and all(isinstance(s, Sqlite3Reader) and s.dbconn is not None for s in parts):
        top = {(c.topic, c.msgtype): c.id for c in conns}
        for s in parts:
            ids = {sc.id: top.get((sc.topic, sc.msgtype)) for sc in s.connections}
            for tid, t in s.dbconn.execute("SELECT topic_id, timestamp FROM messages"):
                cid = ids.get(tid)
                if cid is not None:
                    times[cid].append(int(t))
    else:
        for conn, t, _raw in reader.messages(connections=conns):
            times[conn.id].append(int(t))
    return {cid: np.sort(np.asarray(v, np.int64)) for cid, v in times.items()}


class BagSource(RosLogSource):
    """A ROS 1 bag or rosbag2 recording opened for reading (implements
    :class:`~uwfuse.io.frames.Source`).

    A file ``rosbags`` cannot open (truncated, unindexed, not a bag) is an
    :class:`~uwfuse.errors.InputError`; a message that does not deserialize is skipped
    (warning ``skipped_frames``); a topic whose type has no usable definition is an
    :class:`~uwfuse.errors.InputError` when it is read."""

    def __init__(
        self,
        path: Path,
        config: InputConfig,
        camera_topic: str | None = None,
        sonar_topic: str | None = None,
    ):
        super().__init__(path, config)
        self.ros1 = self.path.is_file() and self.path.suffix.lower() == ".bag"
        self._reader = _open_reader(self.path, self.ros1)
        where = f"{self.path}: not a readable {'ROS 1 bag' if self.ros1 else 'rosbag2 recording'}"
        try:
            conns = list(self._reader.connections)
            self._index = _connection_times(self._reader, conns, self.ros1)
        except _read_errors() as e:
            raise InputError(f"{where}: {' '.join(str(e).split())}") from None
        if not conns:
            raise InputError(f"{self.path}: the bag has no topics")
        self._conns = {c.id: c for c in conns}
        self._types = bag_typestores(conns, self.ros1)
        sids = {t: i for i, t in enumerate(sorted({c.msgtype for c in conns}), 1)}
        self._schemas = {i: _Schema(i, t) for t, i in sids.items()}
        self._channels = {c.id: _Channel(c.topic, sids[c.msgtype]) for c in conns}
        self._statistics = None
        self._dir = self.path if self.path.is_dir() else self.path.parent
        self._yaml = {s: read_yaml(self._dir / f"{s}.yaml") for s in ("camera", "sonar")}
        self._choose_topics(camera_topic, sonar_topic)

    def _sensor_keys(self, sensor: str) -> tuple[dict[str, Any] | None, str, str]:
        """``camera.yaml`` / ``sonar.yaml`` beside the bag."""
        p = self._dir / f"{sensor}.yaml"
        return self._yaml[sensor], f"{p}: ", f"{p.name} beside the bag"

    def _iter_raw(self, topic: str, start_log_ns: int | None = None) -> Iterator[tuple[int, Any]]:
        """(log_time, deserialized message) of every connection of ``topic`` in log-time
        order from ``start_log_ns``; messages that do not deserialize are skipped (warning
        ``skipped_frames``)."""
        conns = [self._conns[c] for c in sorted(self._cids(topic))]
        if not conns:
            self._cid(topic)  # raises: no such topic
        stores = {c.msgtype: self._types[c.msgtype] for c in conns}
        for why in stores.values():
            if isinstance(why, str):
                raise InputError(f"{self.path}: {topic}: {why}")
        ros1_names = {t for t in stores if self.ros1 and normalize_schema(t) == CAMERA_INFO}
        messages = self._reader.messages(connections=conns, start=start_log_ns)
        last = start_log_ns or 0
        while True:
            try:
                conn, log_t, raw = next(messages)
            except StopIteration:
                return
            except _read_errors() as e:
                why = " ".join(str(e).split()) or "a record fails its check"
                raise InputError(
                    f"{self.path}: {topic}: damaged after log time {last} ns "
                    f"({type(e).__name__}: {why})"
                ) from None
            last = int(log_t)
            try:
                store = stores[conn.msgtype]
                if self.ros1:
                    msg = store.deserialize_ros1(raw, conn.msgtype)
                else:
                    msg = store.deserialize_cdr(raw, conn.msgtype)
            except Exception as e:  # rosbags' deserializers raise plain exceptions
                self.warnings.add(
                    "skipped_frames",
                    log_t,
                    f"{self.path}: {topic}: message at log time {log_t} ns cannot be "
                    f"deserialized ({type(e).__name__}: {e}); skipped",
                )
                continue
            yield last, (_Ros2Names(msg) if conn.msgtype in ros1_names else msg)
