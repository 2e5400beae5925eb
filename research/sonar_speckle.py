"""Why the sonar's per-pair translation stays above 3 % of the step (a diagnostic).

Issue 4 asks for a median per-pair sonar translation error ≤ 3 % of the step on the nominal
dive. This script takes the geometry out of the question and looks at what is left: the LK
tracks themselves. It renders pings of the 20 s nominal dive (``sonar_geometry.pairs``: the
estimator's LK tracks beside the renderer's true correspondences), and fits each pair's x, y,
yaw in range/bearing space with every other unknown given by the truth ("all oracles"): the
echoes on one level plane at the tracked echoes' true median height, the true heave and the
true roll/pitch change. Then it feeds that fit with

- ``true``: the true correspondences (what is left is the relief: the ice is not a plane);
- ``LK``: the estimator's tracks;
- ``true + iid``: the true ones plus independent Gaussian errors with LK's per-track spread
  (range and bearing-arc MAD-sd of LK − true, per pair);
- ``true + LK permuted``: the true ones plus LK's own errors shuffled across the pair's
  tracks (the same errors, their spatial pattern destroyed),

and prints the median per-pair error (% of the step), and the correlation of LK's range
errors between two tracks against their distance. ``--no-speckle`` renders the pings without
speckle and noise floor.

Measured 2026-12-15 (54 pairs, every other ping), median per-pair error, with the 5 × 5
median despeckle of before (``--median``) and with the beam-width Gaussian (the default now);
691 / 710 tracks a pair with speckle, 220 / 235 without:

| tracks | speckle (6 looks), median | Gaussian | no speckle, median | Gaussian |
| --- | --- | --- | --- | --- |
| true | 2.0 % | 2.2 % | 1.6 % | 1.7 % |
| LK | 5.8 % | 4.4 % | 2.0 % | 1.8 % |
| true + iid (LK's spread: ~24 mm range, ~37 mm arc) | 3.0 % | 2.6 % | 1.7 % | 1.7 % |
| true + LK permuted | 3.4 % | 3.2 % | 1.9 % | 1.6 % |

LK's range errors correlate +0.57 between tracks 0.2–0.4 m apart, +0.31 at 0.4–0.8 m,
+0.06 at 0.8–1.6 m and 0 beyond (+0.62 / +0.34 / +0.07 / 0 with the Gaussian): the 21 px
LK window is 1.2 m on the 57 mm grid, and neighbouring windows see the same speckle. The
correlation inflates the variance of a pair's mean error about 4×, so ~700 tracks a pair
carry the information of ~150–200 independent ones. Even with every geometric unknown given,
LK's tracks on these pings give 5.8 % per pair with the median (4.4 % with the Gaussian), and
the same errors without their spatial pattern 3.4 % (3.2 %): the speckle, not the motion
model, sets the floor above 3 %. Without speckle the same LK gives 2.0 % (1.8 %).

Usage: ``python research/sonar_speckle.py [N_PAIRS] [--no-speckle] [--median]`` (about 15 s).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "research"))

from sonar_geometry import pairs, rb_residual, rigid2d, to_plane  # noqa: E402

#: track separations (m) of the correlation table
EDGES = (0.2, 0.4, 0.8, 1.6, 3.2, 30.0)


def fit_all_oracles(o: dict, rb1, T: np.ndarray) -> np.ndarray:
    """x, y (m) of the pair, with the plane, heave and roll/pitch change from the truth."""
    z = o["z_true"]
    P0 = to_plane(*o["rb0"], z, T)
    st0, yw0 = rigid2d(P0[:, :2], to_plane(*rb1, z - o["dz"], T)[:, :2])

    def res(p):
        return rb_residual(P0, (p[0], p[1], o["dz"]), (o["drp"][0], o["drp"][1], p[2]), rb1, T)

    x0 = [st0[0], st0[1], yw0]
    return least_squares(res, x0, loss="soft_l1", f_scale=0.01, x_scale=[0.1, 0.1, 0.01]).x[:2]


def mad_sd(e: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(e - np.median(e))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n_pairs", nargs="?", type=int, default=54)
    ap.add_argument("--no-speckle", action="store_true", help="render without speckle/noise")
    ap.add_argument(
        "--median", action="store_true", help="the 5 × 5 median despeckle (before 2026-12-15)"
    )
    a = ap.parse_args()
    sonar = {"speckle_looks": 1e6, "noise_floor_db": -100.0} if a.no_speckle else None
    out, T = pairs(
        a.n_pairs, 2, "nominal", sonar, {"speckle_beam_fwhm_deg": 0.0} if a.median else None
    )
    rng = np.random.default_rng(0)
    kinds = ("true", "LK", "true + iid", "true + LK permuted")
    errs: dict[str, list[float]] = {k: [] for k in kinds}
    corr = np.zeros((len(EDGES) - 1, 2))
    for o in out:
        (r1, b1), (rm, bm) = o["rb1"], o["rb1m"]
        er, ea = rm - r1, r1 * (bm - b1)  # LK − true: range, bearing arc (m)
        feeds = {
            "true": (r1, b1),
            "LK": (rm, bm),
            "true + iid": (
                r1 + rng.normal(0.0, mad_sd(er), r1.size),
                b1 + rng.normal(0.0, mad_sd(ea), r1.size) / r1,
            ),
            "true + LK permuted": (r1 + rng.permutation(er), b1 + rng.permutation(ea) / r1),
        }
        s = o["step"]
        for k, rb in feeds.items():
            errs[k].append(float(np.linalg.norm(fit_all_oracles(o, rb, T) - s) / np.linalg.norm(s)))
        r0, b0 = o["rb0"]
        x, y = r0 * np.cos(b0), r0 * np.sin(b0)
        d = np.hypot(x[:, None] - x[None], y[:, None] - y[None])
        e = er - er.mean()
        prod = e[:, None] * e[None] / max(float(e @ e) / len(e), 1e-12)
        for j in range(len(EDGES) - 1):
            m = (d >= EDGES[j]) & (d < EDGES[j + 1])
            corr[j] += (prod[m].sum(), m.sum())
    print(f"{len(out)} pairs, {'no speckle' if a.no_speckle else 'speckle'}; x, y, yaw fitted")
    print("with the true plane, heave and roll/pitch: median (p90) error, % of the step")
    for k, v in errs.items():
        print(f"  {k:20s} {100 * np.median(v):5.2f} % ({100 * np.percentile(v, 90):5.2f} %)")
    print("correlation of LK's range errors against the tracks' distance")
    for j in range(len(EDGES) - 1):
        c = corr[j, 0] / max(corr[j, 1], 1)
        n = int(corr[j, 1])
        print(f"  {EDGES[j]:4.1f}–{EDGES[j + 1]:4.1f} m  {c:+.3f}  ({n} pairs of tracks)")
    print(f"tracks a pair: median {np.median([len(o['rb0'][0]) for o in out]):.0f}")


if __name__ == "__main__":
    main()
