"""Camera frame-to-frame motion (roll, pitch, yaw + unit translation): paper Sec. IV, Eq. 4,
refs [12], [13].

Each frame becomes a tracking image (:mod:`uwfuse.estimate.camera_image`). Corners (Shi–Tomasi)
are tracked from frame to frame with pyramidal LK and a forward–backward check
(:mod:`uwfuse.estimate.tracking`); tracks are kept and corners re-detected only when fewer than
``REDETECT_BELOW`` would survive the next pair (and at every ``reset_period_s`` boundary of
stream time, which makes the result independent of how ``--workers`` split the stream). Where LK
keeps less than ``RETRACK_BELOW`` of the tracks (a flow beyond its pyramid's reach: a low frame
rate, a fast turn), they are tracked again from a guess out of descriptor matches
(:func:`~uwfuse.estimate.tracking.guess_flow`). Per pair, the tracked points are undistorted to
normalised coordinates, Nistér's 5-point algorithm runs in RANSAC (``cv2.findEssentialMat``;
OpenCV's USAC "accurate" variant: 5-point minimal samples plus local optimisation, which on
rendered pairs halves the rotation error of plain RANSAC) and ``cv2.recoverPose`` picks the (R,
t) with points in front of both cameras. (R, t) is refined on the Sampson error
(:mod:`uwfuse.estimate.essential`); the direction written is a chord's over up to
``DIRECTION_BASELINE_S`` of stream time, and the pair's rotation is refined once more with its
direction held at the chord's: the pair's own direction is noisy at video rates and its rotation
absorbs that noise (roll for sway). The chord is the one centred on the pair (the trailing chord
of a pair up to half a baseline later, ``direction_centred``), so a pair's motion is final only
that much later: :meth:`CameraTracker.step` hands out the pairs that are,
:meth:`CameraTracker.flush` the rest.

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

from uwfuse.estimate.camera_image import prepare_image
from uwfuse.estimate.config import CameraConfig
from uwfuse.estimate.essential import (
    camera_to_body,
    cheirality_sign,
    follow_direction,
    pick_continuing,
    planar_twin,
    refine_sampson,
    robust_cost,
    sampson_px,
)
from uwfuse.estimate.tracking import (
    Corners,
    Flow,
    Guide,
    detect_corners,
    guess_flow,
    track_lk_status,
)
from uwfuse.geometry import matrix_to_rpy
from uwfuse.io.camera_model import undistort_points
from uwfuse.io.frames import CameraFrame, CameraInfo

#: Shi–Tomasi corners and pyramidal LK of the camera tracker
CORNERS = Corners()
FLOW = Flow()
#: re-detect corners when fewer tracks than this would survive the next pair (the tracks
#: now less ``REDETECT_LOSS_MARGIN`` times the last pair's loss): the inlier threshold's
#: 200, so the last pair of a cycle stays above it
REDETECT_BELOW = 200
REDETECT_LOSS_MARGIN = 2.0
#: track a pair again from descriptor matches (GUIDE) when LK keeps less than this fraction
#: of the tracks offered
RETRACK_BELOW = 0.5
GUIDE = Guide()
#: the 5-point RANSAC's confidence (``cv2.findEssentialMat(method=cv2.USAC_ACCURATE)``)
RANSAC_CONFIDENCE = 0.999
#: a scene counts as planar (its planar twin resolved through the homography's
#: decomposition) when the homography keeps this fraction of the 5-point inliers
PLANAR_RATIO = 0.8
#: translation direction over a trailing chord of the pairs within this much stream time, s
#: (a pair counts while the chord spans at most this plus half the latest pair: 20 pairs at
#: 30 frames/s, 3 at 5, the pair alone at 2 or fewer)
DIRECTION_BASELINE_S = 2.0 / 3.0
#: a chord spans at most this many pairs (the track history kept: 40 pairs at 60 frames/s)
MAX_CHORD_PAIRS = 64
#: cheirality test: points beyond this many baselines count as at infinity
MAX_DEPTH_BASELINES = 10000.0
#: median flow below this (px) means "no parallax": rotation only, translation unknown
MIN_PARALLAX_PX = 0.3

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
        L = MAX_CHORD_PAIRS
        #: track positions (N, L + 1, 2) at the last L + 1 frames (NaN: not tracked then);
        #: column −1 is the latest frame
        self.hist = np.full((0, L + 1, 2), np.nan)
        self.nhist = self.hist.copy()  # the same, undistorted to normalised coordinates
        self._last_loss = 0  # tracks the last pair lost (LK, forward-backward, RANSAC)
        self._bucket_prev: int | None = None
        self._break_chain()  # the pairs waiting are handed out by the next step() or flush()

    @property
    def pts(self) -> np.ndarray:
        return self.hist[:, -1].astype(np.float32)

    def _detect(self, img: np.ndarray) -> None:
        c = CORNERS
        want = c.max_corners - len(self.hist)
        if want <= 0:
            return
        mask = np.full(img.shape, 255, np.uint8)
        r = max(1, int(round(c.min_distance_px)))
        for x, y in np.rint(self.hist[:, -1]).astype(int):
            cv2.circle(mask, (int(x), int(y)), r, 0, -1)
        new = detect_corners(img, c, mask, want)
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
        return undistort_points(p, self.K, self.D, self.info.distortion_model)

    def step(self, frame: CameraFrame) -> list[CameraMotion]:
        """Track ``frame``; the pairs whose motion is now final, in time order (none for the
        first frame; with ``direction_centred`` a good pair is final once the chord centred on
        it is known, up to half a baseline later: :meth:`flush` hands out the rest)."""
        img = prepare_image(frame.image, self.cfg)
        if self.prev is None:
            self.prev, self.prev_t = img, frame.t_ns
            return self._take()
        t0, t1 = self.prev_t, frame.t_ns
        if self.prev_t // self.period_ns != self._bucket_prev:
            # first pair of a new reset period: start from fresh corners on frame t0
            self.hist, self.nhist = self.hist[:0], self.nhist[:0]
            self._last_loss = 0
            self._break_chain()
        self._bucket_prev = self.prev_t // self.period_ns
        if len(self.hist) - REDETECT_LOSS_MARGIN * self._last_loss < REDETECT_BELOW:
            self._detect(self.prev)
        offered = len(self.hist)
        result = self._pair(self.prev, img, t0, t1)
        self._last_loss = offered - len(self.hist)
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
        self.rots: list[np.ndarray] = []  # points-move rotations of the chord's pairs
        self._rot_t0: list[int] = []  # their start times, ns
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
        if best != i and c.refine_iterations > 0:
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
        good, p1 = track_lk_status(img0, img1, self.pts, FLOW)
        if np.count_nonzero(good) < RETRACK_BELOW * len(good):
            guess = guess_flow(img0, img1, self.pts, GUIDE)
            if guess is not None:
                g2, q1 = track_lk_status(img0, img1, self.pts, FLOW, None, guess, True)
                if np.count_nonzero(g2) > np.count_nonzero(good):
                    good, p1 = g2, q1
        a = self.hist[good, -1]
        b = p1[good]
        nb = self._undistort(b)  # kept in the history: the next pair's na, the chord's ends
        n = len(a)
        d2 = ((b - a) ** 2).sum(axis=1)  # median parallax < min: fewer than half move that far
        if n < c.min_inliers or 2 * np.count_nonzero(d2 >= MIN_PARALLAX_PX**2) < n:
            self._advance(good, b, nb, None)
            self._break_chain()
            return CameraMotion.failed(t0, t1, n)
        na = self.nhist[good, -1]
        thr = c.ransac_threshold_px / self.f
        E, mask = cv2.findEssentialMat(
            na, nb, np.eye(3), method=cv2.USAC_ACCURATE, prob=RANSAC_CONFIDENCE,
            threshold=thr,
        )  # fmt: skip
        if E is None or E.shape != (3, 3) or mask is None:
            self._advance(good, b, nb, None)
            self._break_chain()
            return CameraMotion.failed(t0, t1, n)
        # distanceThresh in baselines: the default 50 rejects every point of a 1.7 cm step
        _, R, t, _, _ = cv2.recoverPose(
            E, na, nb, np.eye(3), distanceThresh=MAX_DEPTH_BASELINES, mask=mask.copy()
        )
        inl = mask.ravel() > 0
        t = t.ravel()
        R, t, inl, twins = planar_twin(na, nb, R, t, inl, thr, PLANAR_RATIO)
        if c.refine_iterations > 0 and inl.sum() >= 5:
            R0 = R
            R, t = refine_sampson(na[inl], nb[inl], R, t, c.refine_iterations, thr)
            if (
                self.t_prior is not None
                and c.direction_prior_cost_ratio > 0
                and abs(float((-R.T @ t) @ self.t_prior)) < math.cos(math.radians(5.0))
            ):  # the direction jumped by more than 5° in a frame: a planar twin?
                R, t = follow_direction(
                    na[inl], nb[inl], (R, t), [R0] + twins, thr, self.t_prior,
                    c.refine_iterations, c.direction_prior_cost_ratio,
                )  # fmt: skip
        inl = sampson_px(na, nb, R, t, self.f) < c.ransac_threshold_px
        na_in, nb_in = na[inl], nb[inl]
        t = t if cheirality_sign(na_in, nb_in, R, t) >= 0 else -t
        ninl = int(inl.sum())
        self._advance(good, b, nb, inl)
        if ninl < c.min_inliers:
            self._break_chain()
            return CameraMotion.failed(t0, t1, n)
        self._trim_chord(R, t0, t1)
        t_cam, k = self._chord_direction(R, t, thr)
        R_pair = R
        if c.refine_iterations > 0:
            # the pair's rotation again, its direction held at the chord's: a 2 cm step's own
            # direction is noisy, and the rotation absorbs that noise through the rotation–
            # translation ambiguity (a roll trades for a sway), with a bias on relief
            R = refine_sampson(na_in, nb_in, R, -R @ t_cam, c.refine_iterations, thr, True)[0]
            self.rots[-1] = R
        self.t_prior = R @ t_cam  # the same motion direction seen from frame t1 (next pair's t0)
        self._queue(_Pending(t0, t1, R_pair, na_in, nb_in, ninl, n, t_cam, R), k)
        return None

    def _trim_chord(self, R: np.ndarray, t0: int, t1: int) -> None:
        """Add the pair (t0, t1) (ns) with rotation ``R`` to the chord; keep the trailing pairs
        it spans within ``DIRECTION_BASELINE_S`` plus half this pair (at most
        ``MAX_CHORD_PAIRS``)."""
        self.rots.append(R)
        self._rot_t0.append(t0)
        span_ns = int(round(DIRECTION_BASELINE_S * 1e9)) + (t1 - t0) // 2
        n = 1
        most = min(len(self._rot_t0), MAX_CHORD_PAIRS)
        while n < most and t1 - self._rot_t0[-n - 1] <= span_ns:
            n += 1
        self.rots, self._rot_t0 = self.rots[-n:], self._rot_t0[-n:]

    def _chord_direction(self, R: np.ndarray, t: np.ndarray, thr: float) -> tuple[np.ndarray, int]:
        """Camera translation direction of the latest pair, in the camera frame at t0, and the
        number of pairs its chord spans (1: the pair's own direction).

        The pair's own direction is poorly conditioned at video rates (a 2 cm step at 8 m is
        ~1 px of parallax, easily traded for a little rotation), so it is re-estimated over a
        trailing baseline of up to ``DIRECTION_BASELINE_S`` from the tracks kept
        that long: (R, t) of frames a → now refined on the Sampson error from the chained
        pair rotations; assuming a constant velocity in the moving frame over the baseline,
        the chord is the sum of the steps rotated by the chained rotations, which is solved
        for the step (so turns add no lag). Falls back
        to the pair's direction when too few tracks span the baseline.
        """
        t_pair = -R.T @ t  # camera motion of the pair, frame t0
        k = len(self.rots)
        if k < 2:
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
        # as for the pair (:func:`~uwfuse.estimate.essential.follow_direction`): the long
        # baseline's twin can still win a turn; keep the fit that keeps the direction (a step's
        # direction in the body does not jump by tens of degrees)
        fits = [(robust_cost(na, nb, Rr, tr, thr), d, d) for Rr, tr, d in sols]
        return pick_continuing(fits, self.t_prior, self.cfg.direction_prior_cost_ratio), k
