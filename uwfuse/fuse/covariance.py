"""Marginal covariance of every node, robust at any mission length.

GTSAM's default ``Marginals`` (Cholesky) and iSAM2 throw "indeterminate linear system" near
9–10k chained nodes with the paper's variances in rad² — the paper's own remark that marginals
could not be extracted when the variances moved by one order of magnitude (Sec. V). Eliminating
the linearized graph by QR (``EliminateQR``) into a Bayes tree and asking it for each node's
marginal does not fail: it works on the square-root information (condition number the square
root of Cholesky's).

GTSAM's Bayes-tree algorithms recurse once per tree level, and a chain's tree is as deep as it
is long: the default 8 MiB thread stack overflows (segfault) near 100k nodes. Everything that
eliminates runs through :func:`run_with_stack` on a thread with a large stack.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TypeVar

import numpy as np

T = TypeVar("T")

_stack_lock = threading.Lock()


def run_with_stack(fn: Callable[[], T], stack_mib: int) -> T:
    """Run ``fn()`` on a new thread whose stack is ``stack_mib`` MiB; return its result or
    re-raise its exception. The main thread stays responsive to Ctrl-C."""
    box: dict[str, object] = {}

    def target() -> None:
        try:
            box["result"] = fn()
        except BaseException as e:  # re-raised in the caller's thread
            box["error"] = e

    with _stack_lock:
        old = threading.stack_size()
        threading.stack_size(int(stack_mib) * 1024 * 1024)
        try:
            th = threading.Thread(target=target, name="uwfuse-gtsam", daemon=True)
            th.start()
        finally:
            threading.stack_size(old)
    while th.is_alive():
        th.join(0.2)
    if "error" in box:
        raise box["error"]  # type: ignore[misc]
    return box["result"]  # type: ignore[return-value]


def marginal_covariances(graph, values, ordering, keys: list[int]) -> np.ndarray:
    """(N, 6, 6) marginal covariance of each key, GTSAM tangent order [rx, ry, rz, tx, ty, tz]
    in the node's own (body) frame, by QR elimination of the graph linearized at ``values``.

    Call on a large-stack thread (:func:`run_with_stack`).
    """
    import gtsam

    lin = graph.linearize(values)
    bayes_tree = lin.eliminateMultifrontal(ordering, gtsam.EliminateQR)
    out = np.empty((len(keys), 6, 6))
    marginal = bayes_tree.marginalCovariance
    # root first: each clique's separator marginal is then cached when its children ask
    for i in range(len(keys) - 1, -1, -1):
        out[i] = marginal(keys[i])
    del bayes_tree  # destroyed here, on the large stack (its destructor recurses too)
    return out
