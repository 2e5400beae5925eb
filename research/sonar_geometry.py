"""Where the sonar's per-pair translation error comes from (a diagnostic, not a benchmark).

Renders pings of the 20 s nominal mission, tracks them with the estimator, and for each tracked
corner finds the renderer's true surface point, so every track has a TRUE correspondence (range,
bearing at t0 → at t1) besides the LK one. Then fits the pair's motion with several models and
prints the median per-pair error against the true body step (% of the step), the mean
along-step bias and the yaw error:

- ``plane2d``: the estimator's model (level plane at the ping's leading-edge height, 2-D rigid
  fit of x, y, yaw), on the true and on the LK correspondences; ``plane2d, one plane``: the
  same with ping t0's plane for both pings;
- ``3d``: x, y, z, yaw fitted in range/bearing space on that plane, without and with the true
  roll/pitch change between the pings (what a camera could supply).

``--motion`` switches parts of the dive's motion off (planar: no roll, pitch or depth change;
roll / pitch / depth: that one only), to see which unmodelled motion makes which error.

Measured 2026-12-15, 54 pairs (every other ping of the dive), median error / Σ forward steps
over the truth, true tracks | LK tracks:

- nominal: plane2d 9.4 % 0.974 | 11.8 % 0.960; 3d with the true roll/pitch 2.6 % 1.008 |
  9.8 % 1.036;
- planar: plane2d 2.0 % 0.997 | 6.1 % 1.002; depth only: plane2d 6.1 % 0.957 | 8.7 % 0.943,
  3d 2.0 % 1.009 | 7.6 % 1.030; roll only: plane2d 6.1 % | 7.3 %, 3d with roll 2.6 % | 7.0 %.

With the beam-width despeckle (the default since; the true-track columns barely move), LK
tracks: nominal plane2d 10.6 %, 0.959, 3d with the true roll/pitch 7.6 %, 1.035; planar
plane2d 5.3 %, 0.989; depth only plane2d 7.8 %, 0.943, 3d 7.5 %.

The last two columns split Σ forward between the legs and the turns (true yaw ≥ 0.5° a ping).
Every pair of the nominal dive (``200 --stride 1``, 108 pairs), true | LK: plane2d legs
0.985 | 0.971, turns 0.802 | 0.802 (in the dive's last turn the leading-edge plane moves 7–9 cm
a ping with the relief, the vehicle ~1 cm); one plane: legs 0.938 | 0.924, turns 0.931 | 0.931;
3d without roll/pitch: legs 1.013 | 1.025, turns 0.991 | 0.996.

Usage: ``python research/sonar_geometry.py [N_PAIRS] [--stride 2] [--motion nominal]``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.helpers.sim_eval import SonarRig, range_bearing  # noqa: E402
from uwfuse.estimate.config import EstimateConfig  # noqa: E402
from uwfuse.estimate.sonar import SonarEstimator  # noqa: E402
from uwfuse.estimate.sonar_aid import plane_points  # noqa: E402
from uwfuse.estimate.sonar_aid import rb_residual as library_rb_residual  # noqa: E402
from uwfuse.sim.config import SimConfig  # noqa: E402

#: vehicle motions of the dive: the nominal one, and with parts of it switched off (which
#: part of the 2-D model's error each unmodelled motion makes)
MOTIONS = {
    "nominal": {},
    "planar": {"roll_amplitude_deg": 0.0, "pitch_amplitude_deg": 0.0, "depth_change_m": 0.0},
    "roll": {"pitch_amplitude_deg": 0.0, "depth_change_m": 0.0},
    "pitch": {"roll_amplitude_deg": 0.0, "depth_change_m": 0.0},
    "depth": {"roll_amplitude_deg": 0.0, "pitch_amplitude_deg": 0.0},
}


def pairs(
    n_pairs: int,
    stride: int = 2,
    motion: str = "nominal",
    sonar: dict | None = None,
    estimator: dict | None = None,
) -> tuple[list[dict], np.ndarray]:
    """The dive's pairs (every ``stride``-th from ping 3): the LK tracks (``rb1m``) beside the
    true correspondences (``rb1``), the leading-edge planes, the true step, yaw, roll/pitch
    change and heave (``dz``, body z at t0), and the tracked echoes' true median height
    (``z_true``, body z at t0). ``sonar``: [sim.sonar] overrides (e.g. no speckle);
    ``estimator``: [estimate.sonar] overrides."""
    cfg = SimConfig(duration_s=20.0).replace(camera={"width": 160, "height": 120})
    if MOTIONS[motion]:
        cfg = cfg.replace(vehicle=MOTIONS[motion])
    rig = SonarRig(cfg.replace(sonar=sonar) if sonar else cfg)
    if estimator:
        rig.estimator = SonarEstimator(replace(EstimateConfig().sonar, **estimator))
    sc, T = rig.scene, rig.T_bs
    out = []
    for i in range(3, min(3 + n_pairs * stride, len(rig.times_ns) - 1), stride):
        p = rig.pair(i)
        rb0, rb1 = p.rb0, p.rb1
        rb1m = range_bearing(p.Q, p.z1, T)
        good = p.ok & (np.hypot(rb1m[0] - rb1[0], rb1[0] * (rb1m[1] - rb1[1])) < 0.3)
        Tr = np.linalg.inv(p.T0) @ p.T1
        rpy0, rpy1 = sc.path.pose(sc.t_rel(p.t0))[1][0], sc.path.pose(sc.t_rel(p.t1))[1][0]
        z_body = ((p.pw - p.T0[:3, 3]) @ p.T0[:3, :3])[:, 2]
        out.append(
            dict(
                rb0=[a[good] for a in rb0], rb1=[a[good] for a in rb1],
                rb1m=[a[good] for a in rb1m], z0=p.z0, z1=p.z1, step=Tr[:2, 3],
                dyaw=math.atan2(Tr[1, 0], Tr[0, 0]), drp=(rpy1 - rpy0)[:2], dz=Tr[2, 3],
                z_true=float(np.median(z_body[good])),
            )
        )  # fmt: skip
    return out, T


#: a pair whose true yaw exceeds this (deg) counts as in a turn (the "Σx turns" column)
TURN_DEG = 0.5


def to_plane(r, b, z, T):
    """(range, bearing) → body point on the level plane z_body = z (elevation solved)."""
    return plane_points(np.asarray(r, float), np.asarray(b, float), z, T)


def rigid2d(P, Q):
    mp, mq = P.mean(0), Q.mean(0)
    U, _, Vt = np.linalg.svd((P - mp).T @ (Q - mq))
    Rr = Vt.T @ np.diag([1, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T
    F = np.eye(3)
    F[:2, :2], F[:2, 2] = Rr, mq - Rr @ mp
    A = np.linalg.inv(F)
    return A[:2, 2], math.atan2(A[1, 0], A[0, 0])


def rb_residual(P0, shift, rpy, rb1, T) -> np.ndarray:
    """Range (m) and bearing-arc (m) residuals of the t1 echoes ``rb1`` against the body points
    ``P0`` (N, 3) at t0 seen from a body moved by ``shift`` (3,) m and turned by ``rpy`` (rad)."""
    return library_rb_residual(P0, shift, rpy, rb1[0], rb1[1], T)


def fit3d(o, rb1, T, drp):
    P0 = to_plane(*o["rb0"], o["z0"], T)
    st0, yw0 = rigid2d(P0[:, :2], to_plane(*rb1, o["z1"], T)[:, :2])

    def res(p):
        return rb_residual(P0, p[:3], (drp[0], drp[1], p[3]), rb1, T)

    x0 = np.array([st0[0], st0[1], 0.0, yw0])
    p = least_squares(res, x0, loss="soft_l1", f_scale=0.01, x_scale=[0.1, 0.1, 0.1, 0.01]).x
    return p[:2], p[3]


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n_pairs", nargs="?", type=int, default=40)
    ap.add_argument("--stride", type=int, default=2, help="pings between the pairs used")
    ap.add_argument("--motion", choices=sorted(MOTIONS), default="nominal")
    a = ap.parse_args()
    out, T = pairs(a.n_pairs, a.stride, a.motion)
    print(f"{len(out)} pairs, motion {a.motion!r}")
    models = {
        "plane2d": lambda o, rb1: rigid2d(
            to_plane(*o["rb0"], o["z0"], T)[:, :2], to_plane(*rb1, o["z1"], T)[:, :2]
        ),
        "plane2d, one plane": lambda o, rb1: rigid2d(
            to_plane(*o["rb0"], o["z0"], T)[:, :2], to_plane(*rb1, o["z0"], T)[:, :2]
        ),
        "3d, no roll/pitch": lambda o, rb1: fit3d(o, rb1, T, (0.0, 0.0)),
        "3d, true roll/pitch": lambda o, rb1: fit3d(o, rb1, T, o["drp"]),
    }
    print(
        f"{'model':22s} {'tracks':5s} {'median':>8s} {'bias':>8s} {'yaw':>8s} {'x sum':>7s}"
        f" {'Σx legs':>8s} {'Σx turns':>8s}"
    )
    turn = np.array([abs(o["dyaw"]) >= math.radians(TURN_DEG) for o in out])
    for name, fn in models.items():
        for which in ("rb1", "rb1m"):
            rows = []
            for o in out:
                st, yw = fn(o, o[which])
                s = o["step"]
                rows.append(
                    (np.linalg.norm(st - s) / np.linalg.norm(s), (st - s) @ s / (s @ s),
                     math.degrees(abs(yw - o["dyaw"])), st[0], s[0])
                )  # fmt: skip
            v = np.array(rows)
            kind = "true" if which == "rb1" else "LK"
            seg = [v[m, 3].sum() / v[m, 4].sum() if m.any() else math.nan for m in (~turn, turn)]
            print(
                f"{name:22s} {kind:5s} {100 * np.median(v[:, 0]):7.2f}% "
                f"{100 * v[:, 1].mean():+7.2f}% {np.median(v[:, 2]):7.3f}° "
                f"{v[:, 3].sum() / v[:, 4].sum():7.4f} {seg[0]:8.4f} {seg[1]:8.4f}"
            )


if __name__ == "__main__":
    main()
