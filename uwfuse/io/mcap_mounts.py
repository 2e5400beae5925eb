"""The sensor mounts of an MCAP log (:mod:`uwfuse.io.mounts` gives the order): the metadata
records ``uwfuse.camera`` / ``uwfuse.sonar``, else the ``tf2_msgs/msg/TFMessage`` topics —
``/tf_static`` (every topic named ``*tf_static``), then ``/tf`` (the others) around the
sensor's first message — composed from ``[input] body_frame`` to that message's
``header.frame_id`` and converted to uwfuse's axes once (:mod:`uwfuse.io.tf_tree`). A DVL
message's axes (:meth:`McapMounts.velocity_axes`) come from the same trees, else its frame's
name.
"""

from __future__ import annotations

from functools import cached_property
from typing import Any

import numpy as np

from uwfuse.io.mounts import Mount, resolve_mount
from uwfuse.io.tf_tree import (
    TF_MESSAGE,
    TF_WINDOW_NS,
    TfTree,
    describe_edges,
    is_frd,
    looks_optical,
    ros_to_uwfuse,
)

#: ``inspect`` reads at most this many /tf messages to list the dynamic edges
INSPECT_TF_MESSAGES = 1000


class McapMounts:
    """Mount look-ups of one :class:`~uwfuse.io.mcap_reader.McapSource` (``src``), cached."""

    def __init__(self, src: Any):
        self.src = src
        self._mounts: dict[str, Mount] = {}
        self._axes: dict[str, np.ndarray] = {}
        self._chained: dict[str, np.ndarray | None] = {}

    @cached_property
    def _tf_topics(self) -> tuple[list[str], list[str]]:
        """(static topics, dynamic topics) of schema ``tf2_msgs/msg/TFMessage``."""
        src = self.src
        topics = sorted(
            {src._channels[c].topic for c in src._first_cids() if src._schema_name(c) == TF_MESSAGE}
        )
        static = [t for t in topics if t.rstrip("/").endswith("tf_static")]
        return static, [t for t in topics if t not in static]

    @cached_property
    def static_tree(self) -> TfTree:
        """Every transform of the static topics."""
        tree = TfTree()
        for topic in self._tf_topics[0]:
            for _log_t, msg in self.src._iter_raw(topic):
                tree.add(msg, static=True)
        return tree

    def tree_at(self, t_ns: int) -> TfTree:
        """The static tree plus the /tf samples logged within :data:`TF_WINDOW_NS` (and the
        stamp slack) of ``t_ns``."""
        tree = TfTree(static=dict(self.static_tree.static))
        pad = TF_WINDOW_NS + int(self.src.cfg.stamp_slack_s * 1e9)
        for topic in self._tf_topics[1]:
            for log_t, msg in self.src._iter_raw(topic, max(0, t_ns - pad)):
                if log_t > t_ns + pad:
                    break
                tree.add(msg, static=False)
        return tree

    def edges_seen(self) -> list[tuple[str, str, str]]:
        """(parent, child, static|dynamic) of the static topics and the first
        :data:`INSPECT_TF_MESSAGES` messages of the dynamic ones (``inspect``)."""
        tree = TfTree(static=dict(self.static_tree.static))
        for topic in self._tf_topics[1]:
            for n, (_log_t, msg) in enumerate(self.src._iter_raw(topic)):
                if n >= INSPECT_TF_MESSAGES:
                    break
                tree.add(msg, static=False)
        return tree.edges()

    def _first_message(self, kind: str) -> tuple[str | None, int | None]:
        """(header.frame_id, stamp ns) of the ``kind`` stream's first message."""
        src = self.src
        topic = src.camera_topic if kind == "camera" else src.sonar_topic
        if topic is None:
            return None, None
        first = next(src._iter_window(topic, kind, None, None), None)
        if first is None:
            return None, None
        t, msg = first
        frame = str(getattr(msg.header, "frame_id", "") or "").lstrip("/")
        return frame or None, int(t)

    def _from_tf(self, kind: str) -> tuple[Mount | None, str | None, str]:
        """(mount or None, the sensor's frame id, why none) from the transform topics."""
        static, dynamic = self._tf_topics
        frame, t = self._first_message(kind)
        body = self.src.cfg.body_frame
        if not static and not dynamic:
            return None, frame, f"the log has no {TF_MESSAGE} topic"
        if frame is None:
            return None, frame, f"the {kind} messages have an empty header.frame_id"
        T, via, edges = self._chain(frame, t)
        if T is None:
            bad = self.static_tree.bad
            why = (
                f"no transform chain from body frame '{body}' to '{frame}' (edges seen: "
                f"{describe_edges(edges)}" + (f"; {bad} unreadable" if bad else "") + ")"
            )
            return None, frame, why
        if kind == "camera" and not looks_optical(frame):
            self.src.warnings.add(
                "camera_frame_not_optical",
                frame,
                f"{self.src.path}: camera frame '{frame}' does not look like an optical frame "
                "(x right, y down, z forward, REP 103 '*_optical'); taken as one",
            )
        T_uw = ros_to_uwfuse(np.asarray(T), kind, body, frame)
        return Mount(T_uw, f"{via} {body}→{frame}"), frame, ""

    def _chain(self, frame: str, t: int | None) -> tuple[Any, str, Any]:
        """(T_body_frame in ROS conventions or None, the topics it came from, the edges of the
        tree looked in): the static topics' chain from ``[input] body_frame`` to ``frame``,
        else /tf's around ``t`` ns."""
        static, dynamic = self._tf_topics
        body = self.src.cfg.body_frame
        T = self.static_tree.lookup(body, frame)
        if T is None and dynamic and t is not None:
            tree = self.tree_at(t)
            return (
                tree.lookup(body, frame, t),
                f"{' '.join(dynamic)} at {t / 1e9:.3f} s",
                tree.edges(),
            )
        return T, " ".join(static) or "/tf_static", self.static_tree.edges()

    def _from_tf_static(self, kind: str) -> Mount | None:
        """The ``kind`` sensor's mount from the static topics alone (None: no static topic or
        no chain), to compare with a described one; no warning of its own."""
        static = self._tf_topics[0]
        if not static:
            return None
        frame, _t = self._first_message(kind)
        body = self.src.cfg.body_frame
        T = self.static_tree.lookup(body, frame) if frame is not None else None
        if T is None:
            return None
        T_uw = ros_to_uwfuse(np.asarray(T), kind, body, str(frame))
        return Mount(T_uw, f"{' '.join(static)} {body}→{frame}")

    def chained_axes(self, frame: str, t_ns: int) -> np.ndarray | None:
        """``R_frd_frame`` (3×3) from the chain ``[input] body_frame`` → ``frame`` on the
        static topics, else on /tf around ``t_ns`` (ns); None without one. Resolved once per
        frame."""
        frame = frame.lstrip("/")
        if frame not in self._chained:
            T = self._chain(frame, t_ns)[0] if frame else None
            body = self.src.cfg.body_frame
            self._chained[frame] = (
                None if T is None else ros_to_uwfuse(np.asarray(T), "dvl", body, frame)[:3, :3]
            )
        return self._chained[frame]

    def velocity_axes(self, frame: str, t_ns: int) -> np.ndarray:
        """``R_frd_frame`` (3×3): a vector in ROS frame ``frame`` (a DVL message's) → the body
        FRD. From the transform chain (:meth:`chained_axes`); else by name: ``*_frd`` /
        ``*_ned`` FRD, else FLU (REP 103), warning ``dvl_frame_by_name``. Resolved once per
        frame."""
        frame = frame.lstrip("/")
        if frame in self._axes:
            return self._axes[frame]
        body = self.src.cfg.body_frame
        chained = self.chained_axes(frame, t_ns)
        if chained is not None:
            R = chained
        else:
            frd = is_frd(frame)
            R = np.eye(3) if frd else np.diag([1.0, -1.0, -1.0])
            self.src.warnings.add(
                "dvl_frame_by_name",
                frame,
                f"{self.src.path}: no transform chain from body frame '{body}' to DVL frame "
                f"'{frame}'; its velocity read as {'FRD' if frd else 'FLU (REP 103)'} body axes",
            )
        self._axes[frame] = R
        return R

    def mount(self, kind: str) -> Mount:
        """The ``kind`` ("camera" / "sonar") sensor's mount, resolved once."""
        if kind not in self._mounts:
            src = self.src
            keys, where, described_by = src._sensor_keys(kind)
            static, dynamic = self._tf_topics
            self._mounts[kind] = resolve_mount(
                kind,
                src.cfg,
                (keys or {}).get("T_body_sensor"),
                described_by,
                where,
                src.warnings,
                tf=lambda: self._from_tf(kind),
                tf_places=[*(static or ["/tf_static"]), *(dynamic or ["/tf"])],
                tf_static=lambda: self._from_tf_static(kind),
            )
        return self._mounts[kind]
