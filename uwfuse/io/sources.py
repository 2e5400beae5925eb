"""Open a dive log (``.mcap`` file, ROS 1 ``.bag``, rosbag2 directory or ``.db3`` file, or
mission folder) as a :class:`~uwfuse.io.frames.Source`: the reader is chosen by the input's
type.

:class:`Warnings`, :func:`reset_warning_log` and :func:`no_stream_error` are re-exported for
callers that imported them from here; their homes are :mod:`uwfuse.io.warnings` and
:mod:`uwfuse.io.frames`.
"""

from __future__ import annotations

from pathlib import Path

from uwfuse.errors import InputError
from uwfuse.io.bag_reader import BagSource, is_bag
from uwfuse.io.config import InputConfig
from uwfuse.io.folder_reader import FolderSource
from uwfuse.io.frames import Source, no_stream_error
from uwfuse.io.mcap_reader import McapSource
from uwfuse.io.warnings import Warnings, reset_warning_log

__all__ = [
    "Warnings",
    "input_files",
    "no_stream_error",
    "open_source",
    "reset_warning_log",
]


def open_source(
    path: str | Path,
    input_cfg: InputConfig | None = None,
    camera_topic: str | None = None,
    sonar_topic: str | None = None,
) -> Source:
    """Open ``path`` (an ``.mcap`` file, a bag or a mission folder) for streaming.

    ``input_cfg`` describes what the input lacks (defaults when None); topics choose among
    several camera/sonar streams of an MCAP file or bag.
    """
    cfg = input_cfg if input_cfg is not None else InputConfig()
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file or folder")
    if is_bag(p):
        return BagSource(p, cfg, camera_topic=camera_topic, sonar_topic=sonar_topic)
    if p.is_dir():
        if camera_topic or sonar_topic:
            raise InputError(f"{p}: --camera-topic/--sonar-topic apply to MCAP and bag input only")
        return FolderSource(p, cfg)
    if p.suffix.lower() == ".mcap":
        return McapSource(p, cfg, camera_topic=camera_topic, sonar_topic=sonar_topic)
    raise InputError(
        f"{p}: not an .mcap, .bag or .db3 file, a rosbag2 directory or a mission folder"
    )


def input_files(path: str | Path) -> list[Path]:
    """The input file itself, or every file below an input folder, sorted."""
    p = Path(path)
    return [p] if p.is_file() else sorted(f for f in p.rglob("*") if f.is_file())
