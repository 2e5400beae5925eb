"""One exception hierarchy for uwfuse; the CLI turns it into exit codes in one place.

Exit codes: 0 ok, 1 bad input or failed run (:class:`UwfuseError`), 2 usage (click's own).
Messages are one line and say what and where (file, topic, frame, row).
"""

from __future__ import annotations

import os


class UwfuseError(Exception):
    """Base of every error uwfuse raises on purpose. Exit code 1."""

    exit_code = 1


class InputError(UwfuseError):
    """Input data is missing, unreadable or inconsistent (file, topic, frame or row named)."""


class ConfigError(UwfuseError):
    """A configuration file has an unknown key, a wrong type or an invalid value."""


class StreamNotFoundError(InputError):
    """No camera or sonar stream found in an input (the message lists what is there)."""


class OutputExistsError(UwfuseError):
    """An output exists and ``--overwrite`` was not given."""


class OutputLockedError(UwfuseError):
    """Another uwfuse command holds the lock on the same output."""


class RunError(UwfuseError):
    """A stage failed for a reason other than bad input (e.g. the optimizer)."""


class WorkerDiedError(RunError):
    """A pool worker process died (killed by a signal, e.g. the OOM killer): the run stops and
    keeps its checkpoints for ``--resume``."""


def escape(text: object) -> str:
    """``text`` with every non-printable character (newline, tab, ESC, …) written as its Python
    escape (``\\n``, ``\\x1b``), so a message naming an odd path stays one line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


def describe_os_error(e: OSError) -> str:
    """``PATH: reason`` of an :class:`OSError` (``PATH -> PATH2`` for a rename), escaped."""
    reason = e.strerror or str(e) or type(e).__name__
    paths = [os.fsdecode(p) for p in (e.filename, e.filename2) if p is not None]
    return escape(f"{' -> '.join(paths)}: {reason}" if paths else reason)
