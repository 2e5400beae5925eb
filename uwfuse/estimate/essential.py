"""Two-view relative pose of a calibrated camera from normalised matches (paper Sec. IV,
Eq. 4, ref [13]): Sampson distances, their robust Gauss–Newton refinement over (R, t), the
cheirality sign, the planar twin of a homography, and the choice among candidate solutions by
continuity of the motion direction.

Signs: ``(R, t)`` is OpenCV's "points move" pair (``X1 = R X0 + t``, camera 0 → 1),
``E = [t]× R``; matches ``na``, ``nb`` (N, 2) are undistorted normalised coordinates at t0 / t1
and distances are in those units unless named ``_px``.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from uwfuse.geometry import rotation_angles

#: shorthand in the signatures below (matches (N, 2), masks (N,), rotations 3×3, vectors (3,))
Arr = np.ndarray


def camera_to_body(
    R: np.ndarray, t: np.ndarray, T_body_sensor: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV ``recoverPose`` (R, t) ("points move", camera 0 → 1) → body-frame
    (unit direction u (3,), rotation R_b (3, 3)) of the pose of t1 seen from t0."""
    R_bc = T_body_sensor[:3, :3]
    R_c = R.T
    t_c = -R.T @ np.asarray(t, dtype=float).reshape(3)
    R_b = R_bc @ R_c @ R_bc.T
    u = R_bc @ t_c
    n = np.linalg.norm(u)
    return (u / n if n > 0 else u), R_b


def _rodrigues(w: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(w, dtype=np.float64).reshape(3, 1))[0]


#: rotation matrices of the numeric Jacobian's steps (h = 1e-6 rad about x, y, z)
_H = 1e-6
_DROT = tuple(_rodrigues(np.eye(3)[k] * _H) for k in range(3))
_DROT3 = np.array(_DROT)


def _norm3(v: np.ndarray) -> float:
    """``np.linalg.norm`` of a 3-vector (the same ``sqrt(v·v)``) without its overhead."""
    return math.sqrt(v.dot(v))


def _homogeneous(n: np.ndarray) -> np.ndarray:
    """(N, 2) normalised points → (N, 3) ``[x, y, 1]``."""
    x = np.empty((len(n), 3))
    x[:, :2] = n
    x[:, 2] = 1.0
    return x


def _sampson_h(x0: np.ndarray, x1: np.ndarray, E: np.ndarray) -> np.ndarray:
    """Signed Sampson distances of homogeneous matches ``x0``, ``x1`` (N, 3) under ``E``."""
    Ex0 = x0 @ E.T
    Etx1 = x1 @ E
    num = (x1 * Ex0).sum(axis=1)
    den = np.sqrt(Ex0[:, 0] ** 2 + Ex0[:, 1] ** 2 + Etx1[:, 0] ** 2 + Etx1[:, 1] ** 2) + 1e-15
    return num / den


def _sampson_stack(x0t: np.ndarray, x1t: np.ndarray, Es: np.ndarray) -> np.ndarray:
    """:func:`_sampson_h` under each of ``Es`` (M, 3, 3) in one go: (M, N), for matches given
    transposed, ``x0t``, ``x1t`` (3, N) homogeneous. The products of all M matrices are one
    (3M, 3) × (3, N) multiplication each way, row ``k·M + j`` the component k of ``E_j x0``
    (``E_jᵀ x1``): rows, not columns, so every later operation runs on contiguous memory
    (equal to ``_sampson_h`` to rounding)."""
    m = len(Es)
    Ex0 = Es.transpose(1, 0, 2).reshape(3 * m, 3) @ x0t  # (3M, N): rows (E_j x0)_k
    Etx1 = Es.transpose(2, 0, 1).reshape(3 * m, 3) @ x1t  # rows (E_jᵀ x1)_k
    a0, a1 = Ex0[:m], Ex0[m : 2 * m]
    num = a0 * x1t[0]
    num += a1 * x1t[1]
    num += Ex0[2 * m :]  # x1's third component is 1
    b0, b1 = Etx1[:m], Etx1[m : 2 * m]
    den = a0 * a0
    den += a1 * a1
    den += b0 * b0
    den += b1 * b1
    np.sqrt(den, out=den)
    den += 1e-15
    num /= den
    return num


def sampson(na: np.ndarray, nb: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Signed Sampson distances (normalised units) of matches under ``E = [t]× R``."""
    return _sampson_h(_homogeneous(na), _homogeneous(nb), _skew(t) @ R)


def sampson_px(na: Arr, nb: Arr, R: Arr, t: Arr, f: float) -> np.ndarray:
    """Absolute Sampson distances in pixels (focal length ``f``)."""
    return np.abs(sampson(na, nb, R, t)) * f


#: Gauss–Newton stops when no parameter moves more than this (rad, or unit-direction
#: components). It converges ~100× a step, so what is left is ~1e-6 rad (the numeric Jacobian,
#: step 1e-6, leaves ~1e-9 steps: a tolerance below that only spent the iteration cap)
_GN_TOL = 1e-4


def _skew_rows(t) -> list[list[float]]:
    """``[t]×`` as nested lists (a numpy array from them is :func:`_skew`)."""
    return [[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]]


def _skew(t: np.ndarray) -> np.ndarray:
    return np.array(_skew_rows(t))


def _unit(x: float, y: float, z: float) -> tuple[float, float, float]:
    n = math.sqrt(x * x + y * y + z * z)
    return x / n, y / n, z / n


def refine_sampson(
    na: Arr, nb: Arr, R: Arr, t: Arr, iterations: int, scale: float, fix_t: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Newton (IRLS, Huber at ``scale``) on the Sampson distances over (R, t): 3 rotation
    + 2 direction parameters (``fix_t``: the rotation alone, t held), numeric Jacobian.
    Returns the refined (R, unit t)."""
    t = t / _norm3(t)
    k = 3 if fix_t else 5
    x0t, x1t = _homogeneous(na).T.copy(), _homogeneous(nb).T.copy()
    reg = 1e-12 * np.eye(k)
    Es = np.empty((k + 1, 3, 3))  # E at (R, t) and at its k numeric-Jacobian steps
    for _ in range(iterations):
        # tangent basis of the unit sphere at t (3-vectors in plain floats: cheaper than numpy)
        tx, ty, tz = float(t[0]), float(t[1]), float(t[2])
        ax, ay, az = (1.0, 0.0, 0.0) if abs(tx) < 0.9 else (0.0, 1.0, 0.0)
        b1 = _unit(ty * az - tz * ay, tz * ax - tx * az, tx * ay - ty * ax)
        b2 = (ty * b1[2] - tz * b1[1], tz * b1[0] - tx * b1[2], tx * b1[1] - ty * b1[0])
        St = _skew((tx, ty, tz))
        Es[0] = St @ R
        Es[1:4] = St @ (_DROT3 @ R)
        if not fix_t:
            h = _H
            S1 = _skew_rows(_unit(tx + h * b1[0], ty + h * b1[1], tz + h * b1[2]))
            S2 = _skew_rows(_unit(tx + h * b2[0], ty + h * b2[1], tz + h * b2[2]))
            Es[4:] = np.array([S1, S2]) @ R
        r = _sampson_stack(x0t, x1t, Es)
        r0 = r[0]
        Jt = r[1:]  # (k, N): the Jacobian, transposed
        Jt -= r0
        Jt /= _H
        ar = np.abs(r0)
        w = np.minimum(scale / np.maximum(ar, 1e-15), 1.0)  # Huber: 1 inside, scale/|r| out
        JtW = Jt * w
        dx = np.linalg.solve(JtW @ Jt.T + reg, -(JtW @ r0))
        R = _rodrigues(dx[:3]) @ R
        if not fix_t:
            t = t + dx[3] * np.array(b1) + dx[4] * np.array(b2)
            t /= _norm3(t)
        if np.abs(dx).max() < _GN_TOL:
            break
    return R, t


def robust_cost(na: Arr, nb: Arr, R: Arr, t: Arr, scale: float) -> float:
    """Mean of the squared Sampson distances in units of ``scale``, each capped at 1."""
    s = sampson(na, nb, R, t) / scale
    return float(np.mean(np.minimum(s * s, 1.0)))


def pick_continuing(fits: list, prior: np.ndarray, ratio: float) -> Any:
    """``fits`` = [(cost, camera-motion direction, payload)]: among those costing at most
    ``ratio`` × the best, the payload of the one whose direction is nearest ``prior``
    (sign-free)."""
    cmin = min(f[0] for f in fits)
    ok = [f for f in fits if f[0] <= ratio * cmin]
    return max(ok, key=lambda f: abs(float(f[1] @ prior)))[2]


def cheirality_sign(na: Arr, nb: Arr, R: Arr, t: Arr) -> float:
    """+1 when most matches triangulate in front of camera 0 with (R, t), −1 for (R, −t)."""
    if len(na) == 0:
        return 1.0
    x0 = _homogeneous(na)
    x1 = _homogeneous(nb)
    y = x0 @ R.T
    # a = x1 × R x0, c = x1 × t; depth ∝ −a·c (depth of the point in camera 0: λ0 a = −c)
    a0 = x1[:, 1] * y[:, 2] - x1[:, 2] * y[:, 1]
    a1 = x1[:, 2] * y[:, 0] - x1[:, 0] * y[:, 2]
    a2 = x1[:, 0] * y[:, 1] - x1[:, 1] * y[:, 0]
    c0 = x1[:, 1] * t[2] - x1[:, 2] * t[1]
    c1 = x1[:, 2] * t[0] - x1[:, 0] * t[2]
    c2 = x1[:, 0] * t[1] - x1[:, 1] * t[0]
    depth = -(a0 * c0 + a1 * c1 + a2 * c2)
    return 1.0 if np.sum(np.sign(depth)) >= 0 else -1.0


def planar_twin(
    na: Arr, nb: Arr, R: Arr, t: Arr, inl: Arr, thr: float, planar_ratio: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]]:
    """Resolve the planar two-fold ambiguity of the pair's (R, t) with inlier mask ``inl``:
    returns (R, t, inliers, the homography's twin rotations).

    On a near-planar scene (a flat ice underside or seafloor) the 5-point RANSAC picks between
    two twin solutions that explain the flow equally well; the homography's decomposition
    gives both with their plane normals. Where the homography's inliers (``thr``, normalised
    units) are at least ``planar_ratio`` × the essential matrix's, keep the twin facing the
    camera (normal nearest the optical axis): the twin's normal lies along the translation.
    (Following the previous pair's normal instead locks onto the wrong twin for good once it
    is picked.)"""
    H, hm = cv2.findHomography(na, nb, cv2.RANSAC, thr, maxIters=500, confidence=0.995)
    if H is None or hm is None:
        return R, t, inl, []
    hm = hm.ravel() > 0
    if hm.sum() < planar_ratio * max(inl.sum(), 1):
        return R, t, inl, []
    _, Rs, ts, ns = cv2.decomposeHomographyMat(H, np.eye(3))
    twins = [Ri for Ri, ti in zip(Rs, ts, strict=True) if np.linalg.norm(ti) > 1e-12]
    best, score = None, -np.inf
    for Ri, ti, ni in zip(Rs, ts, ns, strict=True):
        nv = ni.ravel()
        if nv[2] < 0:  # the plane faces the camera: normal towards +z (points in front)
            continue
        sc = abs(float(nv[2]))
        if sc > score:
            best, score = (Ri, ti.ravel(), nv), sc
    if best is None or np.linalg.norm(best[1]) < 1e-12:
        return R, t, inl, twins
    return best[0], best[1] / np.linalg.norm(best[1]), inl | hm, twins


def follow_direction(
    na: Arr, nb: Arr, refined: tuple, rotations: list, thr: float, t_prior: Arr,
    iterations: int, cost_ratio: float,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Pick among the pair's candidate solutions by continuity of the motion direction:
    returns (R, t).

    The planar twins explain a short step's flow almost equally well (the wrong one's
    translation points along the plane normal), and a pair's homography is often too noisy
    to tell them apart by its normals. The vehicle's velocity direction changes little
    from one frame to the next, and the previous pair's direction ``t_prior`` (camera motion,
    frame t0) comes from a trailing baseline, which has no such ambiguity. So: the pair's own
    ``refined`` solution, and each distinct rotation among ``rotations`` seeded with the
    previous direction, are refined on the Sampson error (``iterations``, Huber at ``thr``);
    among those whose robust cost is within ``cost_ratio`` of the best, keep the one whose
    direction is nearest the previous one (sign-free: cheirality fixes the sign later)."""
    distinct: list = []
    for Ri in rotations:
        if not any(rotation_angles((Ri.T @ Rj)[None])[0] < 1e-4 for Rj in distinct):
            distinct.append(Ri)
    sols = [refined] + [
        refine_sampson(na, nb, Ri, -Ri @ t_prior, iterations, thr) for Ri in distinct
    ]
    fits = [(robust_cost(na, nb, Rr, tr, thr), -Rr.T @ tr, (Rr, tr)) for Rr, tr in sols]
    return pick_continuing(fits, t_prior, cost_ratio)
