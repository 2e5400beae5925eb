"""Camera frame-to-frame motion (roll, pitch, yaw + unit translation): paper Sec. IV, Eq. 4,
refs [12], [13].

Each frame is flat-fielded (the lamp's light field divided out) and blurred a little (against
pixel noise, which makes LK read short). Corners (Shi–Tomasi) are tracked from frame to frame
with pyramidal LK and a forward–backward check; tracks are kept and corners re-detected only
when fewer than ``redetect_below`` survive (and at every ``reset_period_s`` boundary of stream
time, which makes the result independent of how ``--workers`` split the stream). Per pair, the
tracked points are undistorted to normalised coordinates, Nistér's 5-point algorithm runs in
RANSAC (``cv2.findEssentialMat``; by default OpenCV's USAC "accurate" variant: 5-point minimal
samples plus local optimisation, which on rendered pairs halves the rotation error of plain
RANSAC) and ``cv2.recoverPose`` picks the (R, t) with points in front of both cameras. (R, t)
is refined on the Sampson error; the direction written is a chord's over up to
``direction_baseline_frames`` frames, and the pair's rotation is refined once more with its
direction held at the chord's: the pair's own direction is noisy at video rates and its
rotation absorbs that noise (roll for sway). The chord is the one centred on the pair (the
trailing chord of a pair up to half a baseline later, ``direction_centred``), so a pair's
motion is final only that many frames later: :meth:`CameraTracker.step` hands out the pairs
that are, :meth:`CameraTracker.flush` the rest.

Signs: OpenCV's ``(R, t)`` maps points from camera-0 to camera-1 coordinates
(``X1 = R X0 + t``): "points move". The camera's motion, the pose of camera 1 in camera 0, is the
inverse: ``R_c = Rᵀ``, ``t_c = −Rᵀ t``. Through the mount ``T_body_sensor = (R_bc, t_bc)``:
``R_b = R_bc R_c R_bcᵀ`` and ``t_b = R_bc t_c + (I − R_b) t_bc``; only the direction of ``t_c``
is known, so the lever-arm term is left to the fusion (which has the scale: see
``fuse.measurements.lever_arm_swing``) and ``u = R_bc t_c / |t_c|``, the lens's direction in
body axes. Output: Z-Y-X roll/pitch/yaw of ``R_b`` and ``u``, body frame at t0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from uwfuse.estimate.config import CameraConfig
from uwfuse.estimate.sonar import track_lk_status
from uwfuse.geometry import matrix_to_rpy, rotation_angles
from uwfuse.io.frames import CameraFrame, CameraInfo

METHODS = {"usac_accurate": "USAC_ACCURATE", "ransac": "RANSAC", "magsac": "USAC_MAGSAC"}

#: the tracker drops the chords of pairs handed out once this many have gathered
TRIM_BLOCK = 256


@dataclass(frozen=True)
class CameraMotion:
    """One camera pair: ``u`` unit direction (3,), ``drpy`` (3,) rad, body frame at t0.
    ``inliers`` 0 = failed (NaN motion); ``tracks`` = matches offered to RANSAC."""

    t0_ns: int
    t1_ns: int
    u: tuple[float, float, float]
    drpy: tuple[float, float, float]
    inliers: int
    tracks: int = 0

    @staticmethod
    def failed(t0_ns: int, t1_ns: int, tracks: int = 0) -> CameraMotion:
        nan3 = (math.nan, math.nan, math.nan)
        return CameraMotion(t0_ns, t1_ns, nan3, nan3, 0, tracks)


@dataclass(frozen=True)
class _Pending:
    """A good pair waiting for the chord centred on it: its times, its rotation before the
    direction hold (points move), its Sampson inliers (normalised, t0 / t1), counts, and its
    own trailing chord's direction with the rotation held at it (camera frame at t0)."""

    t0_ns: int
    t1_ns: int
    R: np.ndarray
    na: np.ndarray
    nb: np.ndarray
    inliers: int
    tracks: int
    t_cam: np.ndarray
    R_held: np.ndarray


def to_gray8(img: np.ndarray) -> np.ndarray:
    """Camera image → uint8 gray. uint16 is shifted right by its used bit depth beyond 8
    (per frame, from the frame's maximum), floats are scaled from [0, 1]."""
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.dtype == np.uint8:
        return img
    if img.dtype == np.uint16:
        shift = max(0, int(img.max()).bit_length() - 8)
        return (img >> shift).astype(np.uint8)
    return np.clip(img.astype(np.float32) * 255.0, 0, 255).astype(np.uint8)


def flat_field(g: np.ndarray, sigma_px: float) -> np.ndarray:
    """Divide out the smooth illumination: ``g / GaussianBlur(g, σ)`` mapped to uint8 around
    128 (σ ≤ 0: ``width / 64``; None-like negative → off).

    Under a vehicle's own lamp the lighting (cone, inverse-square fall-off, vignetting) is
    fixed in the image while the texture moves through it; LK on the raw image is then biased
    by ∇(illumination)·flow, about 6–9 % of the flow towards the bright centre in the
    simulated dives, which the 5-point solver reads as rotation (0.4°/frame of pitch on
    320×240). Dividing by the local mean removes the multiplicative field."""
    if sigma_px < 0:
        return g
    s = sigma_px if sigma_px > 0 else g.shape[1] / 64.0
    f = g.astype(np.float32)
    f += 1.0
    r = np.divide(f, cv2.GaussianBlur(f, (0, 0), s), out=f)  # the same float32 arithmetic,
    r -= 1.0  # in place: 128 + (r − 1)·255
    r *= 255.0
    r += 128.0
    return np.clip(r, 0, 255, out=r).astype(np.uint8)


def presmooth_sigma(sigma_px: float, width: int) -> float | None:
    """σ (px) of the Gaussian blur of a tracking image ``width`` px wide, from
    ``presmooth_sigma_px`` (0 = width / 400, < 0 = off: None). Pixel noise makes LK read
    short of the flow (~1 % on the simulated 640×480 frames, 0.42 px per track); the blur
    takes that to ~0.1 %."""
    if sigma_px < 0:
        return None
    return sigma_px if sigma_px > 0 else width / 400.0


def camera_to_body(R: np.ndarray, t: np.ndarray, T_body_sensor: np.ndarray):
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


def sampson_px(na, nb, R, t, f: float) -> np.ndarray:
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


def refine_sampson(na, nb, R, t, iterations: int, scale: float, fix_t: bool = False):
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


def _robust_cost(na, nb, R, t, scale: float) -> float:
    """Mean of the squared Sampson distances in units of ``scale``, each capped at 1."""
    s = sampson(na, nb, R, t) / scale
    return float(np.mean(np.minimum(s * s, 1.0)))


def _continuing(fits: list, prior: np.ndarray, ratio: float):
    """``fits`` = [(cost, camera-motion direction, payload)]: among those costing at most
    ``ratio`` × the best, the payload of the one whose direction is nearest ``prior``
    (sign-free)."""
    cmin = min(f[0] for f in fits)
    ok = [f for f in fits if f[0] <= ratio * cmin]
    return max(ok, key=lambda f: abs(float(f[1] @ prior)))[2]


def cheirality_sign(na, nb, R, t) -> float:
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


class CameraTracker:
    """Feed frames in time order with :meth:`step`; each call after the first returns the
    motion of the pair (previous frame, this frame)."""

    def __init__(self, cfg: CameraConfig, info: CameraInfo):
        self.cfg = cfg
        self.info = info
        k = cfg.downscale
        K = np.asarray(info.K, dtype=float).copy()
        if k > 1:  # INTER_AREA downscale: pixel centres map as c' = (c + 0.5) / k - 0.5
            K[0, 0] /= k
            K[1, 1] /= k
            K[0, 2] = (K[0, 2] + 0.5) / k - 0.5
            K[1, 2] = (K[1, 2] + 0.5) / k - 0.5
        self.K = K
        self.D = np.asarray(info.D, dtype=float)
        self.f = float(0.5 * (K[0, 0] + K[1, 1]))
        self.period_ns = int(round(cfg.reset_period_s * 1e9))
        #: direction assumed with no previous pair (``cold_start_direction``), camera frame
        d = np.asarray(cfg.cold_start_direction, dtype=float)
        R_bc = np.asarray(info.T_body_sensor, dtype=float)[:3, :3]
        self._t_cold = R_bc.T @ (d / np.linalg.norm(d)) if np.linalg.norm(d) > 0 else None
        #: motions final and not yet handed out, in time order
        self._ready: list[CameraMotion] = []
        #: the current chain of good pairs from chain position ``_base`` on (entry p − _base
        #: for position p): (the first chain position its chord spans, the chord's direction,
        #: camera frame) and the pair (None once handed out). Positions handed out are dropped
        #: (in blocks of TRIM_BLOCK), so a long reset period keeps only the last few chords
        self._chords: list[tuple[int, np.ndarray]] = []
        self._waiting: list[_Pending | None] = []
        self._base = 0
        self._chain_done = 0  # chain positions below this are handed out
        self.reset()

    def reset(self) -> None:
        self.prev: np.ndarray | None = None
        self.prev_t: int | None = None
        L = max(1, self.cfg.direction_baseline_frames)
        #: track positions (N, L + 1, 2) at the last L + 1 frames (NaN: not tracked then);
        #: column −1 is the latest frame
        self.hist = np.full((0, L + 1, 2), np.nan)
        self.nhist = self.hist.copy()  # the same, undistorted to normalised coordinates
        self._bucket_prev: int | None = None
        self._break_chain()  # the pairs waiting are handed out by the next step() or flush()

    @property
    def pts(self) -> np.ndarray:
        return self.hist[:, -1].astype(np.float32)

    def _prepare(self, img: np.ndarray) -> np.ndarray:
        g = to_gray8(np.asarray(img))
        if self.cfg.downscale > 1:
            k = self.cfg.downscale
            g = cv2.resize(g, (g.shape[1] // k, g.shape[0] // k), interpolation=cv2.INTER_AREA)
        g = flat_field(g, self.cfg.flatfield_sigma_px)
        s = presmooth_sigma(self.cfg.presmooth_sigma_px, g.shape[1])
        return g if s is None else cv2.GaussianBlur(g, (0, 0), s)

    def _detect(self, img: np.ndarray) -> None:
        c = self.cfg.corners
        want = c.max_corners - len(self.hist)
        if want <= 0:
            return
        mask = np.full(img.shape, 255, np.uint8)
        r = max(1, int(round(c.min_distance_px)))
        for x, y in np.rint(self.hist[:, -1]).astype(int):
            cv2.circle(mask, (int(x), int(y)), r, 0, -1)
        new = cv2.goodFeaturesToTrack(
            img,
            maxCorners=want,
            qualityLevel=c.quality_level,
            minDistance=c.min_distance_px,
            mask=mask,
            blockSize=c.block_size,
        )
        if new is not None:
            rows = np.full((len(new), self.hist.shape[1], 2), np.nan)
            rows[:, -1] = new.reshape(-1, 2)
            nrows = np.full_like(rows, np.nan)
            nrows[:, -1] = self._undistort(rows[:, -1])
            self.hist = np.concatenate([self.hist, rows])
            self.nhist = np.concatenate([self.nhist, nrows])

    def _undistort(self, p: np.ndarray) -> np.ndarray:
        """(N, 2) pixels → (N, 2) normalised coordinates (point by point: a subset comes out
        the same bits)."""
        return cv2.undistortPoints(p.reshape(-1, 1, 2), self.K, self.D).reshape(-1, 2)

    def step(self, frame: CameraFrame) -> list[CameraMotion]:
        """Track ``frame``; the pairs whose motion is now final, in time order (none for the
        first frame; with ``direction_centred`` a good pair is final once the chord centred on
        it is known, up to half a baseline of frames later: :meth:`flush` hands out the rest)."""
        img = self._prepare(frame.image)
        if self.prev is None:
            self.prev, self.prev_t = img, frame.t_ns
            return self._take()
        t0, t1 = self.prev_t, frame.t_ns
        if self.prev_t // self.period_ns != self._bucket_prev:
            # first pair of a new reset period: start from fresh corners on frame t0
            self.hist, self.nhist = self.hist[:0], self.nhist[:0]
            self._break_chain()
        self._bucket_prev = self.prev_t // self.period_ns
        if len(self.hist) < self.cfg.redetect_below:
            self._detect(self.prev)
        result = self._pair(self.prev, img, t0, t1)
        if result is not None:  # a failed pair (the chain before it is already handed out)
            self._ready.append(result)
        self.prev, self.prev_t = img, t1
        return self._take()

    def flush(self) -> list[CameraMotion]:
        """The pairs still waiting for a later chord (end of the stream or before a
        :meth:`reset`), each with the chord nearest centred on it that is known."""
        self._finish_chain()
        return self._take()

    def _take(self) -> list[CameraMotion]:
        out, self._ready = self._ready, []
        return out

    def _break_chain(self) -> None:
        """Forget the chained rotations and the previous direction (a pair failed or a reset
        period began): the next pair starts its chord afresh, its twin choice from the
        assumed direction of travel (``cold_start_direction``); the pairs waiting for a
        centred chord take the best one the chain has."""
        self.rots: list[np.ndarray] = []  # points-move rotations of the last L pairs
        #: camera-motion direction of the last good pair, camera frame at the next pair's t0
        self.t_prior: np.ndarray | None = self._t_cold
        self._finish_chain()

    # ------------------------------------------------------------------ centred chords
    def _finish_chain(self) -> None:
        """Finalise every waiting pair with the chord nearest centred on it; a new chain."""
        for i in range(self._chain_done, self._base + len(self._chords)):
            self._ready.append(self._final(i))
        self._chords, self._waiting, self._base, self._chain_done = [], [], 0, 0

    def _queue(self, rec: _Pending, k: int) -> None:
        """Add a good pair whose trailing chord spans its last ``k`` pairs; hand out the
        waiting pairs the chords now known centre on (all at once without centring)."""
        p = self._base + len(self._chords)
        first = p - k + 1  # the chord spans first … p
        self._chords.append((first, rec.t_cam))
        self._waiting.append(rec)
        mid = (first + p) / 2.0
        while self._chain_done <= p and (not self.cfg.direction_centred or mid >= self._chain_done):
            self._ready.append(self._final(self._chain_done))
            self._chain_done += 1
        done = self._chain_done - self._base
        if done >= TRIM_BLOCK:  # no later pair reads a chord below _chain_done (_final)
            del self._chords[:done], self._waiting[:done]
            self._base = self._chain_done

    def _final(self, i: int) -> CameraMotion:
        """Chain position ``i``'s motion: the direction of the known chord that covers it
        with its midpoint nearest it (its own without centring), the rotation held at it."""
        b = self._base
        rec = self._waiting[i - b]
        self._waiting[i - b] = None
        best, dist = i, abs((self._chords[i - b][0] + i) / 2.0 - i)
        if self.cfg.direction_centred:
            for q in range(i + 1, b + len(self._chords)):
                first = self._chords[q - b][0]  # the chord of q spans first … q
                mid = (first + q) / 2.0
                if first <= i and abs(mid - i) < dist:
                    best, dist = q, abs(mid - i)
        v = self._chords[best - b][1]
        R = rec.R_held
        c = self.cfg
        if best != i and c.rotation_given_direction and c.refine_iterations > 0:
            thr = c.ransac_threshold_px / self.f
            R = refine_sampson(rec.na, rec.nb, rec.R, -rec.R @ v, c.refine_iterations, thr, True)[0]
        u, R_b = camera_to_body(R, -R @ v, self.info.T_body_sensor)
        rpy = matrix_to_rpy(R_b)
        return CameraMotion(
            rec.t0_ns, rec.t1_ns, tuple(map(float, u)), tuple(map(float, rpy)), rec.inliers,
            rec.tracks,
        )  # fmt: skip

    def _advance(
        self, good: np.ndarray, p1: np.ndarray, n1: np.ndarray, keep: np.ndarray | None
    ) -> None:
        """Shift the history one frame: tracks ``good`` move to ``p1`` (normalised ``n1``);
        then keep ``keep`` (None: all)."""
        idx = np.flatnonzero(good)
        if keep is not None:
            idx, p1, n1 = idx[keep], p1[keep], n1[keep]
        h = np.empty((len(idx),) + self.hist.shape[1:])
        nh = np.empty_like(h)
        h[:, :-1], nh[:, :-1] = self.hist[idx, 1:], self.nhist[idx, 1:]
        h[:, -1], nh[:, -1] = p1, n1
        self.hist, self.nhist = h, nh

    def _pair(self, img0, img1, t0, t1) -> CameraMotion | None:
        """The pair's motion if it failed; None once a good pair is queued (:meth:`_queue`)."""
        c = self.cfg
        if len(self.hist) < 5:
            self.hist, self.nhist = self.hist[:0], self.nhist[:0]
            self._break_chain()
            return CameraMotion.failed(t0, t1)
        good, p1 = track_lk_status(img0, img1, self.pts, c.flow)
        a = self.hist[good, -1]
        b = p1[good]
        nb = self._undistort(b)  # kept in the history: the next pair's na, the chord's ends
        n = len(a)
        d2 = ((b - a) ** 2).sum(axis=1)  # median parallax < min: fewer than half move that far
        if n < c.min_inliers or 2 * np.count_nonzero(d2 >= c.min_parallax_px**2) < n:
            self._advance(good, b, nb, None)
            self._break_chain()
            return CameraMotion.failed(t0, t1, n)
        na = self.nhist[good, -1]
        thr = c.ransac_threshold_px / self.f
        E, mask = cv2.findEssentialMat(
            na, nb, np.eye(3), method=getattr(cv2, METHODS[c.method]), prob=c.ransac_confidence,
            threshold=thr,
        )  # fmt: skip
        if E is None or E.shape != (3, 3) or mask is None:
            self._advance(good, b, nb, None)
            self._break_chain()
            return CameraMotion.failed(t0, t1, n)
        # distanceThresh in baselines: the default 50 rejects every point of a 1.7 cm step
        _, R, t, _, _ = cv2.recoverPose(
            E, na, nb, np.eye(3), distanceThresh=c.max_depth_baselines, mask=mask.copy()
        )
        inl = mask.ravel() > 0
        t = t.ravel()
        twins: list = []
        if c.planar_check:
            R, t, inl, twins = self._planar_twin(na, nb, R, t, inl, thr)
        if c.refine_iterations > 0 and inl.sum() >= 5:
            R0 = R
            R, t = refine_sampson(na[inl], nb[inl], R, t, c.refine_iterations, thr)
            if (
                self.t_prior is not None
                and c.direction_prior_cost_ratio > 0
                and abs(float((-R.T @ t) @ self.t_prior)) < math.cos(math.radians(5.0))
            ):  # the direction jumped by more than 5° in a frame: a planar twin?
                R, t = self._follow_direction(na[inl], nb[inl], (R, t), [R0] + twins, thr)
        inl = sampson_px(na, nb, R, t, self.f) < c.ransac_threshold_px
        na_in, nb_in = na[inl], nb[inl]
        t = t if cheirality_sign(na_in, nb_in, R, t) >= 0 else -t
        ninl = int(inl.sum())
        self._advance(good, b, nb, inl)
        if ninl < c.min_inliers:
            self._break_chain()
            return CameraMotion.failed(t0, t1, n)
        self.rots = (self.rots + [R])[-(self.hist.shape[1] - 1) :]
        t_cam, k = self._chord_direction(R, t, thr)
        R_pair = R
        if c.rotation_given_direction and c.refine_iterations > 0:
            # the pair's rotation again, its direction held at the chord's: a 2 cm step's own
            # direction is noisy, and the rotation absorbs that noise through the rotation–
            # translation ambiguity (a roll trades for a sway), with a bias on relief
            R = refine_sampson(na_in, nb_in, R, -R @ t_cam, c.refine_iterations, thr, True)[0]
            self.rots[-1] = R
        self.t_prior = R @ t_cam  # the same motion direction seen from frame t1 (next pair's t0)
        self._queue(_Pending(t0, t1, R_pair, na_in, nb_in, ninl, n, t_cam, R), k)
        return None

    def _chord_direction(self, R: np.ndarray, t: np.ndarray, thr: float) -> tuple[np.ndarray, int]:
        """Camera translation direction of the latest pair, in the camera frame at t0, and the
        number of pairs its chord spans (1: the pair's own direction).

        The pair's own direction is poorly conditioned at video rates (a 2 cm step at 8 m is
        ~1 px of parallax, easily traded for a little rotation), so it is re-estimated over a
        trailing baseline of up to ``direction_baseline_frames`` frames from the tracks kept
        that long: (R, t) of frames a → now refined on the Sampson error from the chained
        pair rotations; assuming a constant velocity in the moving frame over the baseline,
        the chord is the sum of the steps rotated by the chained rotations, which is solved
        for the step (so turns add no lag). Falls back
        to the pair's direction when too few tracks span the baseline.
        """
        t_pair = -R.T @ t  # camera motion of the pair, frame t0
        k = len(self.rots)
        if k < 2 or self.cfg.direction_baseline_frames < 2:
            return t_pair, 1
        col = self.hist.shape[1] - 1 - k  # column of frame a (k pairs back)
        ok = np.isfinite(self.hist[:, col, 0])
        if ok.sum() < max(self.cfg.min_inliers, 20):
            return t_pair, 1
        na = self.nhist[ok, col]
        nb = self.nhist[ok, -1]
        # constant velocity in the moving frame: c = Σ_j R_c(a→j) v over the k steps, so the
        # step direction is v = M⁻¹ c (no lag bias in turns); R_c(a→j) = R_pts(a→j)ᵀ
        M = np.zeros((3, 3))
        R_ab = np.eye(3)  # R_pts(a→j), at the end a → now
        for Ri in self.rots:  # points-move rotations compose left to right in time
            M += R_ab.T
            R_ab = Ri @ R_ab
        R_a_prev = R.T @ R_ab  # frame a → frame t0 of the latest pair (for the guess)
        t_init = -R_ab @ (R_a_prev.T @ t_pair)  # points-move guess: t_ab ≈ −R_ab · (motion in a)
        seeds = [t_init]
        its = max(self.cfg.refine_iterations, 4)
        sols = []
        while seeds:
            ts = seeds.pop()
            Rr, tr = refine_sampson(na, nb, R_ab, ts, its, thr)
            if cheirality_sign(na, nb, Rr, tr) < 0:
                tr = -tr
            d = np.linalg.solve(M, -Rr.T @ tr)  # t_c = −Rᵀ t: camera motion a → now, frame a
            n = np.linalg.norm(d)
            if not np.isfinite(n) or n == 0:
                continue
            sols.append((Rr, tr, d / n))
            if (
                len(sols) == 1
                and self.t_prior is not None
                and self.cfg.direction_prior_cost_ratio > 0
                and abs(float(sols[0][2] @ self.t_prior)) < math.cos(math.radians(10.0))
            ):  # it turned by more than 10° in a frame: try the previous direction, held
                seeds.append(-R_ab @ (M @ self.t_prior))
        if not sols:
            return t_pair, 1
        if len(sols) == 1:
            return sols[0][2], k
        # as for the pair (:meth:`_follow_direction`): the long baseline's twin can still win a
        # turn; keep the fit that keeps the direction (a step's direction in the body does not
        # jump by tens of degrees)
        fits = [(_robust_cost(na, nb, Rr, tr, thr), d, d) for Rr, tr, d in sols]
        return _continuing(fits, self.t_prior, self.cfg.direction_prior_cost_ratio), k

    def _planar_twin(self, na, nb, R, t, inl, thr):
        """Resolve the planar two-fold ambiguity. On a near-planar scene (a flat ice underside
        or seafloor) the 5-point RANSAC picks between two twin solutions that explain the
        flow equally well; the homography's decomposition gives both with their plane
        normals. Keep the twin facing the camera (normal nearest the optical axis): the
        twin's normal lies along the translation. (Following the previous pair's normal
        instead locks onto the wrong twin for good once it is picked.)"""
        H, hm = cv2.findHomography(na, nb, cv2.RANSAC, thr, maxIters=500, confidence=0.995)
        if H is None or hm is None:
            return R, t, inl, []
        hm = hm.ravel() > 0
        if hm.sum() < self.cfg.planar_ratio * max(inl.sum(), 1):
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

    def _follow_direction(self, na, nb, refined: tuple, rotations: list, thr: float):
        """Pick among the pair's candidate solutions by continuity of the motion direction.

        The planar twins explain a short step's flow almost equally well (on the simulated
        nominal dive the wrong one costs 0.5–0.6° of rotation, mostly pitch, and its
        translation points along the plane normal), and a pair's homography is often too noisy
        to tell them apart by its normals. The vehicle's velocity direction changes little
        from one frame to the next, and the previous pair's direction comes from the trailing
        baseline (:meth:`_chord_direction`), which has no such ambiguity. So: the pair's own
        refined solution, and each distinct rotation among it and the homography's decompositions
        seeded with the previous direction, are refined on the Sampson error; among those whose
        robust cost is within ``direction_prior_cost_ratio`` of the best, keep the one whose
        direction is nearest the previous one (sign-free: cheirality fixes the sign later)."""
        c = self.cfg
        distinct: list = []
        for Ri in rotations:
            if not any(rotation_angles((Ri.T @ Rj)[None])[0] < 1e-4 for Rj in distinct):
                distinct.append(Ri)
        sols = [refined] + [
            refine_sampson(na, nb, Ri, -Ri @ self.t_prior, c.refine_iterations, thr)
            for Ri in distinct
        ]
        fits = [(_robust_cost(na, nb, Rr, tr, thr), -Rr.T @ tr, (Rr, tr)) for Rr, tr in sols]
        return _continuing(fits, self.t_prior, c.direction_prior_cost_ratio)
