"""Atomic output: write to a temporary name in the same folder, then rename.

A failed or interrupted run leaves earlier outputs as they were and never a half-written file
that looks complete.
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from uwfuse.errors import OutputExistsError


def check_overwrite(paths: list[Path], overwrite: bool) -> None:
    """Raise :class:`OutputExistsError` if any of ``paths`` exists and ``overwrite`` is False."""
    if overwrite:
        return
    existing = [str(p) for p in paths if Path(p).exists()]
    if existing:
        raise OutputExistsError(
            f"output exists: {', '.join(existing)} (use --overwrite to replace it)"
        )


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    The temporary name is chosen before the file is created, so an interrupt (SIGTERM, Ctrl-C)
    at any point removes it: no ``.*.part`` file is left behind."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    for _ in range(100):
        tmp_path = path.parent / f".{path.name}.{secrets.token_hex(4)}.part"
        try:
            # mode 0o666 under the umask: the permissions a plain open(..., "w") gives
            os.close(os.open(tmp_path, flags, 0o666))
            break
        except FileExistsError:
            continue
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                tmp_path.unlink()
            raise
    else:
        raise FileExistsError(errno.EEXIST, "no free temporary name", str(path))
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", **kwargs) -> Iterator[IO]:
    """Open a temporary file beside ``path`` for writing; rename onto ``path`` on success."""
    with atomic_path(path) as tmp:
        with open(tmp, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())


def write_text(path: str | Path, text: str) -> None:
    """Atomically write a text file."""
    with atomic_open(path, "w", encoding="utf-8") as fh:
        fh.write(text)


def remove_tree(path: str | Path) -> None:
    """Remove ``path`` without ever following a symlink out of it: a link (or file) is
    unlinked, a real folder removed with :func:`shutil.rmtree` (which leaves links inside
    alone). Nothing there is not an error."""
    import shutil

    p = Path(path)
    if p.is_symlink() or (p.exists() and not p.is_dir()):
        p.unlink()
    elif p.is_dir():
        shutil.rmtree(p)


def lock_path_for(path: str | Path) -> Path:
    """The lock file of an output folder or file: ``.NAME.lock`` beside it."""
    p = Path(path)
    return p.parent / f".{p.name}.lock"


@contextlib.contextmanager
def output_lock(path: str | Path) -> Iterator[None]:
    """Hold an exclusive lock on the output ``path`` (``fcntl.flock`` on :func:`lock_path_for`,
    which holds the owner's pid, removed on release) for the whole command; a second writer
    gets :class:`~uwfuse.errors.OutputLockedError`. The kernel drops the lock if the process
    dies (the file then stays, unlocked, and is reused)."""
    import fcntl

    from uwfuse.errors import OutputLockedError

    lock = lock_path_for(path)
    above = next((p for p in lock.parents if p.exists()), None)
    if above is not None and not above.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, os.strerror(errno.ENOTDIR), str(above))
    lock.parent.mkdir(parents=True, exist_ok=True)
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = os.read(fd, 32).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise OutputLockedError(
                f"{path}: locked by pid {owner} (another uwfuse command is writing it)"
            ) from None
        st = os.fstat(fd)
        try:
            cur = os.stat(lock, follow_symlinks=False)
        except FileNotFoundError:
            cur = None
        if cur is not None and (cur.st_ino, cur.st_dev) == (st.st_ino, st.st_dev):
            break
        os.close(fd)  # its holder removed it as we opened it: lock the new one
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        with contextlib.suppress(OSError):
            lock.unlink()  # while still held, so no one locks the removed file
        os.close(fd)


def is_output_file(f: str | Path, out: str | Path) -> bool:
    """Whether ``f`` belongs to the output ``out``: ``out`` itself, a file below it, or below
    one of its siblings ``.OUT.*`` (lock, staging folder, previous run set aside). An output
    inside an input folder is never read as input."""
    f, out = Path(f).resolve(), Path(out).resolve()
    if f == out or out in f.parents:
        return True
    try:
        first = f.relative_to(out.parent).parts[0]
    except (ValueError, IndexError):
        return False
    return first.startswith(f".{out.name}.")


def input_files_outside(files: list[Path], out: str | Path | None) -> list[Path]:
    """``files`` without those of the output ``out`` (:func:`is_output_file`)."""
    return files if out is None else [f for f in files if not is_output_file(f, out)]
