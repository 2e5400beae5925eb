"""Running ``estimate``'s jobs: on any :class:`concurrent.futures.Executor` (a spawn
:class:`~concurrent.futures.ProcessPoolExecutor` of ``workers`` processes, or this process
alone), results in job order whatever order they finish in; a progress bar on stderr; SIGTERM
handled as Ctrl-C. Every process that runs jobs has OpenCV's own threads at 1."""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from typing import Any

import click

from uwfuse.errors import WorkerDiedError


def limit_threads() -> None:
    """OpenCV's own threads at 1 (the jobs are the unit of parallelism)."""
    import cv2

    cv2.setNumThreads(1)


def init_worker() -> None:
    """A pool worker's initializer: :func:`limit_threads`; Ctrl-C left to the main process
    (which stops the workers)."""
    limit_threads()
    if mp.parent_process() is not None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)


class InlineExecutor(Executor):
    """An executor running each job in this process as it is submitted, after the workers'
    :func:`limit_threads` (OpenCV's thread count is restored on shutdown)."""

    def __init__(self) -> None:
        import cv2

        self._threads = cv2.getNumThreads()
        limit_threads()

    def submit(self, fn: Callable, /, *args: Any, **kwargs: Any) -> Future:
        f: Future = Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except Exception as e:  # noqa: BLE001 - the future carries it, as a pool's does
            f.set_exception(e)
        return f

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        import cv2

        cv2.setNumThreads(self._threads)


@contextlib.contextmanager
def executor(workers: int) -> Iterator[Executor]:
    """``workers`` spawn processes (:func:`init_worker`), or this process for 1. On an
    exception (Ctrl-C included) the pool's processes are stopped at once."""
    if workers == 1:
        inline = InlineExecutor()
        try:
            yield inline
        finally:
            inline.shutdown()
        return
    pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=init_worker)
    try:
        yield pool
    except BaseException:
        procs = list((pool._processes or {}).values())  # no public way before Python 3.14
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            p.terminate()
        raise
    pool.shutdown(wait=True)


def run_jobs(
    ex: Executor,
    fn: Callable[[Any], Any],
    jobs: list,
    on_done: Callable[[Any], None] | None = None,
) -> list:
    """``[fn(j) for j in jobs]`` on ``ex``, in job order; ``on_done(result)`` as each finishes
    (in the order they finish). A failed job stops the ones not yet started, and the first
    failed job's exception (in job order) is raised; a pool whose worker process died (as the
    OOM killer does) raises :class:`~uwfuse.errors.WorkerDiedError` naming how it ended."""
    futures: list[Future] = []
    try:
        for j in jobs:
            futures.append(ex.submit(fn, j))
            if futures[-1].done() and futures[-1].exception() is not None:
                break  # an executor that runs jobs as they are submitted: stop at the first error
    except BrokenProcessPool as e:
        raise WorkerDiedError(_death(ex)) from e
    procs = list((getattr(ex, "_processes", None) or {}).values())  # to name a death
    try:
        return _collect(futures, on_done)
    except BrokenProcessPool as e:
        raise WorkerDiedError(_death(ex, procs)) from e


def _death(ex: Executor, procs: list | None = None) -> str:
    """What ended a dead pool worker: its signal (or exit code) where the platform says."""
    procs = procs or list((getattr(ex, "_processes", None) or {}).values())
    codes = []
    for p in procs:
        code = _exitcode(p)
        if code is not None and code != 0:
            codes.append(code)
    # the pool terminates the survivors (SIGTERM) once one has died: name another first
    codes.sort(key=lambda c: c == -signal.SIGTERM)
    if not codes:
        how = "ended abruptly"
    elif codes[0] < 0:
        try:
            name = signal.Signals(-codes[0]).name
        except ValueError:
            name = f"signal {-codes[0]}"
        how = f"was killed by {name}" + (" (out of memory?)" if name == "SIGKILL" else "")
    else:
        how = f"exited with code {codes[0]}"
    return (
        f"a worker process {how}; the run stopped and its finished tasks are kept: "
        "run again with --resume"
    )


def _exitcode(p: Any, timeout_s: float = 2.0) -> int | None:
    """A pool process's exit code, waiting up to ``timeout_s`` for it. The pool's own thread
    may reap the process first, leaving ``exitcode`` unset for a moment in this thread."""
    deadline = time.monotonic() + timeout_s
    while True:
        with contextlib.suppress(Exception):
            p.join(timeout=0.1)
        if p.exitcode is not None or time.monotonic() > deadline:
            return p.exitcode
        time.sleep(0.01)


def _collect(futures: list[Future], on_done: Callable[[Any], None] | None) -> list:
    """The futures' results in order, ``on_done`` as each finishes (see :func:`run_jobs`)."""
    failed = False
    for f in as_completed(futures):
        if f.cancelled():
            continue
        if f.exception() is not None:
            if not failed:
                for g in futures:
                    g.cancel()
            failed = True
        elif on_done is not None:
            on_done(f.result())
    if failed:
        errs = [f.exception() for f in futures if not f.cancelled() and f.exception()]
        raise next((e for e in errs if isinstance(e, BrokenProcessPool)), errs[0])
    return [f.result() for f in futures]


@contextlib.contextmanager
def progress_bar(total: int, enabled: bool) -> Iterator[Callable[[int], None]]:
    """``advance(n)``: a click progress bar on stderr of ``total`` frames (nothing when not
    ``enabled``)."""
    if not enabled:
        yield lambda n: None
        return
    with click.progressbar(
        length=max(total, 1), label="estimate: frames", file=sys.stderr, show_pos=True
    ) as bar:
        yield bar.update


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt in the main thread (exit 130, outputs untouched)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    prev = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, prev)
