"""Benchmark of the estimate front ends (not a test).

Prints frames/s of camera pairs (640×480) and sonar pairs (512 beams × 1000 bins), decode
included, next to a bare OpenCV loop doing the same library calls on the same frames in the
same run, and the sonar's keyframe registration against its consecutive pairs; then, given a
mission (``--mission DIR``, e.g. from ``uwfuse simulate``), the whole ``estimate`` with
``--workers`` as a real-time factor and the peak RSS.

    PYTHONPATH=. python benchmarks/bench_estimate.py [--frames 300] [--mission DIR --workers 2]
"""

from __future__ import annotations

import argparse
import math
import resource
import shutil
import tempfile
import time

import cv2
import numpy as np

from uwfuse.estimate.camera import CORNERS as CAM_CORNERS
from uwfuse.estimate.camera import FLOW as CAM_FLOW
from uwfuse.estimate.camera import CameraTracker
from uwfuse.estimate.camera_image import flat_field, presmooth_sigma
from uwfuse.estimate.config import EstimateConfig
from uwfuse.estimate.sonar import CORNERS as SON_CORNERS
from uwfuse.estimate.sonar import FLOW as SON_FLOW
from uwfuse.estimate.sonar import SonarEstimator
from uwfuse.estimate.sonar_image import FLATFIELD_SIGMA_PX, SonarPreprocessor, flat_field_masked
from uwfuse.io.frames import CameraFrame, CameraInfo, SonarFrame, SonarGeometry


def texture(h: int, w: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    acc = np.zeros((h, w), np.float32)
    for s in (2, 4, 8, 16, 32):
        n = rng.standard_normal((h // s + 2, w // s + 2)).astype(np.float32)
        acc += cv2.resize(n, (w, h), interpolation=cv2.INTER_CUBIC)[:h, :w] * s**0.5
    acc = (acc - acc.min()) / (acc.max() - acc.min())
    return (acc * 220 + 20).astype(np.uint8)


def camera_frames(n: int) -> list[bytes]:
    """PNG-encoded 640×480 frames of a textured plane moving smoothly (homographies)."""
    big = texture(900, 1200, 1)
    out = []
    for i in range(n):
        a = np.radians(0.05 * i)
        c, s = np.cos(a), np.sin(a)
        H = np.array([[c, -s, 200 + 1.5 * i], [s, c, 150 + 0.4 * i], [0.0, 1e-6 * i, 1.0]])
        img = cv2.warpPerspective(big, H, (640, 480), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        out.append(cv2.imencode(".png", img)[1].tobytes())
    return out


def sonar_pings(n: int) -> tuple[list[bytes], SonarGeometry]:
    """PNG-encoded polar pings, 1000 range bins × 512 beams, of a textured floor moving."""
    ranges = np.linspace(1.0, 30.0, 1000)
    bearings = np.radians(np.linspace(-22.5, 22.5, 512))
    scene = texture(1400, 1400, 2)
    rr, bb = np.meshgrid(ranges, bearings, indexing="ij")
    out = []
    rng = np.random.default_rng(3)
    for i in range(n):
        x = rr * np.cos(bb) + 0.15 * i
        y = rr * np.sin(bb) + 0.01 * i
        img = cv2.remap(
            scene,
            (y / 0.04 + 700).astype(np.float32),
            (1300 - x / 0.04).astype(np.float32),
            cv2.INTER_LINEAR,
        )
        img = np.clip(img * rng.gamma(6.0, 1 / 6.0, img.shape), 0, 255).astype(np.uint8)
        out.append(cv2.imencode(".png", img)[1].tobytes())
    return out, SonarGeometry(ranges, bearings, np.eye(4))


def decode(b: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_UNCHANGED)


def best_of(repeats: int, ours, bare) -> tuple[float, float]:
    """Seconds of the fastest of ``repeats`` runs of each loop, the two alternating (this VM's
    neighbours come and go; the minimum is the run least disturbed, as ``timeit`` takes)."""
    best = [math.inf, math.inf]
    for _ in range(repeats):
        for i, fn in enumerate((ours, bare)):
            t = time.perf_counter()
            fn()
            best[i] = min(best[i], time.perf_counter() - t)
    return best[0], best[1]


class _RecordingTracker(CameraTracker):
    """The tracker, noting per pair the points it hands to LK and whether it re-detected
    corners first (an untimed run: what the bare loop replays)."""

    def __init__(self, *args) -> None:
        super().__init__(*args)
        self.replay: list[tuple[np.ndarray, int]] = []
        self._wanted = 0

    def _detect(self, img: np.ndarray) -> None:
        self._wanted = CAM_CORNERS.max_corners - len(self.hist)
        super()._detect(img)

    def _pair(self, img0, img1, t0, t1):
        self.replay.append((self.pts.reshape(-1, 1, 2).copy(), self._wanted))
        self._wanted = 0
        return super()._pair(img0, img1, t0, t1)


def bench_camera(frames: list[bytes], cfg: EstimateConfig, repeats: int) -> tuple[float, ...]:
    """(uwfuse pairs/s, bare loop pairs/s, tracks per pair): the bare loop replays the points
    uwfuse tracked, so both run LK on the same point sets."""
    c = cfg.camera
    K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    info = CameraInfo(640, 480, K, np.zeros(5), np.eye(4))

    def ours(tracker=CameraTracker) -> CameraTracker:
        tr = tracker(c, info)
        for i, b in enumerate(frames):
            tr.step(CameraFrame(i, i * 33_333_333, decode(b)))
        tr.flush()
        return tr

    replay = ours(_RecordingTracker).replay
    t_ours, t_bare = best_of(repeats, ours, lambda: bare_camera(frames, replay, c, K))
    tracks = float(np.mean([len(p) for p, _ in replay]))
    return (len(frames) - 1) / t_ours, (len(frames) - 1) / t_bare, tracks


def bare_camera(frames: list[bytes], replay: list, c, K: np.ndarray) -> None:
    # bare loop: the same OpenCV calls (decode, flat-field, blur, corners where uwfuse
    # re-detected, LK both ways on the points uwfuse tracked, undistort, 5-point RANSAC,
    # recoverPose, homography + its decomposition) without uwfuse's bookkeeping and its numpy
    # refinement (Sampson Gauss-Newton, 20-frame chord). It tracks uwfuse's points: which
    # tracks survive a pair is uwfuse's choice (Sampson inliers of the refined motion, ~14 %
    # more than the 5-point mask keeps here), and LK's cost grows with their number
    crit = (
        cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT,
        CAM_FLOW.max_iterations,
        CAM_FLOW.epsilon,
    )
    win = (CAM_FLOW.window_px, CAM_FLOW.window_px)
    sigma = presmooth_sigma(c.presmooth_sigma_px, 640)

    def prepare(b: bytes) -> np.ndarray:
        g = flat_field(decode(b), c.flatfield_sigma_px)
        return g if sigma is None else cv2.GaussianBlur(g, (0, 0), sigma)

    prev = prepare(frames[0])
    for b, (pts, want) in zip(frames[1:], replay, strict=True):
        img = prepare(b)
        if want > 0:
            cv2.goodFeaturesToTrack(
                prev,
                want,
                CAM_CORNERS.quality_level,
                CAM_CORNERS.min_distance_px,
                blockSize=CAM_CORNERS.block_size,
            )
        p1, st, _ = cv2.calcOpticalFlowPyrLK(
            prev, img, pts, None, winSize=win, maxLevel=CAM_FLOW.max_level, criteria=crit
        )
        p0b, st2, _ = cv2.calcOpticalFlowPyrLK(
            img, prev, p1, None, winSize=win, maxLevel=CAM_FLOW.max_level, criteria=crit
        )
        ok = (
            (st.ravel() == 1)
            & (st2.ravel() == 1)
            & (np.linalg.norm((p0b - pts).reshape(-1, 2), axis=1) < 1.0)
        )
        a = cv2.undistortPoints(pts[ok], K, np.zeros(5))
        bb = cv2.undistortPoints(p1[ok], K, np.zeros(5))
        E, m = cv2.findEssentialMat(
            a, bb, np.eye(3), method=cv2.USAC_ACCURATE, prob=0.999, threshold=1 / 500
        )
        if E is not None and E.shape == (3, 3):
            cv2.recoverPose(E, a, bb, np.eye(3), distanceThresh=1e4, mask=m)
            H, _ = cv2.findHomography(a, bb, cv2.RANSAC, 1 / 500, maxIters=500, confidence=0.995)
            if H is not None:
                cv2.decomposeHomographyMat(H, np.eye(3))
        prev = img


def bench_sonar(
    pings: list[bytes], geom: SonarGeometry, cfg: EstimateConfig, repeats: int
) -> tuple[float, float]:
    s = cfg.sonar

    def ours() -> None:
        est = SonarEstimator(s)
        prev = None
        for i, b in enumerate(pings):
            f = SonarFrame(i, i * 10**8, decode(b), geom)
            v = est.view(f)
            if prev is not None:
                est.estimate_pair_tracks(prev[0], f, prev[1], v)
            prev = (f, v)

    pre = SonarPreprocessor(s)
    maps = pre.polar_maps(geom)[:3]
    sigmas = pre.despeckle_sigmas(geom)
    t_ours, t_bare = best_of(repeats, ours, lambda: bare_sonar(pings, s, sigmas, *maps))
    return (len(pings) - 1) / t_ours, (len(pings) - 1) / t_bare


def bench_sonar_keyframes(
    pings: list[bytes], geom: SonarGeometry, cfg: EstimateConfig, repeats: int
) -> tuple[float, float, float]:
    """(consecutive pairs/s, keyframe pairs/s, keyframe pings per keyframe): the estimator's
    own loops over the same pings (``registration = "consecutive"`` and ``"keyframe"``, issue
    26's ratio), a pair per ping after the first in both."""
    from uwfuse.estimate.sonar_keyframes import keyframe_pairs
    from uwfuse.io.warnings import Warnings

    s = cfg.sonar
    rows: list = []

    def frames():
        return (SonarFrame(i, i * 10**8, decode(b), geom) for i, b in enumerate(pings))

    def consecutive() -> None:
        est = SonarEstimator(s)
        prev = None
        for f in frames():
            v = est.view(f)
            if prev is not None:
                est.estimate_pair_tracks(prev[0], f, prev[1], v)
            prev = (f, v)

    def keyframes() -> None:
        rows[:] = keyframe_pairs(frames(), cfg, Warnings(), lambda *_: None)[0]

    t_cons, t_kf = best_of(repeats, consecutive, keyframes)
    per_kf = len(rows) / max(1, len({m.t0_ns for m in rows}))
    return (len(pings) - 1) / t_cons, (len(pings) - 1) / t_kf, per_kf


def bare_sonar(pings: list[bytes], s, sigmas: tuple[float, float] | None, m1, m2, mask) -> None:
    crit = (
        cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT,
        SON_FLOW.max_iterations,
        SON_FLOW.epsilon,
    )
    win = (SON_FLOW.window_px, SON_FLOW.window_px)
    prev = None
    for b in pings:
        if sigmas is None:
            img = cv2.medianBlur(decode(b), s.median_kernel)
        else:
            img = cv2.GaussianBlur(decode(b), (0, 0), sigmaX=sigmas[0], sigmaY=sigmas[1])
        cart = cv2.remap(img, m1, m2, cv2.INTER_LINEAR)
        cart = flat_field_masked(cart, FLATFIELD_SIGMA_PX)
        if prev is not None:
            p0 = cv2.goodFeaturesToTrack(
                prev,
                SON_CORNERS.max_corners,
                SON_CORNERS.quality_level,
                SON_CORNERS.min_distance_px,
                mask=mask,
                blockSize=SON_CORNERS.block_size,
            )
            p1, st, _ = cv2.calcOpticalFlowPyrLK(
                prev, cart, p0, None, winSize=win, maxLevel=SON_FLOW.max_level, criteria=crit
            )
            cv2.calcOpticalFlowPyrLK(
                cart, prev, p1, None, winSize=win, maxLevel=SON_FLOW.max_level, criteria=crit
            )
            cv2.estimateAffinePartial2D(p0, p1, method=cv2.RANSAC, ransacReprojThreshold=1.5)
        prev = cart


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300, help="camera frames (sonar: a fifth)")
    ap.add_argument("--mission", default=None, help="mission folder or .mcap for the whole run")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3, help="runs of each loop; the best counts")
    a = ap.parse_args()
    cv2.setNumThreads(1)
    cfg = EstimateConfig()
    cam = camera_frames(a.frames)
    ours, bare, tracks = bench_camera(cam, cfg, a.repeats)
    print(
        f"camera 640x480 pairs: uwfuse {ours:6.1f} pairs/s, bare OpenCV loop {bare:6.1f} "
        f"pairs/s, overhead {100 * (bare / ours - 1):5.1f} % ({tracks:.0f} tracks a pair)"
    )
    pings, geom = sonar_pings(max(10, a.frames // 5))
    ours, bare = bench_sonar(pings, geom, cfg, a.repeats)
    print(
        f"sonar 512x1000 pairs: uwfuse {ours:6.1f} pairs/s, bare OpenCV loop {bare:6.1f} "
        f"pairs/s, overhead {100 * (bare / ours - 1):5.1f} %"
    )
    cons, kf, per_kf = bench_sonar_keyframes(pings, geom, cfg, a.repeats)
    print(
        f"sonar keyframes: {kf:6.1f} pairs/s against consecutive {cons:6.1f} pairs/s, ratio "
        f"{kf / cons:.2f} ({per_kf:.1f} pairs a keyframe)"
    )
    if a.mission:
        from uwfuse.estimate.pipeline import run_estimate

        out = tempfile.mkdtemp(prefix="bench-estimate-")
        try:
            s = run_estimate(a.mission, out, cfg, workers=a.workers, overwrite=True)
        finally:
            shutil.rmtree(out, ignore_errors=True)
        rss_self = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        rss_kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        print(
            f"estimate --workers {a.workers}: {s['mission_duration_s']:.1f} s of mission in "
            f"{s['wall_time_s']:.1f} s = {s['realtime_factor']:.2f}x real time; peak RSS "
            f"main {rss_self:.0f} MiB, largest worker {rss_kids:.0f} MiB"
        )


if __name__ == "__main__":
    main()
