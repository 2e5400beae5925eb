"""The simulated world: a seeded height field (ice underside or seafloor) with reflectance.

The surface is ``z = Z(x, y)`` in world NED (metres), sampled on a regular grid and looked up
bilinearly (``cv2.remap``). Ice: keels (long ridges of Gaussian cross-section) and rubble
hang down from a flat base level, smooth refrozen leads are flat; seafloor: the same relief
rising from the floor. Reflectance is procedural and continuous: a sum of octaves of periodic
value noise (each rotated and offset, so nothing repeats at mission scale) with mild 1/f
amplitudes, times a raster of a few strong features. Sensors sample it at the footprint of
their pixels (octaves finer than the footprint fade out: no aliasing flicker).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from uwfuse.sim.config import SimConfig

_TILE = 256
#: height-grid resolution, m (relief is bilinear between grid nodes)
GRID_RES_M = 0.1
#: margin around the vehicle path covered by the world, m (sonar range + some)
MARGIN_M = 40.0


@dataclass
class Octave:
    cell_m: float
    amp: float
    cos: float
    sin: float
    off_u: float
    off_v: float
    kz_u: float  # solid texture: the octave's coordinates also move with z
    kz_v: float
    tile: np.ndarray  # (_TILE, _TILE) float32, zero mean


class World:
    """Height field and reflectance of one mission.

    ``sign`` is +1 for ice (surface above the vehicle, normal pointing down into the water)
    and −1 for a seafloor. ``bounds`` = (x0, y0) of grid node (0, 0); ``res`` m per cell.
    """

    def __init__(self, cfg: SimConfig, xy_min: np.ndarray, xy_max: np.ndarray, z_vehicle: tuple):
        wc = cfg.world
        rng = np.random.default_rng([cfg.seed, 7])
        self.sign = 1.0 if cfg.surface == "ice" else -1.0
        self.res = GRID_RES_M
        lo = np.asarray(xy_min, float) - MARGIN_M
        hi = np.asarray(xy_max, float) + MARGIN_M
        self.x0, self.y0 = float(lo[0]), float(lo[1])
        nx = int(np.ceil((hi[0] - lo[0]) / self.res)) + 1
        ny = int(np.ceil((hi[1] - lo[1]) / self.res)) + 1
        # grid arrays are indexed [ix, iy]: rows = x (north), columns = y (east); see _maps
        xs = (self.x0 + self.res * np.arange(nx)).astype(np.float32)
        ys = (self.y0 + self.res * np.arange(ny)).astype(np.float32)
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        featureless = cfg.scenario == "featureless"

        # --- relief (positive = toward the vehicle) ---
        relief = np.zeros((nx, ny), np.float32)
        n_keels = 0 if featureless else wc.n_keels
        for _ in range(n_keels):
            c = rng.uniform(lo, hi)
            ang = rng.uniform(0, np.pi)
            width = rng.uniform(*wc.keel_width_m)
            depth = wc.keel_depth_m * rng.uniform(0.35, 1.0)
            d = (X - c[0]) * np.float32(-np.sin(ang)) + (Y - c[1]) * np.float32(np.cos(ang))
            along = (X - c[0]) * np.float32(np.cos(ang)) + (Y - c[1]) * np.float32(np.sin(ang))
            # depth varies along the keel; the keel ends smoothly
            length = rng.uniform(20, 80)
            env = np.exp(-0.5 * (along / length) ** 2) * (
                0.75 + 0.25 * np.sin(along / rng.uniform(3, 9) + rng.uniform(0, 6.28))
            )
            relief = np.maximum(
                relief, (depth * env * np.exp(-0.5 * (d / width) ** 2)).astype(np.float32)
            )
        rough = _smooth_noise(rng, (nx, ny), self.res, (0.4, 0.8, 1.6, 3.2, 6.4), beta=0.8)
        rough_amp = 0.02 if featureless else wc.roughness_m
        relief += rough_amp * rough * (0.5 + relief / max(wc.keel_depth_m, 1e-6))
        # smooth refrozen leads: low-frequency mask
        lead_frac = 0.98 if featureless else wc.lead_fraction
        lead_noise = _smooth_noise(rng, (nx, ny), self.res, (12.0, 24.0), beta=1.0)
        thr = np.quantile(lead_noise[::8, ::8], lead_frac) if lead_frac > 0 else -np.inf
        lead = np.clip((thr - lead_noise) * 4.0 + 0.5, 0, 1).astype(np.float32)  # 1 in leads
        relief = relief * (1 - lead) + 0.01 * rough * lead
        # keep ≥ 2 m clearance to the vehicle's closest approach
        if self.sign > 0:
            base = wc.ice_base_depth_m
            limit = z_vehicle[0] - 2.0 - base
        else:
            base = wc.seafloor_depth_m
            limit = base - z_vehicle[1] - 2.0
        relief = _soft_clip(relief, max(limit, 0.1))
        self.base_z = float(base)
        self.Z = (base + self.sign * relief).astype(np.float32)
        gx, gy = np.gradient(self.Z, self.res)
        self.gx = gx.astype(np.float32)  # dZ/dx
        self.gy = gy.astype(np.float32)  # dZ/dy

        # --- reflectance ---
        contrast = wc.texture_contrast * (0.3 if featureless else 1.0)
        self.contrast = np.float32(contrast)
        self.octaves: list[Octave] = []
        cells = 0.012 * 2.0 ** np.arange(9)  # 1.2 cm … 3 m
        amps = (cells / cells[-1]) ** 0.1
        amps = amps / np.sqrt((amps**2).sum())
        for cell, amp in zip(cells, amps, strict=True):
            tile = rng.standard_normal((_TILE, _TILE)).astype(np.float32)
            tile = cv2.GaussianBlur(np.pad(tile, 4, mode="wrap"), (0, 0), 0.6)[4:-4, 4:-4]
            tile = (tile - tile.mean()) / tile.std() * np.float32(amp)
            a = rng.uniform(0, 2 * np.pi)
            self.octaves.append(
                Octave(float(cell), float(amp), float(np.cos(a)), float(np.sin(a)),
                       float(rng.uniform(0, _TILE)), float(rng.uniform(0, _TILE)),
                       float(rng.uniform(-0.9, 0.9)), float(rng.uniform(-0.9, 0.9)), tile)
            )  # fmt: skip
        # strong features: dark/bright spots, raster on the height grid
        feat = np.zeros((nx, ny), np.float32)
        if not featureless:
            area = (hi[0] - lo[0]) * (hi[1] - lo[1])
            n_feat = rng.poisson(wc.feature_density_per_100m2 * area / 100.0)
            ix = rng.integers(0, nx, n_feat)
            iy = rng.integers(0, ny, n_feat)
            val = rng.choice([-1.0, 1.0], n_feat, p=[0.7, 0.3]) * rng.uniform(0.5, 1.0, n_feat)
            for s in (1.5, 3.0):  # two spot sizes, σ in cells
                pts = np.zeros_like(feat)
                sel = rng.random(n_feat) < 0.5
                np.add.at(pts, (ix[sel], iy[sel]), val[sel])
                feat += cv2.GaussianBlur(pts, (0, 0), s) * (2 * np.pi * s * s)
            feat = np.clip(feat, -1, 1) * wc.feature_contrast
        # leads are smoother: reduced texture
        self.texture_gain = (1.0 - 0.6 * lead).astype(np.float32)
        self.feat = (feat * (1 - lead)).astype(np.float32)
        self.markers: list[tuple[float, float, float, float]] = []
        self._scatter_seed = [cfg.seed, 8]  # its own stream: the worlds above stay as they were
        self._scatter: tuple | None = None  # the lattice's tiles and placement, made on first use

    # ----- lookups -----
    def _maps(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Grid map coordinates (col = y index, row = x index) for cv2.remap."""
        inv = np.float32(1.0 / self.res)
        mx = (np.asarray(y, np.float32) - np.float32(self.y0)) * inv
        my = (np.asarray(x, np.float32) - np.float32(self.x0)) * inv
        return mx, my

    def _lookup(self, grid: np.ndarray, mx: np.ndarray, my: np.ndarray) -> np.ndarray:
        shape = mx.shape
        m1, m2 = _to2d(mx), _to2d(my)
        out = cv2.remap(grid, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return _from2d(out, shape)

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Surface z (NED, m) at world (x, y)."""
        mx, my = self._maps(x, y)
        return self._lookup(self.Z, mx, my)

    def normal_and_extras(self, x: np.ndarray, y: np.ndarray):
        """Unit surface normal pointing into the water (3 arrays), texture gain, feature."""
        mx, my = self._maps(x, y)
        gx = self._lookup(self.gx, mx, my)
        gy = self._lookup(self.gy, mx, my)
        s = np.float32(self.sign)
        inv = 1.0 / np.sqrt(gx * gx + gy * gy + 1.0)
        n = (-gx * inv * s, -gy * inv * s, inv * s)
        return n, self._lookup(self.texture_gain, mx, my), self._lookup(self.feat, mx, my)

    def reflectance(
        self, x: np.ndarray, y: np.ndarray, footprint_m: np.ndarray | float,
        contrast: float | None = None, gain: np.ndarray | None = None,
        feat: np.ndarray | None = None, z: np.ndarray | None = None,
    ) -> np.ndarray:  # fmt: skip
        """Reflectance (mean 1) at world (x, y[, z]), averaged over a footprint (m, per point).

        Octaves whose cell is below ~1.5 footprints fade out (no aliasing). With ``z`` the
        texture is solid (each octave's coordinates also depend on z along a random
        direction), so steep keel faces are not streaked.
        """
        x = np.asarray(x, np.float32)
        y = np.asarray(y, np.float32)
        shape = x.shape
        x2, y2 = _to2d(x), _to2d(y)
        fp = _to2d(np.broadcast_to(np.asarray(footprint_m, np.float32), shape))
        if gain is not None and feat is not None:
            gain, feat = _to2d(gain), _to2d(feat)
        z2 = None if z is None else _to2d(np.asarray(z, np.float32) - np.float32(self.base_z))
        fp_min, fp_max = float(fp.min()), float(fp.max())
        inv_fp = None
        acc = np.zeros(x2.shape, np.float32)
        x_ref, y_ref = float(x2.flat[0]), float(y2.flat[0])
        z_ref = 0.0 if z2 is None else float(z2.flat[0])
        for o in self.octaves:
            # fade: 0 at cell ≤ 1 footprint, 1 at cell ≥ 2 footprints
            if o.cell_m <= fp_min:
                continue
            inv = 1.0 / o.cell_m
            # keep texture coordinates small (remap works in 16-bit integer texels): shift
            # by whole periods so this call's first point lies in the first period
            cu = (o.cos * x_ref + o.sin * y_ref + o.kz_u * z_ref) * inv + o.off_u
            cv_ = (-o.sin * x_ref + o.cos * y_ref + o.kz_v * z_ref) * inv + o.off_v
            su = o.off_u - _TILE * np.floor(cu / _TILE)
            sv = o.off_v - _TILE * np.floor(cv_ / _TILE)
            mu = cv2.addWeighted(x2, o.cos * inv, y2, o.sin * inv, float(su))
            mv = cv2.addWeighted(x2, -o.sin * inv, y2, o.cos * inv, float(sv))
            if z2 is not None:
                mu = cv2.scaleAdd(z2, o.kz_u * inv, mu)
                mv = cv2.scaleAdd(z2, o.kz_v * inv, mv)
            # BORDER_WRAP with INTER_LINEAR wraps at any distance (INTER_CUBIC does not)
            v = cv2.remap(o.tile, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
            if o.cell_m >= 2.0 * fp_max:
                cv2.accumulate(v, acc)
            else:
                if inv_fp is None:
                    inv_fp = 1.0 / fp
                w = np.clip(inv_fp * np.float32(o.cell_m) - np.float32(1.0), 0.0, 1.0)
                cv2.accumulateProduct(v, w, acc)
        c = self.contrast if contrast is None else np.float32(contrast)
        if gain is None or feat is None:
            _, gain, feat = self.normal_and_extras(x2, y2)
        refl = (1.0 + c * gain * acc) * (1.0 + feat)
        for mx0, my0, radius, value in self.markers:
            d2 = (x2 - mx0) ** 2 + (y2 - my0) ** 2
            refl = np.where(d2 < radius * radius, np.float32(value), refl)
        return _from2d(np.maximum(refl, 0.02), shape)

    def scatterers(
        self,
        x: np.ndarray,
        y: np.ndarray,
        cell_m: float,
        sonar_xyz: np.ndarray | None = None,
        wavelength_m: float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The surface's complex scatterer amplitude at world (x, y) (real, imaginary parts;
        E|c|² = 1 at every point), as a sonar at world ``sonar_xyz`` (m) receives it.

        Point scatterers sit on the surface on a lattice of ``cell_m`` (rotated and offset, in
        plan view), each with a complex Gaussian amplitude (a periodic tile, seeded) and, with
        ``sonar_xyz``, the two-way propagation phase 4π·range/``wavelength_m`` of its own
        position. A point's amplitude interpolates its four lattice neighbours bilinearly
        (normalised to unit power), so it is continuous at any sample spacing and fixed to
        the surface; as the sonar moves, the neighbours' phases change by their own range
        changes, which decorrelates speckle as the aspect of a resolution cell changes."""
        if sonar_xyz is not None and not wavelength_m > 0:
            raise ValueError(f"scatterers: wavelength_m must be > 0, not {wavelength_m}")
        if self._scatter is None:  # in lattice units: the same for any cell_m
            rng = np.random.default_rng(self._scatter_seed)
            re_t, im_t = rng.standard_normal((2, _TILE, _TILE)) * np.sqrt(0.5)
            a = rng.uniform(0, 2 * np.pi)
            geo = (float(np.cos(a)), float(np.sin(a)), *map(float, rng.uniform(0, _TILE, 2)))
            self._scatter = (re_t, im_t, geo)
        re_t, im_t, (c, s_, off_u, off_v) = self._scatter
        shape = np.shape(x)
        x = np.asarray(x, np.float64)
        y = np.asarray(y, np.float64)
        U = (c * x + s_ * y) / cell_m + off_u
        V = (-s_ * x + c * y) / cell_m + off_v
        u0, v0 = np.floor(U), np.floor(V)
        fu, fv = U - u0, V - v0
        k = 4.0 * np.pi / wavelength_m if sonar_xyz is not None else 0.0
        acc_re = np.zeros(shape)
        acc_im = np.zeros(shape)
        w2 = np.zeros(shape)
        for du, dv in ((0, 0), (1, 0), (0, 1), (1, 1)):
            w = (fu if du else 1.0 - fu) * (fv if dv else 1.0 - fv)
            un, vn = u0 + du, v0 + dv
            iu = np.mod(un, _TILE).astype(np.intp)
            iv = np.mod(vn, _TILE).astype(np.intp)
            cr, ci = re_t[iv, iu], im_t[iv, iu]
            if sonar_xyz is not None:  # the lattice point's own position on the surface
                a_, b_ = (un - off_u) * cell_m, (vn - off_v) * cell_m
                xn, yn = c * a_ - s_ * b_, s_ * a_ + c * b_
                zn = self.height(xn.astype(np.float32), yn.astype(np.float32))
                d = np.sqrt(
                    (xn - sonar_xyz[0]) ** 2 + (yn - sonar_xyz[1]) ** 2
                    + (zn.astype(np.float64) - sonar_xyz[2]) ** 2
                )  # fmt: skip
                ph = np.mod(k * d, 2.0 * np.pi)
                cp, sp = np.cos(ph), np.sin(ph)
                cr, ci = cr * cp - ci * sp, cr * sp + ci * cp
            acc_re += w * cr
            acc_im += w * ci
            w2 += w * w
        norm = 1.0 / np.sqrt(w2)
        return (acc_re * norm).astype(np.float32), (acc_im * norm).astype(np.float32)

    def add_marker(self, x: float, y: float, radius_m: float, value: float) -> None:
        """A disc of constant reflectance (tests: a known bright target)."""
        self.markers.append((float(x), float(y), float(radius_m), float(value)))


_ROW = 2048


def _to2d(a: np.ndarray) -> np.ndarray:
    """Any array → 2-D float32 with rows ≤ _ROW long (cv2.remap's map size limit)."""
    a = np.asarray(a, np.float32)
    if a.ndim == 2 and a.shape[1] <= _ROW and a.shape[0] <= 30000:
        return a
    flat = a.ravel()
    n = len(flat)
    rows = -(-n // _ROW)
    if rows * _ROW != n:
        flat = np.concatenate([flat, np.full(rows * _ROW - n, flat[-1] if n else 0, np.float32)])
    return flat.reshape(rows, _ROW)


def _from2d(a: np.ndarray, shape: tuple) -> np.ndarray:
    n = int(np.prod(shape))
    if a.shape == tuple(shape):
        return a
    return a.ravel()[:n].reshape(shape)


def _smooth_noise(rng, shape, res, scales_m, beta: float) -> np.ndarray:
    """Unit-RMS sum of Gaussian-filtered white noise at the given scales (m)."""
    out = np.zeros(shape, np.float32)
    for s in scales_m:
        sig = s / res
        # generate at reduced resolution for large scales, then upsample
        f = max(1, int(sig // 8))
        small = rng.standard_normal((shape[0] // f + 2, shape[1] // f + 2)).astype(np.float32)
        small = cv2.GaussianBlur(small, (0, 0), sig / f)
        small /= small.std() + 1e-12
        up = cv2.resize(small, (shape[1] + 2 * f, shape[0] + 2 * f), interpolation=cv2.INTER_CUBIC)
        out += np.float32(s**beta) * up[: shape[0], : shape[1]]
    out /= out.std() + 1e-12
    return out


def _soft_clip(v: np.ndarray, limit: float) -> np.ndarray:
    """Smoothly limit v ≥ 0 to below ``limit`` (identity for v ≪ limit)."""
    return (limit * np.tanh(v / limit)).astype(np.float32)
