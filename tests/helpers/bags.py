"""A simulated dive's MCAP rewritten as a ROS 1 bag and a rosbag2 recording with ``rosbags``'
own writers (no uwfuse code reads or writes them here), and its sensor descriptions as the
camera.yaml / sonar.yaml a bag is read with."""

from __future__ import annotations

import json
from pathlib import Path

import yaml

HEADER = "std_msgs/msg/Header"


def _mcap_messages(mcap: Path):
    """A ``rosbags`` reader of the MCAP (its ``typestore`` from the MCAP's own schemas)."""
    from rosbags.highlevel import AnyReader

    return AnyReader([mcap])


def write_ros1_bag(mcap: Path, bag: Path, extra: tuple = ()) -> Path:
    """``mcap`` as a ROS 1 bag: definitions as ROS 1 has them (``Stores.ROS1_NOETIC`` for the
    standard types: ``CameraInfo`` ``D``/``K``, ``Header.seq``; ROS 1 form of the others),
    payloads converted CDR → ROS 1 serialization. ``extra``: (topic, type, log time ns,
    message object, the ROS 1 typestore it is of) written too."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    noetic = get_typestore(Stores.ROS1_NOETIC)
    with _mcap_messages(mcap) as reader, Writer(bag) as writer:
        ts = reader.typestore
        ros1 = get_typestore(Stores.EMPTY)  # the MCAP's types with the ROS 1 Header
        ros1.register({**ts.fielddefs, HEADER: noetic.fielddefs[HEADER]})
        conns = {}

        def conn_for(topic: str, msgtype: str, store=None):
            if topic not in conns:
                store = store or (noetic if msgtype in noetic.fielddefs else ros1)
                msgdef, md5 = store.generate_msgdef(msgtype, ros_version=1)
                conns[topic] = writer.add_connection(topic, msgtype, msgdef=msgdef, md5sum=md5)
            return conns[topic]

        for conn, t, raw in reader.messages():
            writer.write(conn_for(conn.topic, conn.msgtype), t, ts.cdr_to_ros1(raw, conn.msgtype))
        for topic, msgtype, t, msg, store in extra:
            writer.write(conn_for(topic, msgtype, store), t, store.serialize_ros1(msg, msgtype))
    return bag


def write_rosbag2(mcap: Path, out: Path, storage: str = "sqlite3") -> Path:
    """``mcap`` as a rosbag2 directory (``storage`` sqlite3 or mcap, version 9): each message
    deserialized and serialized again with the typestore of the MCAP's schemas."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with _mcap_messages(mcap) as reader, Writer(out, version=9, storage_plugin=plugin) as writer:
        ts = reader.typestore
        conns = {}
        for conn, t, raw in reader.messages():
            if conn.topic not in conns:
                conns[conn.topic] = writer.add_connection(conn.topic, conn.msgtype, typestore=ts)
            msg = ts.deserialize_cdr(raw, conn.msgtype)
            writer.write(conns[conn.topic], t, ts.serialize_cdr(msg, conn.msgtype))
    return out


def write_sidecars(mcap: Path, folder: Path) -> list[Path]:
    """The MCAP's ``uwfuse.camera`` / ``uwfuse.sonar`` metadata as ``camera.yaml`` /
    ``sonar.yaml`` in ``folder`` (the simulator writes each value JSON-encoded; plain text
    is kept as it is)."""
    from mcap.reader import make_reader

    def value(text: str):
        try:
            return json.loads(text)
        except json.JSONDecodeError:
            return text

    out = []
    with mcap.open("rb") as fh:
        for rec in make_reader(fh).iter_metadata():
            if rec.name in ("uwfuse.camera", "uwfuse.sonar"):
                keys = {k: value(v) for k, v in rec.metadata.items()}
                p = folder / f"{rec.name.split('.')[1]}.yaml"
                p.write_text(yaml.safe_dump(keys), encoding="utf-8")
                out.append(p)
    return out
