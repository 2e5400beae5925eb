"""Marginal covariance of every node, robust at any mission length.

GTSAM's default ``Marginals`` (Cholesky) and iSAM2 throw "indeterminate linear system" near
9–20k chained nodes with the paper's variances in rad² — the paper's own remark that marginals
could not be extracted when the variances moved by one order of magnitude (Sec. V). Eliminating
the linearized graph by QR (``EliminateQR``) does not fail: it works on the square-root
information (condition number the square root of Cholesky's). From the QR factors we read
every node's marginal (:func:`marginal_covariances`).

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


def marginal_covariances(
    graph, values, ordering, keys: list[int], method: str = "chain"
) -> np.ndarray:
    """(N, 6, 6) marginal covariance of each key, GTSAM tangent order [rx, ry, rz, tx, ty, tz]
    in the node's own (body) frame, from the QR factorization of the graph linearized at
    ``values``. ``keys`` must be in ``ordering``'s order.

    ``method="chain"`` (default): sequential QR elimination (``eliminateSequential(ordering,
    EliminateQR)``) of a chain gives conditionals ``R_k x_k + S_k x_{k+1} = d_k`` (unit noise),
    and the marginals follow backwards from the last node:
    ``Σ_N = R_N⁻¹R_N⁻ᵀ``, ``Σ_k = R_k⁻¹R_k⁻ᵀ + (R_k⁻¹S_k) Σ_{k+1} (R_k⁻¹S_k)ᵀ`` — the same
    numbers as the Bayes tree's (tests pin them), about twice as fast. If the graph is not a
    chain in that order, it falls back to ``method="bayes_tree"``: multifrontal QR and
    ``GaussianBayesTree.marginalCovariance`` per node. Call on a large-stack thread
    (:func:`run_with_stack`).
    """
    import gtsam

    lin = graph.linearize(values)
    if method == "chain":
        out = _chain_marginals(lin.eliminateSequential(ordering, gtsam.EliminateQR), keys)
        if out is not None:
            return out
    elif method != "bayes_tree":
        raise ValueError(f"unknown marginals method {method!r}")
    bayes_tree = lin.eliminateMultifrontal(ordering, gtsam.EliminateQR)
    out = np.empty((len(keys), 6, 6))
    marginal = bayes_tree.marginalCovariance
    # root first: each clique's separator marginal is then cached when its children ask
    for i in range(len(keys) - 1, -1, -1):
        out[i] = marginal(keys[i])
    del bayes_tree  # destroyed here, on the large stack (its destructor recurses too)
    return out


def _chain_marginals(bayes_net, keys: list[int]) -> np.ndarray | None:
    """Backward covariance recursion over a chain's Gaussian Bayes net; None if the net is not
    the chain ``keys[0] → keys[1] → …`` (conditional k: frontal keys[k], parent keys[k+1])."""
    n = len(keys)
    if bayes_net.size() != n:
        return None
    R = np.empty((n, 6, 6))
    S = np.zeros((n, 6, 6))
    for k in range(n):
        c = bayes_net.at(k)
        ks = c.keys()
        expect = [keys[k], keys[k + 1]] if k < n - 1 else [keys[k]]
        if list(ks) != expect or c.rows() != 6:
            return None
        R[k] = c.R()
        if k < n - 1:
            S[k] = c.S()
    R_inv = np.linalg.inv(R)
    A = R_inv @ S
    Q = R_inv @ np.swapaxes(R_inv, 1, 2)
    out = np.empty((n, 6, 6))
    out[-1] = Q[-1]
    for k in range(n - 2, -1, -1):
        out[k] = Q[k] + A[k] @ out[k + 1] @ A[k].T
    return 0.5 * (out + np.swapaxes(out, 1, 2))
