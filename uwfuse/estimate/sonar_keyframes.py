"""Sonar odometry over keyframes (``[estimate.sonar] registration = "keyframe"``).

Each ping is registered against the current keyframe, an earlier ping, rather than against
the ping before it: most of a pair's error has a fixed size whatever its step (the speckle
under LK's window), so a longer baseline gives a smaller relative error. The keyframe moves
on (the last ping registered against it becomes the next one) when

- the registration against it falls below :data:`MIN_INLIER_SHARE` of the inliers of the
  keyframe's first pair, or below ``min_inliers`` (the overlap has fallen): the previous
  ping becomes the keyframe and this ping is registered against it (the consecutive pair,
  the fallback);
- a pair reaches :data:`MAX_DISTANCE_M`, :data:`MAX_YAW_DEG` or :data:`MAX_BASELINE_S`:
  this ping becomes the keyframe.

Every row's ``t0`` is its keyframe's time and carries ``keyframe = True``
(:class:`~uwfuse.estimate.sonar.SonarMotion`); the rows of one keyframe share ``t0``. The
last row of each keyframe ends at the next keyframe, so those rows chain (what ``fuse``
uses; docs/design.md, "Keyframe sonar pairs"). Keyframes restart at each task's window
(:mod:`uwfuse.estimate.tasks`): its first ping is the first keyframe and its last ping, the
next window's first, closes the chain, so the rows do not depend on ``--workers``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from uwfuse.estimate.config import EstimateConfig
from uwfuse.io.warnings import Warnings

#: a registration against the keyframe with fewer inliers than this share of the keyframe's
#: first pair's has lost too much overlap: the consecutive pair is used instead
MIN_INLIER_SHARE = 0.5
#: a pair at least this long (m, horizontal), turned this far (deg) or this long (s) makes
#: its ping the next keyframe
MAX_DISTANCE_M = 1.0
MAX_YAW_DEG = 8.0
MAX_BASELINE_S = 0.5


def _as_keyframe_row(m: Any) -> Any:
    return dataclasses.replace(m, keyframe=True)


def _closes(m: Any, t0_ns: int) -> bool:
    """Whether pair ``m`` (against the keyframe at ``t0_ns``) is long enough to end it."""
    if m.inliers <= 0:
        return True
    return (
        math.hypot(m.dx, m.dy) >= MAX_DISTANCE_M
        or abs(math.degrees(m.dyaw)) >= MAX_YAW_DEG
        or (m.t1_ns - t0_ns) >= MAX_BASELINE_S * 1e9
    )


def keyframe_pairs(
    frames: Any, cfg: EstimateConfig, warnings: Warnings, fault: Any
) -> tuple[list, list]:
    """The keyframe loop over one window's pings: a motion per ping after the first, each
    against its keyframe (module doc). ``fault(prev, f, view, prev_view)``: the consecutive
    loop's check of the pair (gap, geometry change, unreadable ping): a failed motion or None
    (:func:`uwfuse.estimate.tasks._pair_fault`); after a fault the ping is the next keyframe.
    Also returns the rows' inlier tracks where ``camera_aid`` is on (else empty).
    """
    from uwfuse.estimate.sonar import SonarEstimator

    est = SonarEstimator(cfg.sonar)
    min_n = cfg.sonar.min_inliers
    out: list = []
    tracks: list = []
    keep = cfg.sonar.camera_aid
    kf = kf_view = None  # the keyframe and its view
    kf_first = 0  # inliers of the keyframe's first pair
    prev = prev_view = None
    last = None  # the latest motion with inliers (LK's starting guess)
    for f in frames:
        view = est.view_or_skip(f, warnings)
        if prev is None:
            kf, kf_view, prev, prev_view = f, view, f, view
            continue
        bad = fault(prev, f, view, prev_view)
        if bad is not None:
            out.append(_as_keyframe_row(bad))
            last = None  # the motion before a gap or a new geometry says nothing of the next
            kf, kf_view, kf_first = f, view, 0
            prev, prev_view = f, view
            continue
        m = None
        if kf is not prev:
            m, tr = est.estimate_pair_tracks(kf, f, kf_view, view, prior=last)
            if m.inliers < max(min_n, MIN_INLIER_SHARE * kf_first):
                m = None  # overlap lost: the previous ping (already ending kf) is the keyframe
                kf, kf_view, kf_first = prev, prev_view, 0
        if m is None:  # the consecutive pair, against the (new) keyframe prev
            m, tr = est.estimate_pair_tracks(prev, f, prev_view, view, prior=last)
            kf_first = m.inliers
        out.append(_as_keyframe_row(m))
        if keep and tr is not None:
            tracks.append(tr)
        if m.inliers > 0:
            last = m
        if _closes(m, kf.t_ns):
            kf, kf_view, kf_first = f, view, 0
        prev, prev_view = f, view
    return out, tracks
