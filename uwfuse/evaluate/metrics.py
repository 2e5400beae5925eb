"""Trajectory error metrics: ATE (absolute), RPE (relative) and drift.

Definitions follow evo (Grupp, https://github.com/MichaelGrupp/evo) and the TUM RGB-D
benchmark (Sturm et al. 2012) so that the numbers can be checked against ``evo_ape`` /
``evo_rpe`` (tests/test_evaluate_evo.py does):

- **ATE** (evo "APE"), translation part: ``e_i = ‖p_est,i − p_gt,i‖`` (m) after an optional
  SE(3) Umeyama alignment of the estimate onto the ground truth (least squares over the
  positions, no scale unless ``with_scale``); rotation part: the angle of ``R_gt,iᵀ R_est,i``
  (deg). Without alignment the start pose is taken as known (our fusion puts a prior on it).
- **RPE**: for pose pairs (i, j) ``E = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j)`` with Q ground truth and P the
  estimate; translation ``‖t(E)‖`` (m), rotation angle of ``R(E)`` (deg). Pairs are consecutive
  and non-overlapping, each spanning at least ``delta`` metres of path (or seconds), exactly as
  evo's ``filter_pairs_by_path`` with ``all_pairs=False``. evo takes the path length from the
  estimate by default; ``pairs_from="reference"`` (our default for reports) takes it from the
  ground truth so that fused and single-sensor runs are scored on the same pairs.
- **Drift**: final position error over the ground-truth path length, in % (unaligned), and the
  RPE-based per-distance drift: mean over pairs of ``‖t(E)‖ / path length of the pair`` in %.

Statistics of an error vector are evo's: rmse, mean, median, std (population), min, max, sse.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uwfuse.errors import InputError
from uwfuse.evaluate.associate import poses_se3
from uwfuse.geometry import TRANS, matrix_to_rpy_batch, rotation_angles
from uwfuse.io.trajectory import Trajectory


def statistics(err: np.ndarray) -> dict[str, float]:
    """evo's statistics of an error vector: rmse, mean, median, std, min, max, sse, n."""
    e = np.asarray(err, dtype=float)
    if e.size == 0:
        return {k: float("nan") for k in ("rmse", "mean", "median", "std", "min", "max", "sse")} | {
            "n": 0
        }
    return {
        "rmse": float(np.sqrt(np.mean(e**2))),
        "mean": float(np.mean(e)),
        "median": float(np.median(e)),
        "std": float(np.std(e)),
        "min": float(np.min(e)),
        "max": float(np.max(e)),
        "sse": float(np.sum(e**2)),
        "n": int(e.size),
    }


@dataclass(frozen=True)
class Alignment:
    """A similarity ``p ↦ s R p + t`` taking the estimate onto the reference (world NED)."""

    R: np.ndarray
    t: np.ndarray
    s: float = 1.0


def umeyama(x: np.ndarray, y: np.ndarray, with_scale: bool = False) -> Alignment:
    """Least-squares similarity (Umeyama 1991, Eqs. 34–43) with ``y ≈ s R x + t``.

    ``x``, ``y``: (N, 3) corresponding points (m). ``with_scale=False`` gives SE(3) (s = 1).
    Raises :class:`InputError` for degenerate (collinear or too few) point sets.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape or x.ndim != 2 or x.shape[1] != 3:
        raise InputError(f"umeyama: point sets of shapes {x.shape} and {y.shape}")
    n = len(x)
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    var_x = np.sum(xc**2) / n
    cov = yc.T @ xc / n
    U, d, Vt = np.linalg.svd(cov)
    if np.count_nonzero(d > np.finfo(float).eps) < 2:
        raise InputError(f"umeyama: degenerate point set ({n} points), alignment impossible")
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    s = float(np.trace(np.diag(d) @ S) / var_x) if with_scale else 1.0
    t = my - s * R @ mx
    return Alignment(R, t, s)


def apply_alignment(traj: Trajectory, a: Alignment) -> Trajectory:
    """The trajectory moved by ``a`` (positions and orientations; world frame change only).

    The covariances in GTSAM's body-frame (right-perturbation) tangent space do not change
    under a change of world frame, so ``cov6`` is kept as is (a scale ``s`` would scale the
    translation block by s²; it is applied too).
    """
    p = a.s * traj.positions_xyz @ a.R.T + a.t
    R = a.R @ traj.rotations
    cov = traj.cov6
    if cov is not None and a.s != 1.0:
        cov = cov.copy()
        cov[:, TRANS, :] *= a.s
        cov[:, :, TRANS] *= a.s
    return Trajectory(traj.t, p, matrix_to_rpy_batch(R), cov, traj.t_ns)


def align(
    est: Trajectory, ref: Trajectory, with_scale: bool = False
) -> tuple[Trajectory, Alignment]:
    """Umeyama-align associated ``est`` onto ``ref`` (same length). Returns (aligned, alignment)."""
    _check_pair(est, ref)
    a = umeyama(est.positions_xyz, ref.positions_xyz, with_scale)
    return apply_alignment(est, a), a


def _check_pair(est: Trajectory, ref: Trajectory) -> None:
    if len(est) != len(ref):
        raise InputError(
            f"estimate and reference have {len(est)} and {len(ref)} poses: associate them first"
        )
    if len(est) == 0:
        raise InputError("no poses to compare")


def ate_errors(est: Trajectory, ref: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """Per-node absolute errors of associated trajectories: (translation m, rotation deg)."""
    _check_pair(est, ref)
    e_t = np.linalg.norm(est.positions_xyz - ref.positions_xyz, axis=1)
    dR = np.swapaxes(ref.rotations, 1, 2) @ est.rotations
    return e_t, np.degrees(rotation_angles(dR))


def ate(est: Trajectory, ref: Trajectory, align_se3: bool = True, with_scale: bool = False) -> dict:
    """Absolute trajectory error of associated trajectories.

    Returns ``{"translation_m": stats, "rotation_deg": stats, "aligned": bool}`` and, if
    aligned, the alignment (rotation angle deg, translation m, scale).
    """
    out: dict = {"aligned": bool(align_se3)}
    if align_se3:
        est, a = align(est, ref, with_scale)
        out["alignment"] = {
            "rotation_deg": float(np.degrees(rotation_angles(a.R[None])[0])),
            "translation_m": [float(v) for v in a.t],
            "scale": a.s,
        }
    e_t, e_r = ate_errors(est, ref)
    out["translation_m"] = statistics(e_t)
    out["rotation_deg"] = statistics(e_r)
    return out


def path_lengths(positions: np.ndarray) -> np.ndarray:
    """Accumulated path length (m) at every node, starting at 0."""
    p = np.asarray(positions, dtype=float)
    if len(p) == 0:
        return np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


def pairs_by_accumulation(steps: np.ndarray, delta: float) -> np.ndarray:
    """Consecutive, non-overlapping index pairs (i, j): a new pair ends at the first node where
    the accumulated ``steps`` (per-node increments, len N−1) since the last end reach ``delta``.

    With path increments this is evo's ``filter_pairs_by_path(all_pairs=False)``.
    Returns (M, 2) int.
    """
    ids = [0]
    acc = 0.0
    for k, s in enumerate(steps, start=1):
        acc += float(s)
        if acc >= delta:
            ids.append(k)
            acc = 0.0
    ids_a = np.asarray(ids, dtype=np.int64)
    return np.stack([ids_a[:-1], ids_a[1:]], axis=1)


def rpe_errors(
    est: Trajectory, ref: Trajectory, pairs: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Relative pose errors on index pairs: (translation m, rotation deg) per pair."""
    _check_pair(est, ref)
    P = poses_se3(est)
    Q = poses_se3(ref)
    i, j = pairs[:, 0], pairs[:, 1]
    P_rel = _rel(P[i], P[j])
    Q_rel = _rel(Q[i], Q[j])
    E = _rel(Q_rel, P_rel)
    return np.linalg.norm(E[:, :3, 3], axis=1), np.degrees(rotation_angles(E[:, :3, :3]))


def _rel(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Batched ``A⁻¹ B`` for (M, 4, 4) rigid transforms."""
    Rt = np.swapaxes(A[:, :3, :3], 1, 2)
    out = np.zeros_like(B)
    out[:, :3, :3] = Rt @ B[:, :3, :3]
    out[:, :3, 3] = np.einsum("nij,nj->ni", Rt, B[:, :3, 3] - A[:, :3, 3])
    out[:, 3, 3] = 1.0
    return out


def rpe(
    est: Trajectory,
    ref: Trajectory,
    delta: float,
    unit: str = "m",
    pairs_from: str = "reference",
) -> dict:
    """Relative pose error of associated trajectories over ``delta`` metres (``unit="m"``,
    path length) or seconds (``unit="s"``), consecutive pairs, no alignment (RPE is invariant
    to a rigid change of world frame).

    ``pairs_from``: ``"reference"`` (ground-truth path) or ``"estimate"`` (evo's default).
    Returns translation/rotation statistics, the per-distance drift in % (translation error
    over the reference path length of each pair, averaged), and the number of pairs (0 if the
    trajectory is shorter than ``delta``: statistics are NaN then).
    """
    _check_pair(est, ref)
    src = ref if pairs_from == "reference" else est
    if pairs_from not in ("reference", "estimate"):
        raise ValueError(f"pairs_from must be 'reference' or 'estimate', not {pairs_from!r}")
    if unit == "m":
        steps = np.linalg.norm(np.diff(src.positions_xyz, axis=0), axis=1)
    elif unit == "s":
        steps = np.diff(src.t)
    else:
        raise ValueError(f"unit must be 'm' or 's', not {unit!r}")
    pairs = pairs_by_accumulation(steps, delta)
    out: dict = {"delta": float(delta), "unit": unit, "pairs_from": pairs_from}
    if len(pairs) == 0:
        out |= {
            "translation_m": statistics(np.empty(0)),
            "rotation_deg": statistics(np.empty(0)),
            "drift_pct": float("nan"),
            "n_pairs": 0,
        }
        return out
    e_t, e_r = rpe_errors(est, ref, pairs)
    s = path_lengths(ref.positions_xyz)
    seg = s[pairs[:, 1]] - s[pairs[:, 0]]
    ok = seg > 1e-9
    out["translation_m"] = statistics(e_t)
    out["rotation_deg"] = statistics(e_r)
    out["drift_pct"] = float(np.mean(e_t[ok] / seg[ok]) * 100.0) if ok.any() else float("nan")
    out["n_pairs"] = int(len(pairs))
    return out


def drift(est: Trajectory, ref: Trajectory) -> dict:
    """Final position error (m, unaligned) and as % of the ground-truth path length."""
    _check_pair(est, ref)
    L = float(path_lengths(ref.positions_xyz)[-1])
    e = float(np.linalg.norm(est.positions_xyz[-1] - ref.positions_xyz[-1]))
    return {
        "final_error_m": e,
        "path_length_m": L,
        "final_pct": e / L * 100.0 if L > 1e-9 else float("nan"),
    }
