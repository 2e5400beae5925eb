"""The channels of an MCAP file by topic: what each is, how many messages, which to use.

A topic may be published on several channel ids (a recorder restarted, two writers): every
channel of a topic is one stream, its messages and counts merged.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np

from uwfuse.errors import InputError
from uwfuse.io.frames import StreamInfo, no_stream_error
from uwfuse.io.nav_messages import DVL, FLUID_PRESSURE, IMU, ODOMETRY, TWIST_COV
from uwfuse.io.ros_messages import CAMERA_INFO, COMPRESSED, IMAGE, POSE, SONAR, normalize_schema
from uwfuse.io.tf_tree import TF_MESSAGE

log = logging.getLogger("uwfuse")


class McapChannels:
    """Channel and schema records by id and the index's per-channel log times, by topic.

    Subclasses set ``path``, ``_channels``, ``_schemas``, ``_index`` (channel id → sorted
    log times, ns), ``_statistics``, ``camera_topic`` and ``sonar_topic``."""

    path: Any
    _channels: dict[int, Any]
    _schemas: dict[int, Any]
    _index: dict[int, np.ndarray]
    _statistics: Any
    camera_topic: str | None
    sonar_topic: str | None
    #: the navigation topics used (:meth:`_nav_topic`), None where the file has none
    depth_topic: str | None = None
    attitude_topic: str | None = None
    dvl_topic: str | None = None
    ins_topic: str | None = None

    # -------------------------------------------------------------- channels
    def _schema_name(self, cid: int) -> str:
        ch = self._channels[cid]
        s = self._schemas.get(ch.schema_id)
        return normalize_schema(s.name) if s is not None else "(no schema)"

    def _count(self, cid: int) -> int:
        """Messages of the topic of channel ``cid`` (every channel of that topic)."""
        n = 0
        st = self._statistics
        for c in self._cids(self._channels[cid].topic):
            if self._index and c in self._index:
                n += len(self._index[c])
            elif st is not None:
                n += int(st.channel_message_counts.get(c, 0))
        return n

    def _cids(self, topic: str) -> frozenset[int]:
        """Every channel id publishing ``topic``."""
        return frozenset(c for c, ch in self._channels.items() if ch.topic == topic)

    def _first_cids(self) -> list[int]:
        """One channel id per topic (the lowest)."""
        first: dict[str, int] = {}
        for cid in sorted(self._channels):
            first.setdefault(self._channels[cid].topic, cid)
        return list(first.values())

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
        if name == FLUID_PRESSURE:
            return "depth"
        if name == IMU:
            return "attitude"
        if name in (TWIST_COV, DVL):
            return "dvl"
        if name == ODOMETRY:
            return "ins"
        if name == TF_MESSAGE:
            return "tf"
        return "other"

    def _topic_cid(self, topic: str) -> int | None:
        cids = self._cids(topic)
        return min(cids) if cids else None

    def _cid(self, topic: str) -> int:
        """The channel id of ``topic``, which must exist."""
        cid = self._topic_cid(topic)
        if cid is None:
            raise no_stream_error(f"topic {topic}", self.path, self.streams(mark=False))
        return cid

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
        cands = [c for c in self._first_cids() if self._kind(c) == kind and self._count(c) > 0]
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

    def _topic_times(self, topic: str) -> np.ndarray | None:
        """Sorted log times (ns) of every channel of ``topic`` from the index, or None."""
        parts = [self._index[c] for c in self._cids(topic) if self._index and c in self._index]
        return np.sort(np.concatenate(parts)) if parts else None

    def _best_topic(self, kind: str, key: Callable[[str], Any]) -> str | None:
        """The topic of a ``kind`` channel with messages that sorts first by ``key`` (a topic
        → sort key), or None if there is none."""
        topics = [
            ch.topic
            for cid, ch in self._channels.items()
            if self._kind(cid) == kind and self._count(cid) > 0
        ]
        return min(topics, key=key) if topics else None

    def _nav_topic(self, kind: str) -> str | None:
        """The ``depth``, ``attitude``, ``dvl`` or ``ins`` topic with the most messages (then
        by name)."""
        return self._best_topic(kind, lambda t: (-self._count(self._topic_cid(t) or 0), t))

    def _camera_info_topic(self) -> str | None:
        """The CameraInfo topic beside the camera topic (same namespace), else the first."""
        ns = self.camera_topic.rsplit("/", 1)[0] if self.camera_topic else ""
        return self._best_topic("camera_info", lambda t: (not t.startswith(ns + "/"), t))

    def ground_truth_topic(self) -> str | None:
        """The ``PoseStamped`` topic read as ground truth: one named ``…ground_truth…``
        first, else the first by name; None if there is none."""
        return self._best_topic("ground_truth", lambda t: ("ground_truth" not in t, t))

    def streams(self, mark: bool = True) -> list[StreamInfo]:
        out = []
        used = (
            (
                {self.camera_topic, self.sonar_topic, self.depth_topic, self.attitude_topic}
                | {self.dvl_topic, self.ins_topic, self.ground_truth_topic()}
            )
            - {None}
            if mark
            else set()
        )
        info_topic = self._camera_info_topic() if mark and self.camera_topic else None
        for cid in sorted(self._first_cids(), key=lambda c: self._channels[c].topic):
            ch = self._channels[cid]
            t = self._topic_times(ch.topic)
            n = self._count(cid)
            kind = self._kind(cid)
            if mark and kind == "camera" and ch.topic == self.sonar_topic:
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
