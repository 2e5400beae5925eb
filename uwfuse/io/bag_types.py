"""Message types of a bag for ``rosbags``' (de)serializers: one typestore per bag.

Each connection's type is registered from the definition the bag carries (ROS 1 connection
headers, rosbag2 ``message_definitions`` or MCAP schemas, ``msg`` or ``idl`` text); where it
carries none (rosbag2 before Iron), from ``rosbags``' store of the distribution, else from
uwfuse's own ``uwfuse/io/msgdefs`` (``marine_acoustic_msgs``). One typestore per message
type; a type that cannot be had is recorded with the reason, so that only its topic fails,
when it is read.
"""

from __future__ import annotations

from typing import Any

from uwfuse.io.ros_messages import normalize_schema

#: the separator of concatenated IDL definitions in rosbag2 ``message_definitions``
_IDL_SEPARATOR = "=" * 80 + "\n"


def _types_of(conn: Any, ros1: bool, store_cache: dict[str, Any]) -> dict[str, Any]:
    """The parse trees (``rosbags`` Typesdict) of ``conn``'s type and its dependencies."""
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    fmt, text = conn.msgdef.format, conn.msgdef.data
    if fmt == MessageDefinitionFormat.MSG and text:
        return get_types_from_msg(text, conn.msgtype)
    if fmt == MessageDefinitionFormat.IDL and text:
        if not text.startswith(f"{_IDL_SEPARATOR}IDL: "):
            return get_types_from_idl(text)
        typs: dict[str, Any] = {}
        for part in text.split(_IDL_SEPARATOR)[1:]:
            typs.update(get_types_from_idl(part.split("\n", 1)[1]))
        return typs
    if "store" not in store_cache:
        store_cache["store"] = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    store = store_cache["store"]
    name = normalize_schema(conn.msgtype)
    if name in store.fielddefs:
        return get_types_from_msg(
            store.generate_msgdef(name, ros_version=1 if ros1 else 2)[0], name
        )
    if not ros1:
        from uwfuse.io.mcap_writer import schema_text

        try:
            return get_types_from_msg(schema_text(name), name)
        except FileNotFoundError:
            pass
    raise LookupError(
        f"type {conn.msgtype} has no definition in the bag, in rosbags' "
        f"{'ROS1_NOETIC' if ros1 else 'ROS2_HUMBLE'} store or in uwfuse's msgdefs"
    )


def bag_typestores(connections: list[Any], ros1: bool) -> dict[str, Any]:
    """Message type → ``rosbags`` typestore holding it (one per type, so that two
    connections whose definitions of a shared dependency differ are both read), or the
    text why it cannot be had. ``ros1``: a ROS 1 bag (``Stores.ROS1_NOETIC`` for what it
    lacks; else ``Stores.ROS2_HUMBLE``)."""
    from rosbags.typesys import Stores, get_typestore

    out: dict[str, Any] = {}
    cache: dict[str, Any] = {}
    # a connection carrying a definition first: the fallbacks serve only where none does
    for conn in sorted(connections, key=lambda c: not c.msgdef.data):
        if conn.msgtype in out:
            continue
        store = get_typestore(Stores.EMPTY)
        try:
            store.register(_types_of(conn, ros1, cache))
            out[conn.msgtype] = store
        except Exception as e:  # the msg/idl parsers and register() raise several kinds
            why = " ".join(str(e).split())
            why = why if len(why) <= 160 else why[:160] + "…"
            out[conn.msgtype] = f"message type {conn.msgtype} unusable ({type(e).__name__}: {why})"
    return out
