"""What a better sonar model would buy the fusion (a diagnostic, not a benchmark).

Simulates a 20 s dive (seed 0, the camera at ``--camera-size``), runs ``estimate`` on it, then
re-fits every sonar pair from the estimator's own LK tracks (and, with ``--true-tracks``, from
the renderer's true correspondences) with several sonar models, some of them oracles that use
the ground truth. Each variant's sonar table is fused with the estimator's camera table (start
pose known, as ``uwfuse run`` does) and the fused, camera-only and sonar-only drifts are
printed beside the per-pair median error and the forward steps' sum over the truth (raw, and
with each pair's heave taken out exactly: heave column × true heave).

Variants (``plane``: the level plane the echoes are placed on; ``J``: the pair's heave column):

- ``as now``: each ping on its own leading-edge plane, J on it (what ``estimate`` does);
- ``own planes, exact J``: J from the renderer's true echo positions (oracle);
- ``one plane, exact J``: ping t0's plane for both pings;
- ``true height, exact J``: one plane at the true median height of the tracked ice (oracle);
- ``… + roll/pitch out``: the same, the true roll/pitch change taken out through the plane's
  sensitivity to them (what the camera could supply);
- ``3-D, z free``: x, y, z, yaw fitted in range/bearing space, no heave column;
- ``camera-aided ×K``: x, y, yaw fitted in range/bearing space with the heave, roll and pitch
  given (the truth's), on a plane K× as far above the sonar as the leading edge's;
- ``camera-aided, height fitted``: the same on a plane whose height each pair fits (a 4th
  parameter), as its offset from the leading-edge plane, median over ±10 pairs;
- ``camera's aid, height fitted``: the height-fitted variant fed by the camera table (below);
- ``camera's aid ×K``: as ``camera-aided ×K`` but with what the camera table gives instead of
  the truth: its roll and pitch over the pair and its climb ratio (z = climb · x); the 2-D fit
  where a camera pair over it failed. No oracle: what a two-pass ``estimate`` could do.
- ``one plane ×K, J``: the first pass's 2-D fit with both pings on one plane K× as far above
  the sonar as ping t0's leading edge, and the estimator's heave column on it (the fusion
  takes the heave out with the camera's); no oracle;
- ``one plane × dive ratio, J``: the same with K the median over the dive of the height
  fitted under the camera's aid over the leading edge's (a self-calibration; no oracle).

``estimate`` with ``[estimate.sonar] camera_aid = true`` is the "camera's aid, height fitted"
variant (then "as now" is its first pass, ``sonar_only_estimates.csv``); this script runs
``estimate`` with the default config, so "estimate as run" is the first pass. The numbers
below were measured with the camera's trailing chord and the paper's isotropic camera
variance, both then the defaults (now the centred chord and ``camera_direction_sd_deg = 1``;
``--isotropic`` gives the paper's variance back). The camera-aided profile (the aid and
``camera_direction_sd_deg = 1``, inverse-variance weighted heights) measured 1.55 / 1.61 |
1.81 / 2.09 | 2.08 / 2.32 then, 0.86 / 0.92 | 1.45 / 1.60 | 1.11 / 1.10 with the centred
chord (2026-12-15, README). ``--scenario turns --config sample_data/sim_nominal.toml --camera-size
320x240``: as now 4.43 / 5.88, true height 9.33 / 10.37, camera-aided height fitted 9.27 /
9.93, 3-D z free 3.79 / 4.71: one plane per pair fails there.

Measured 2026-12-15, LK tracks, fused / camera-only drift (%), nominal | planar | depth only:

- as now: 2.90 / 3.37 | 1.89 / 2.27 | 3.29 / 4.13
- own planes, exact J: 2.30 / 3.03 | 1.88 / 2.27 | 2.71 / 3.91
- one plane, exact J: 4.37 / 4.27 | 2.34 / 2.60 | 4.48 / 4.39
- true height, exact J: 1.94 / 0.82 | 1.72 / 2.14 | 1.86 / 1.37
- + roll/pitch out: 1.54 / 1.18 | 1.85 / 2.17 | 1.50 / 1.91
- 3-D, z free: 1.88 / 2.47 | 3.98 / 4.47 | 1.77 / 3.08
- camera-aided ×1.5: 1.71 / 1.39 | 1.27 / 1.84 | 1.84 / 2.13 (per pair 5.2 | 3.9 | 5.3 %)
- camera-aided, height fitted: 2.25 / 2.17 | 1.53 / 2.16 | 2.71 / 2.95 (5.4 | 4.0 | 5.7 %)
- camera's aid, height fitted (no oracle, no fitted constant): 2.41 / 2.24 | 1.65 / 2.11 |
  2.94 / 2.92 (6.1 | 3.9 | 5.8 %)
- camera's aid ×1.5: 1.86 / 1.47 | 1.48 / 1.89 | 2.15 / 2.16 (5.9 | 4.1 | 5.4 %)
- camera's aid, ``--ratio 1.3``: 3.36 / 3.06 | 1.82 / 2.10 | 3.49 / 3.35; ``--ratio 1.7``:
  0.60 / 1.32 | 1.42 / 1.99 | 1.59 / 2.28 (the lift also absorbs LK's pull: Σ forward 1.01–1.02)

With the current camera (centred chord, ``camera_direction_sd_deg = 1``; 2026-12-15), fused /
camera-only drift, nominal | planar | depth only: estimate as run 2.51 / 2.51 | 1.25 / 1.35 |
2.63 / 2.54; true height, exact J 0.63 / 0.47 | 1.16 / 1.21 | 1.04 / 0.87; one plane ×1.5, J
0.92 / 0.57 | 0.79 / 0.85 | 1.27 / 0.97 (per pair 8.7 | 3.8 | 6.9 %); one plane × dive ratio,
J 2.00 / 1.65 | 0.87 / 0.96 | 2.42 / 2.08, with dive ratios 1.37 | 1.58 | 1.36 where the
tracked ice's median height over the leading edge's is 1.53 | 1.26 | — (the fitted heights
lean on the near-range tracks, which LK reads 5–16 % short).

Usage: ``python research/sonar_oracles.py [--motion nominal] [--camera-size 640x480]
[--true-tracks] [--ratio 1.5] [--isotropic]`` (about a minute per motion).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "research"))

from sonar_geometry import MOTIONS, rb_residual, rigid2d, to_plane  # noqa: E402

from tests.helpers.sim_eval import SonarRig, range_bearing  # noqa: E402
from uwfuse.config import load_config, stage_config  # noqa: E402
from uwfuse.estimate.config import EstimateConfig  # noqa: E402
from uwfuse.estimate.pipeline import run_estimate  # noqa: E402
from uwfuse.estimate.results import to_sonar_estimates  # noqa: E402
from uwfuse.estimate.rigid2d import ransac_rigid2d  # noqa: E402
from uwfuse.estimate.sonar import SonarMotion, heave_sensitivity  # noqa: E402
from uwfuse.estimate.sonar_aid import camera_aid as library_camera_aid  # noqa: E402
from uwfuse.evaluate.associate import associate  # noqa: E402
from uwfuse.evaluate.metrics import drift  # noqa: E402
from uwfuse.fuse import fuse_estimates  # noqa: E402
from uwfuse.fuse.pipeline import read_estimates_dir, with_camera_lever_arm  # noqa: E402
from uwfuse.geometry import matrix_to_rpy_batch, rpy_to_matrix_batch  # noqa: E402
from uwfuse.io.trajectory import read_ground_truth  # noqa: E402
from uwfuse.pipeline import BASELINES, prior_from_ground_truth  # noqa: E402
from uwfuse.sim.config import SimConfig  # noqa: E402
from uwfuse.sim.mission import simulate  # noqa: E402

#: finite-difference steps: heave (m) and roll/pitch (rad)
H_STEP, ANGLE_STEP = 0.01, 1e-3


class Pair:
    """One ping pair: the estimator's tracks (RANSAC inliers), their truth, the true motion."""

    def __init__(self, rig: SonarRig, i: int, use_true: bool) -> None:
        T = rig.T_bs
        p = rig.pair(i)
        self.t0, self.t1, self.z0, self.z1, self.T1 = p.t0, p.t1, p.z0, p.z1, p.T1
        self.T_bs = T
        self.n = len(p.P)
        fit = None
        if self.n >= 12:
            thr = 1.5 * float(np.median(np.diff(rig.geometry.ranges_m)))
            fit = ransac_rigid2d(p.P, p.Q, thr, 400, seed=i)
        self.ok = fit is not None and fit.n_inliers >= 12
        if not self.ok:
            return
        keep = fit.inliers & p.ok
        self.rb0 = (p.rb0[0][keep], p.rb0[1][keep])
        lk = range_bearing(p.Q[keep], p.z1, T)
        self.rb1 = (p.rb1[0][keep], p.rb1[1][keep]) if use_true else lk
        self.pw = p.pw[keep]
        Tr = np.linalg.inv(p.T0) @ p.T1
        self.step, self.heave = Tr[:2, 3], float(Tr[2, 3])
        self.rpy = matrix_to_rpy_batch(Tr[None, :3, :3])[0]
        pb = (self.pw - p.T0[:3, 3]) @ p.T0[:3, :3]
        self.z_true = float(np.median(pb[:, 2]))  # body z of the tracked ice at t0

    def seen(self, T_wb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Range/bearing of the true echoes from body pose ``T_wb``."""
        R, t = self.T_bs[:3, :3], self.T_bs[:3, 3]
        ps = ((self.pw - T_wb[:3, 3]) @ T_wb[:3, :3] - t) @ R
        return np.linalg.norm(ps, axis=1), np.arctan2(ps[:, 1], ps[:, 0])

    def t1_lowered(self, heave: float) -> np.ndarray:
        """The body pose at t1 moved down (body z) by ``heave`` m."""
        T = self.T1.copy()
        T[:3, 3] += self.T1[:3, :3] @ np.array([0.0, 0.0, heave])
        return T


def fit_plane(pr: Pair, za: float, zb: float, rb1=None) -> np.ndarray:
    """2-D rigid fit, t0 echoes on z_body = za, t1 on zb: body (dx, dy, dyaw)."""
    rb1 = pr.rb1 if rb1 is None else rb1
    P0 = to_plane(*pr.rb0, za, pr.T_bs)[:, :2]
    st, yaw = rigid2d(P0, to_plane(*rb1, zb, pr.T_bs)[:, :2])
    return np.array([st[0], st[1], yaw])


def exact_j(pr: Pair, za: float, zb: float) -> np.ndarray:
    """Heave sensitivity of :func:`fit_plane` from the true echoes (per metre, down)."""
    a = fit_plane(pr, za, zb, pr.seen(pr.T1))
    b = fit_plane(pr, za, zb, pr.seen(pr.t1_lowered(H_STEP)))
    return (b - a) / H_STEP


def plane_rp_sensitivity(pr: Pair, z: float) -> np.ndarray:
    """(3, 2): the one-plane fit's change per radian of roll / pitch, from the t1 echoes as
    placed on the plane (no truth used)."""
    R, t = pr.T_bs[:3, :3], pr.T_bs[:3, 3]
    Q = to_plane(*pr.rb1, z, pr.T_bs)
    ref = fit_plane(pr, z, z)
    out = np.zeros((3, 2))
    for k in range(2):
        ang = [0.0, 0.0, 0.0]
        ang[k] = ANGLE_STEP
        ps = (Q @ rpy_to_matrix_batch(np.array([ang]))[0] - t) @ R
        moved = fit_plane(pr, z, z, (np.linalg.norm(ps, axis=1), np.arctan2(ps[:, 1], ps[:, 0])))
        out[:, k] = (moved - ref) / ANGLE_STEP
    return out


def aid_heave(given: dict, dx: float) -> float:
    """The heave (m) an aid gives for a surge ``dx`` (m): its own, or its climb ratio × dx."""
    return given["climb"] * dx if "climb" in given else given["heave"]


def fit_range_bearing(pr: Pair, z_plane: float, given: dict | None) -> np.ndarray:
    """x, y, yaw (and z unless ``given``) fitted on the t1 ranges/bearings, t0 echoes on the
    plane; ``given``: heave (or climb ratio), roll, pitch held."""
    P0 = to_plane(*pr.rb0, z_plane, pr.T_bs)

    def res(q):
        if given is None:
            return rb_residual(P0, (q[0], q[1], q[3]), (0.0, 0.0, q[2]), pr.rb1, pr.T_bs)
        shift = (q[0], q[1], aid_heave(given, q[0]))
        return rb_residual(P0, shift, (given["roll"], given["pitch"], q[2]), pr.rb1, pr.T_bs)

    x0 = [0.15, 0.0, 0.0] + ([] if given else [0.0])
    return least_squares(res, x0, loss="soft_l1", f_scale=0.01).x[:3]  # x, y, yaw


def fit_height(pr: Pair, given: dict) -> float:
    """The plane height (body z, m) that best explains the pair with x, y, yaw free and the
    heave (or the climb ratio), roll and pitch given."""
    t = pr.T_bs[:3, 3]

    def res(q):
        P0 = to_plane(*pr.rb0, q[3], pr.T_bs)
        shift = (q[0], q[1], aid_heave(given, q[0]))
        return rb_residual(P0, shift, (given["roll"], given["pitch"], q[2]), pr.rb1, pr.T_bs)

    lo, hi = (-30.0, t[2] - 0.5) if pr.z0 < t[2] else (t[2] + 0.5, 30.0)
    z0 = min(max(pr.z0, lo + 1e-3), hi - 1e-3)
    q = least_squares(
        res,
        [0.15, 0.0, 0.0, z0],
        loss="soft_l1",
        f_scale=0.01,
        bounds=([-2, -2, -1, lo], [2, 2, 1, hi]),
    ).x
    return float(q[3])


def camera_aid(camera, t0: float, t1: float) -> dict | None:
    """The camera table's roll, pitch (rad) and climb ratio over [t0, t1] s, as ``estimate``'s
    second pass takes them (:func:`uwfuse.estimate.sonar_aid.camera_aid`); None where a camera
    pair over it failed."""
    a = library_camera_aid(camera, t0, t1)
    return None if a is None else {"roll": a.roll, "pitch": a.pitch, "climb": a.climb}


def variants(ratio: float) -> dict:
    """name → fn(pair) → (motion (3,), heave column (3,))."""
    zero = np.zeros(3)

    def scaled(pr: Pair, k: float) -> float:
        """Body z of a plane k× as far above the sonar head as ping t0's leading edge."""
        tz = pr.T_bs[2, 3]
        return tz + k * (pr.z0 - tz)

    def true_height(pr: Pair, rp: bool):
        z = pr.z_true
        m = fit_plane(pr, z, z)
        if rp:
            m = m - plane_rp_sensitivity(pr, z) @ pr.rpy[:2]
        return m, exact_j(pr, z, z)

    def as_now(pr: Pair):
        m = fit_plane(pr, pr.z0, pr.z1)
        P0 = to_plane(*pr.rb0, pr.z0, pr.T_bs)[:, :2]
        Q = to_plane(*pr.rb1, pr.z1, pr.T_bs)[:, :2]
        return m, np.array(heave_sensitivity(P0, Q, pr.z1, pr.T_bs))

    def one_plane(pr: Pair, z: float):
        """The first pass's 2-D fit with both pings on one plane ``z``, J on it."""
        P0 = to_plane(*pr.rb0, z, pr.T_bs)[:, :2]
        Q = to_plane(*pr.rb1, z, pr.T_bs)[:, :2]
        return fit_plane(pr, z, z), np.array(heave_sensitivity(P0, Q, z, pr.T_bs))

    def camera_aided(pr: Pair, z_plane: float):
        """The camera table's aid on ``z_plane``; the estimator's fit where the camera failed."""
        return (fit_range_bearing(pr, z_plane, pr.aid), zero) if pr.aid else as_now(pr)

    return {
        "as now": as_now,
        "own planes, exact J": lambda pr: (
            fit_plane(pr, pr.z0, pr.z1),
            exact_j(pr, pr.z0, pr.z1),
        ),
        "one plane, exact J": lambda pr: (fit_plane(pr, pr.z0, pr.z0), exact_j(pr, pr.z0, pr.z0)),
        "true height, exact J": lambda pr: true_height(pr, False),
        "  + roll/pitch out": lambda pr: true_height(pr, True),
        "3-D, z free": lambda pr: (fit_range_bearing(pr, pr.z0, None), zero),
        f"camera-aided ×{ratio:g}": lambda pr: (
            fit_range_bearing(pr, scaled(pr, ratio), true_aid(pr)),
            zero,
        ),
        "camera-aided, height fitted": lambda pr: (
            fit_range_bearing(pr, pr.z_fit, true_aid(pr)),
            zero,
        ),
        "camera's aid, height fitted": lambda pr: camera_aided(pr, pr.z_fit_cam),
        f"one plane ×{ratio:g}, J": lambda pr: one_plane(pr, scaled(pr, ratio)),
        "one plane × dive ratio, J": lambda pr: one_plane(pr, scaled(pr, pr.dive_ratio)),
        f"camera's aid ×{ratio:g}": lambda pr: camera_aided(pr, scaled(pr, ratio)),
    }


def true_aid(pr: Pair) -> dict:
    """The truth's heave, roll and pitch of the pair (what the camera could give)."""
    return {"heave": pr.heave, "roll": pr.rpy[0], "pitch": pr.rpy[1]}


def fitted_heights(pairs: list[Pair], aid) -> np.ndarray:
    """Per pair: the plane height :func:`fit_height` fits under ``aid(pr)`` (a dict, or None
    where there is none: NaN)."""
    z = np.full(len(pairs), np.nan)
    for k, pr in enumerate(pairs):
        a = aid(pr) if pr.ok else None
        if a is not None:
            z[k] = fit_height(pr, a)
    return z


def running_heights(pairs: list[Pair], z_fit: np.ndarray, half: int = 10) -> list[float]:
    """Per pair: its leading-edge plane plus the running median (±``half`` pairs) of the
    fitted plane's offset from it (``z_fit``: :func:`fitted_heights`)."""
    off = z_fit - np.array([pr.z0 for pr in pairs])
    out = []
    for k, pr in enumerate(pairs):
        w = off[max(0, k - half) : k + half + 1]
        out.append(pr.z0 + float(np.nanmedian(w)) if np.isfinite(w).any() else pr.z0)
    return out


def drifts(sonar, camera, fc, gt) -> list[float]:
    """Final drift (% of path) of the fused, camera-only and sonar-only runs (``fc``: the fuse
    config, start pose from the truth)."""
    out = []
    for sensors in (fc.sensors, BASELINES["camera"], BASELINES["sonar"]):
        traj = fuse_estimates(sonar, camera, fc, sensors=tuple(sensors)).trajectory
        e, g = associate(traj, gt)
        out.append(drift(e, g)["final_pct"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--motion", choices=sorted(MOTIONS), default="nominal")
    ap.add_argument("--camera-size", default="640x480")
    ap.add_argument("--true-tracks", action="store_true", help="also on the true tracks")
    ap.add_argument("--ratio", type=float, default=1.5, help="camera-aided plane lift")
    ap.add_argument("--scenario", default="nominal", help="uwfuse simulate's scenario")
    ap.add_argument("--config", help="a [sim] TOML (e.g. sample_data/sim_nominal.toml)")
    ap.add_argument(
        "--isotropic", action="store_true", help="the paper's isotropic camera variance"
    )
    a = ap.parse_args()
    w, h = (int(v) for v in a.camera_size.split("x"))
    cfg = stage_config(a.config, "sim") if a.config else SimConfig()
    cfg = cfg.replace(duration_s=20.0, scenario=a.scenario, camera={"width": w, "height": h})
    if MOTIONS[a.motion]:
        cfg = cfg.replace(vehicle=MOTIONS[a.motion])
    with tempfile.TemporaryDirectory() as tmp:
        mission, est_dir = Path(tmp) / "mission", Path(tmp) / "est"
        simulate(cfg, mission, formats=("folder",), workers=2)
        run_estimate(mission, est_dir, EstimateConfig(), workers=2)
        gt = read_ground_truth(mission / "ground_truth.csv")
        sonar0, cam = read_estimates_dir(est_dir, ("sonar", "camera"))
        fc = with_camera_lever_arm(load_config(None)["fuse"], est_dir)
        fc = prior_from_ground_truth(fc, gt, float(cam.t0[0]))
        if a.isotropic:
            fc = replace(fc, noise=replace(fc.noise, camera_direction_sd_deg=0.0))
        rig = SonarRig(cfg)
        kinds = [False, True] if a.true_tracks else [False]
        print(f"motion {a.motion!r}, {len(rig.times_ns) - 1} pairs; drift % fused / camera / sonar")
        base = drifts(sonar0, cam, fc, gt)
        print(f"{'estimate as run':31s} {'':38s} {base[0]:5.2f} {base[1]:5.2f} {base[2]:6.2f}")
        for use_true in kinds:
            pairs = [Pair(rig, i, use_true) for i in range(len(rig.times_ns) - 1)]
            for pr in pairs:
                pr.aid = camera_aid(cam, pr.t0 / 1e9, pr.t1 / 1e9) if pr.ok else None
            z_cam = fitted_heights(pairs, lambda pr: pr.aid)
            for pr, z, zc in zip(
                pairs,
                running_heights(pairs, fitted_heights(pairs, true_aid)),
                running_heights(pairs, z_cam),
                strict=True,
            ):
                pr.z_fit, pr.z_fit_cam = z, zc
            # one ratio for the dive: the median over the pairs of the height fitted under
            # the camera's aid over the leading edge's, both from the sonar head
            tz = rig.T_bs[2, 3]
            z0 = np.array([pr.z0 for pr in pairs])
            ks = list(((z_cam - tz) / (z0 - tz))[np.isfinite(z_cam)])
            k_dive = float(np.median(ks)) if ks else 1.0
            print(f"dive ratio {k_dive:.3f} ({len(ks)} pairs, p10–p90 "
                  f"{np.percentile(ks, 10):.2f}–{np.percentile(ks, 90):.2f})")  # fmt: skip
            for pr in pairs:
                pr.dive_ratio = k_dive
            for name, fn in variants(a.ratio).items():
                ms, rows = [], []
                for pr in pairs:
                    if not pr.ok:
                        ms.append(SonarMotion.failed(pr.t0, pr.t1, pr.n))
                        continue
                    m, J = fn(pr)
                    n_in = len(pr.rb0[0])
                    ms.append(SonarMotion(pr.t0, pr.t1, *map(float, m), n_in, pr.n, tuple(J)))
                    rows.append([*pr.step, m[0], m[1], pr.heave, J[0]])
                v = np.array(rows)
                step = np.hypot(v[:, 0], v[:, 1])
                med = np.median(np.hypot(v[:, 2] - v[:, 0], v[:, 3] - v[:, 1]) / step)
                fx = v[:, 0].sum()
                raw, net = v[:, 2].sum() / fx, (v[:, 2] - v[:, 5] * v[:, 4]).sum() / fx
                sonar = to_sonar_estimates(ms)
                d = drifts(sonar, cam, fc, gt)
                print(
                    f"{name:26s} {'true' if use_true else 'LK':4s} per pair {100 * med:5.2f} %  "
                    f"Σx {raw:.4f} net {net:.4f}  {d[0]:5.2f} {d[1]:5.2f} {d[2]:6.2f}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
