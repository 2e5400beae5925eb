"""The camera's rotations checked against the AHRS: robust camera pairs whose summed tilt
disagrees with the vehicle's roll and pitch are set aside as weak.

The AHRS measures the gravity direction in the body, ``g_b = R_world_bodyᵀ · down``
(:meth:`~uwfuse.io.nav_inputs.AttitudeSamples.gravity_body`), which a chain of camera
rotations ``R_j … R_i`` (body at t0_j → body at t1_i, Eq. 4) predicts from its start:
``g_b(t1_i) = (R_j … R_i)ᵀ · g_b(t0_j)``, whatever the yaw. Over each window of
:data:`WINDOW_S` of contiguous camera pairs ending at pair i, the difference between that
prediction and the AHRS's ``g_b(t1_i)`` (≈ the tilt error, rad, 2-D) is compared with its
variance per axis: the AHRS's at both ends (2 · ``[fuse.attitude] sigma_deg``², the fast
part; its slow bias cancels over a second) plus the camera's own over the window (the pairs'
Table I rotation variances at their inliers, on the body's worse tilt axis, plus the rate
bias over the window's span, (b · T)², not the per-factor share the graph uses). Where
``|e|² / var`` exceeds :data:`CHI2_LIMIT`, every robust pair of the window is set aside
(:func:`~uwfuse.fuse.measurements.compute_measurements`): its roll and pitch get Table I's
largest rotation variance (Eq. 11 at 0 inliers), so the AHRS holds the tilt there, and its
direction's vertical across-track axis ``unobserved_var`` (a pitch error comes with a
vertical direction error, tens of degrees on such pairs), so the depth holds the vertical.
Its yaw and its horizontal direction stay as measured: the AHRS sees neither, and in a turn
the sonar's are worse than the camera's.

A camera that reads each of 200 pairs 0.35° off (a front end locked on the wrong motion
while the vehicle pitches and turns) is 12σ off per pair under the calibrated table and
indistinguishable from a turn without a reference; against the AHRS it is 10° off in a
second. Runs without ``attitude`` in the graph (camera-only) are not checked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uwfuse.fuse.config import FuseConfig
from uwfuse.fuse.nav_factors import gravity_at
from uwfuse.fuse.noise import camera_rot_var
from uwfuse.io.estimates import CameraEstimates
from uwfuse.io.nav_inputs import AttitudeSamples

#: span of camera pairs whose summed rotation is checked against the AHRS, s
WINDOW_S = 1.0
#: the check's limit on |e|² / var: χ²₂ at 1 − 1e-5 (a good 20 s dive at 30 Hz has ~600
#: windows, a season ~10⁶: a few false alarms a season, each costing a second of camera)
CHI2_LIMIT = 23.0


@dataclass(frozen=True)
class AttitudeCheck:
    """Per camera pair (in the estimates' row order): ``chi2`` (N,) the largest |e|²/var of
    the windows ending at it (NaN where the AHRS does not bracket the window or the pair has
    no motion) and ``set_aside`` (N,) bool: robust pairs inside a window over the limit."""

    chi2: np.ndarray
    set_aside: np.ndarray


def _gravity_at(att: AttitudeSamples, t_s: np.ndarray, max_gap_s: float) -> np.ndarray:
    """(M, 3) the AHRS's gravity direction in the body at times ``t_s`` as the attitude
    factors read it (:func:`~uwfuse.fuse.nav_factors.gravity_at`); NaN rows where two
    samples do not bracket the time (a held end sample is no measurement of the change)."""
    idx, g, _ = gravity_at(att, t_s, max_gap_s)
    ta = att.t_ns * 1e-9
    inside = (t_s[idx] >= ta[0]) & (t_s[idx] <= ta[-1])
    out = np.full((len(t_s), 3), np.nan)
    out[idx[inside]] = g[inside]
    return out


def check_camera_attitude(
    camera: CameraEstimates, attitude: AttitudeSamples | None, cfg: FuseConfig
) -> AttitudeCheck:
    """The camera pairs' summed tilt against the AHRS's over :data:`WINDOW_S` windows
    (module doc)."""
    from uwfuse.geometry import rpy_to_matrix_batch

    n = len(camera)
    chi2 = np.full(n, np.nan)
    set_aside = np.zeros(n, dtype=bool)
    if n == 0 or attitude is None or len(attitude) < 2:
        return AttitudeCheck(chi2, set_aside)
    order = np.argsort(camera.t0_ns, kind="stable")
    t0, t1 = camera.t0[order], camera.t1[order]
    rpy = camera.drpy_rad[order]
    inl = np.asarray(camera.inliers)[order].astype(float)
    moves = np.isfinite(rpy).all(axis=1)
    # a chain breaks at a gap in the stream or a pair without motion
    link = np.concatenate([[False], (camera.t0_ns[order][1:] == camera.t1_ns[order][:-1])])
    link &= moves & np.concatenate([[False], moves[:-1]])
    chain = np.cumsum(~link)
    first = np.searchsorted(chain, chain)  # each pair's chain start (chains are contiguous)
    R = rpy_to_matrix_batch(np.where(moves[:, None], rpy, 0.0))
    P = np.empty((n + 1, 3, 3))
    P[0] = np.eye(3)
    for m in range(n):
        P[m + 1] = P[m] @ R[m]
    j = np.maximum(np.searchsorted(t0, t1 - WINDOW_S - 1e-9, side="left"), first)
    g0 = _gravity_at(attitude, t0[j], cfg.attitude.max_gap_s)
    g1 = _gravity_at(attitude, t1, cfg.attitude.max_gap_s)
    R_win = np.einsum("nji,njk->nik", P[j], P[1:])  # P_jᵀ · P_(i+1) = R_j … R_i
    pred = np.einsum("nji,nj->ni", R_win, g0)
    e2 = np.sum((pred - g1) ** 2, axis=1)
    nc = cfg.noise
    v_pair = np.cumsum(np.concatenate([[0.0], camera_rot_var(inl, nc)]))
    v_cam = v_pair[1:] - v_pair[j]
    b_tilt = np.radians(max(nc.camera_rot_bias_deg_per_s[:2]))
    v_cam = v_cam + (b_tilt * (t1 - t0[j])) ** 2
    var = 2.0 * np.radians(cfg.attitude.sigma_deg) ** 2 + v_cam
    stat = np.where(moves, e2 / var, np.nan)
    over = np.nonzero(stat > CHI2_LIMIT)[0]
    robust = moves & (inl >= nc.inlier_threshold)
    flag = np.zeros(n + 1, dtype=int)  # mark the windows [j, i] over the limit
    np.add.at(flag, j[over], 1)
    np.add.at(flag, over + 1, -1)
    out = (np.cumsum(flag)[:n] > 0) & robust
    chi2[order] = stat
    set_aside[order] = out
    return AttitudeCheck(chi2, set_aside)
