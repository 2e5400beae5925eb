"""Where a campaign's jobs run: local processes (:func:`uwfuse.estimate.pool.executor`), a
running Dask scheduler (``--scheduler ADDRESS``) or a process-based Dask ``LocalCluster``
(``--cluster local:N``). Each backend is a :class:`concurrent.futures.Executor` (for Dask, the
client's :meth:`~distributed.Client.get_executor`), so the estimate windows, the fusions and
the reports go through the same :func:`~uwfuse.estimate.pool.run_jobs`.

Dask's workers read the inputs and write the run folders by path (shared storage); they
return plain arrays and tables. Their OpenCV threads are set to 1 by :class:`OpenCVThreads`
(Dask's nanny limits only OMP/MKL/OpenBLAS), one task at a time per worker. ``distributed``
is an optional dependency (``pip install 'uwfuse[cluster]'``), imported only here.
"""

from __future__ import annotations

import contextlib
import logging
import os
import resource
from collections.abc import Iterator
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any

from uwfuse.errors import InputError

try:  # the plugin's base class, when Dask is installed (pickled by reference to workers)
    from distributed.diagnostics.plugin import WorkerPlugin
except ImportError:  # pragma: no cover - the local backend needs none of this
    WorkerPlugin = object  # type: ignore[misc,assignment]


#: Dask settings for the workers of ``--cluster local:N``. Dask's nanny starts its workers
#: with ``MALLOC_TRIM_THRESHOLD_=65536``, which turns off glibc's adaptive mmap threshold: each
#: large temporary array is then mapped and unmapped afresh, and a sonar window takes twice
#: as long (7.6 s against 4.0 s, a camera window 6.2 against 5.0). None unsets it (glibc's
#: default); the worker's statistical profiler (about 9 % of a window) is off.
LOCAL_WORKER_CONFIG = {
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    "distributed.worker.profile.enabled": False,
}


#: dives a campaign runs at once per worker thread: a dive's own stages between its jobs
#: (planning, writing the estimates, evaluation, export) leave its workers idle, which a
#: second dive's jobs fill (4 × 20 s dives on LocalCluster(2): 63.7 s one dive a thread,
#: 54.7 s two)
DIVES_PER_THREAD = 2


class OpenCVThreads(WorkerPlugin):
    """A Dask worker plugin: OpenCV's own threads at 1 in every worker, restarted ones
    included (:func:`uwfuse.estimate.pool.limit_threads`)."""

    name = "uwfuse-opencv-threads"

    def setup(self, worker: Any) -> None:
        from uwfuse.estimate.pool import limit_threads

        limit_threads()


@dataclass(frozen=True)
class Backend:
    """An executor and how many dives a campaign runs on it at once (``slots``); ``client`` is
    the Dask client, or None for local processes."""

    executor: Executor
    slots: int
    client: Any = None


def parse_cluster(spec: str) -> int:
    """``local:N`` → N (≥ 1) workers."""
    kind, _, n = spec.partition(":")
    if kind != "local" or not n.isdigit() or int(n) < 1:
        raise InputError(f"--cluster {spec!r}: expected local:N with N ≥ 1")
    return int(n)


def require_distributed() -> None:
    """Raise an :class:`InputError` saying how to install Dask when it is missing."""
    try:
        import distributed  # noqa: F401
    except ImportError as e:
        raise InputError("--scheduler/--cluster need Dask: pip install 'uwfuse[cluster]'") from e


def dask_backend(client: Any) -> Backend:
    """A :class:`Backend` on a connected ``distributed.Client``: :class:`OpenCVThreads`
    registered, jobs submitted impure (each one runs), slots = :data:`DIVES_PER_THREAD` × the
    workers' threads."""
    client.register_plugin(OpenCVThreads())
    threads = sum(w["nthreads"] for w in client.scheduler_info()["workers"].values())
    return Backend(client.get_executor(pure=False), DIVES_PER_THREAD * max(threads, 1), client)


@contextlib.contextmanager
def open_backend(
    workers: int = 1,
    scheduler: str | None = None,
    cluster: str | None = None,
    worker_memory: str | None = None,
) -> Iterator[Backend]:
    """The backend the options name: ``scheduler`` (an address, e.g. ``tcp://host:8786``),
    else ``cluster`` (``local:N``: N worker processes of one thread on this machine, each
    limited to ``worker_memory``, e.g. ``"2GiB"``; None = Dask's share of RAM), else
    ``workers`` local processes. Dask's clients and clusters are closed on exit."""
    if scheduler is not None and cluster is not None:
        raise InputError("give --scheduler or --cluster, not both")
    if scheduler is None and cluster is None:
        from uwfuse.estimate.pool import executor

        with executor(workers) as ex:  # one process alone runs one dive at a time
            yield Backend(ex, DIVES_PER_THREAD * workers if workers > 1 else 1)
        return
    require_distributed()
    import dask
    from distributed import Client, LocalCluster

    with contextlib.ExitStack() as stack:
        if cluster is not None:
            stack.enter_context(dask.config.set(LOCAL_WORKER_CONFIG))
            # the nanny leaves its pre-spawn variables in this process's environment (a
            # Dask cluster started here before would hand the threshold on to ours)
            stack.enter_context(_unset_env("MALLOC_TRIM_THRESHOLD_"))
            lc = LocalCluster(
                n_workers=parse_cluster(cluster), threads_per_worker=1, processes=True,
                memory_limit=worker_memory or "auto", host="127.0.0.1", dashboard_address=":0",
                silence_logs=logging.ERROR,
            )  # fmt: skip
            stack.enter_context(lc)
            client = stack.enter_context(Client(lc))
        else:
            client = stack.enter_context(Client(scheduler))
        yield dask_backend(client)


@contextlib.contextmanager
def _unset_env(name: str) -> Iterator[None]:
    """``name`` absent from ``os.environ`` inside the block, restored after."""
    old = os.environ.pop(name, None)
    try:
        yield
    finally:
        if old is not None:
            os.environ[name] = old


def peak_rss_bytes() -> int:
    """This process's peak resident set size (bytes): Linux ``VmHWM`` (reset by a fork, unlike
    ``ru_maxrss``, which a forked worker inherits from its parent), else ``ru_maxrss``."""
    try:
        for line in open("/proc/self/status", encoding="ascii"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024  # kB
    except OSError:
        pass
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024


def _rss_bytes() -> int:
    """This process's resident set size now (bytes)."""
    import psutil

    return int(psutil.Process().memory_info().rss)


def worker_memory(client: Any) -> dict[str, dict[str, int]]:
    """Each Dask worker's ``{"rss": now, "peak_rss": peak}`` (bytes), by worker address."""
    peak = client.run(peak_rss_bytes)
    now = client.run(_rss_bytes)
    return {a: {"rss": now[a], "peak_rss": peak[a]} for a in peak}
