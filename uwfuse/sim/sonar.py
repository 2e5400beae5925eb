"""Forward-looking sonar renderer (BlueView P900-45 class): polar images, rows = range bins.

Geometry (sonar frame: x along the fan's centre beam, y starboard, z down; the frame is
pitched toward the surface by ``tilt_deg``): the returns of the beam at bearing b come from
the half-plane of constant bearing, spanned by the horizontal fan direction
a = (cos b, sin b, 0) and the "toward the surface" axis n = (0, 0, ∓1). For each beam the
surface is sampled along a at ``SAMPLES_PER_M``; at each horizontal distance u the height w
of the surface in that half-plane is solved by fixed-point iteration (the world is a height
field), giving slant range r = √(u² + w²) and elevation e = atan2(w, u). A sample is
visible if no nearer sample has a smaller elevation (running minimum: keels cast shadows).

Intensity: backscatter σ = reflectance · cos²(incidence) (Lambert) of each visible sample,
weighted by the two-way elevation beam pattern (Gaussian, full width at half maximum =
``vertical_aperture_deg``), the sampled area u·Δb·Δu and spreading 1/r⁴ with a fixed
30 log r time-varied gain; accumulated into range bins (linear split between neighbours),
blurred across beams by the horizontal beam width and along range by the pulse; per-ping
gamma speckle (``speckle_looks``) and an additive exponential noise floor rising with range;
log-compressed into the ``display_*_db`` window, uint8 (or uint16). A dropout ping is the
noise floor alone (raised by 6 dB).

With ``speckle_model = "scene"`` the samples' amplitudes (√energy times the complex amplitude of
the surface's point scatterers with their two-way propagation phase, :meth:`World.scatterers`)
are summed coherently, through the amplitude beam pattern and pulse, and the intensity is the
squared magnitude: the speckle is then the surface's, shared by pings from one pose, carried
by a turn and decorrelated by a move as a real sonar's is; the per-ping gamma comes on top.
"""

from __future__ import annotations

import cv2
import numpy as np

from uwfuse.geometry import make_T, rot_y
from uwfuse.sim.config import SimConfig
from uwfuse.sim.world import World

#: surface samples per metre along each beam (``sim.sonar.scene_speckle_cell_m`` must be at
#: least two of them: 0.08 m)
SAMPLES_PER_M = 25.0
#: beams rendered per output beam
BEAM_SUPERSAMPLE = 1


def sonar_T_body_sensor(cfg: SimConfig) -> np.ndarray:
    """4×4 pose of the sonar frame (tilted toward the surface) in the body frame."""
    s = cfg.sonar
    tilt = np.radians(s.tilt_deg) * (1.0 if cfg.surface == "ice" else -1.0)
    return make_T(rot_y(tilt), np.asarray(s.t_body_sensor_m, float))


class SonarRenderer:
    """Renders polar sonar pings (n_ranges × n_beams) of the world from body poses."""

    def __init__(self, cfg: SimConfig, world: World):
        self.cfg = cfg
        s = cfg.sonar
        self.world = world
        self.T_bs = sonar_T_body_sensor(cfg)
        self.ranges = s.ranges()
        self.bearings = s.bearings()
        self.n_beams, self.n_ranges = s.n_beams, s.n_ranges
        ss = BEAM_SUPERSAMPLE
        db = (self.bearings[1] - self.bearings[0]) / ss
        self.render_bearings = self.bearings[0] + db * (np.arange(self.n_beams * ss) - (ss - 1) / 2)
        self.ss = ss
        self.u = np.arange(0.3, s.range_max_m + 0.5 / SAMPLES_PER_M, 1.0 / SAMPLES_PER_M)
        self.du = 1.0 / SAMPLES_PER_M
        self.dbear = abs(db)
        self.sigma_e = np.radians(s.vertical_aperture_deg) / 2.3548
        self.dr = (s.range_max_m - s.range_min_m) / (s.n_ranges - 1)
        self.sign = world.sign
        self.norm: float | None = None
        # azimuth blur: Gaussian σ in render-beam units from the horizontal beam width
        self.sigma_beam = np.radians(s.azimuth_beamwidth_deg) / 2.3548 / self.dbear
        rr = self.ranges.astype(np.float32)
        self.noise_mean = (
            10.0 ** ((s.noise_floor_db + s.noise_floor_db_per_m * (rr - 10.0)) / 10.0)
        ).astype(np.float32)[:, None]

    def _surface_samples(self, T_ws: np.ndarray):
        """Slant range r (n_render_beams, n_u) of the surface samples in each beam's half-plane,
        and their echo energy, as (energy,), or as the (real, imaginary) parts of their complex
        amplitude where the speckle is the scene's (``speckle_model = "scene"``)."""
        w = self.world
        R = T_ws[:3, :3]
        o = T_ws[:3, 3]
        cb, sb = np.cos(self.render_bearings), np.sin(self.render_bearings)
        A = (R[:, 0][:, None] * cb[None, :] + R[:, 1][:, None] * sb[None, :]).T  # (nb, 3)
        N = -self.sign * R[:, 2]  # toward the surface, world
        u = self.u[None, :].astype(np.float32)
        Ax, Ay, Az = (A[:, i][:, None].astype(np.float32) for i in range(3))
        bx = np.float32(o[0]) + u * Ax
        by = np.float32(o[1]) + u * Ay
        bz = np.float32(o[2]) + u * Az
        Nz = np.float32(N[2])
        wv = (np.float32(w.base_z) - bz) / Nz
        for _ in range(4):
            px = bx + wv * np.float32(N[0])
            py = by + wv * np.float32(N[1])
            wv = (w.height(px, py) - bz) / Nz
        px = bx + wv * np.float32(N[0])
        py = by + wv * np.float32(N[1])
        pz = bz + wv * Nz
        r = np.sqrt(u * u + wv * wv)
        e = np.arctan2(wv, u)
        visible = e <= np.minimum.accumulate(e, axis=1) + 1e-6
        (nx, ny, nz), gain, feat = w.normal_and_extras(px, py)
        # incidence: between the normal and the direction back to the sonar
        vx, vy, vz = np.float32(o[0]) - px, np.float32(o[1]) - py, np.float32(o[2]) - pz
        cos_i = np.maximum((nx * vx + ny * vy + nz * vz) / np.maximum(r, 1e-3), 0.0)
        footprint = np.maximum(r * np.float32(self.dbear * self.ss), np.float32(self.dr))
        refl = w.reflectance(
            px, py, footprint, contrast=float(w.contrast) * 1.6, gain=gain, feat=feat, z=pz
        )
        # elevation relative to the fan centre (the sonar frame is already tilted: e is in it)
        pattern = np.exp(-((e / np.float32(self.sigma_e)) ** 2))  # two-way Gaussian
        area = u * np.float32(self.dbear * self.du)
        energy = refl * cos_i * cos_i * pattern * area / (r**4) * r**3
        energy = np.where(visible & (r >= self.ranges[0]) & (r <= self.ranges[-1]), energy, 0.0)
        if self.cfg.sonar.speckle_model == "scene":  # amplitudes of the surface's scatterers
            s = self.cfg.sonar
            c_re, c_im = w.scatterers(
                px, py, s.scene_speckle_cell_m, o, s.sound_speed_mps / s.frequency_hz
            )
            amp = np.sqrt(energy)
            return r, (amp * c_re, amp * c_im)
        return r, (energy,)

    def _echo(self, T_wb: np.ndarray) -> np.ndarray:
        """Noise-free echo image (n_ranges, n_beams) float32 before normalisation."""
        nbr = len(self.render_bearings)
        T_ws = T_wb @ self.T_bs
        r, parts = self._surface_samples(T_ws)
        f = (r - np.float32(self.ranges[0])) / np.float32(self.dr)
        i0 = np.floor(f).astype(np.int64)
        frac = (f - i0).astype(np.float32)
        i0 = np.clip(i0, 0, self.n_ranges - 2)
        beam = np.broadcast_to(np.arange(nbr)[:, None], r.shape)
        flat = (i0 * nbr + beam).ravel()
        n = self.n_ranges * nbr
        # energies add (the per-ping speckle comes later); amplitudes add coherently, through
        # the amplitude beam pattern and pulse (σ √2 those of the intensity)
        k = 1.0 if len(parts) == 1 else float(np.sqrt(2.0))
        binned = []
        for v in parts:
            img = np.bincount(flat, (v * (1 - frac)).ravel(), minlength=n)
            img += np.bincount(flat + nbr, (v * frac).ravel(), minlength=n)
            img = img.reshape(self.n_ranges, nbr).astype(np.float32)
            binned.append(
                cv2.GaussianBlur(img, (0, 0), sigmaX=k * float(self.sigma_beam), sigmaY=k * 0.8)
            )
        img = binned[0] if len(binned) == 1 else binned[0] ** 2 + binned[1] ** 2
        if self.ss > 1:
            img = img.reshape(self.n_ranges, self.n_beams, self.ss).mean(axis=2)
        return img

    def _set_norm(self, img: np.ndarray) -> None:
        pos = img[img > 0]
        self.norm = float(np.median(pos)) if len(pos) else 1.0

    def calibrate(self, T_wb: np.ndarray) -> None:
        """Fix the intensity normalisation (median echo of the ping at ``T_wb``) unless set;
        the mission calibrates on its first ping, so every process renders the same pings."""
        if self.norm is None:
            self._set_norm(self._echo(T_wb))

    def render(
        self, T_wb: np.ndarray, rng: np.random.Generator, dropout: bool = False
    ) -> np.ndarray:
        """One ping at body pose ``T_wb``; ``dropout``: noise only. The first ping rendered
        fixes the normalisation (see :meth:`calibrate`)."""
        s = self.cfg.sonar
        if not dropout or self.norm is None:
            img = self._echo(T_wb)
            if self.norm is None:
                self._set_norm(img)
            img = img / np.float32(self.norm)
        if dropout:
            img = np.zeros((self.n_ranges, self.n_beams), np.float32)
        speckle = rng.gamma(s.speckle_looks, 1.0 / s.speckle_looks, img.shape).astype(np.float32)
        noise = rng.exponential(1.0, img.shape).astype(np.float32) * self.noise_mean
        if dropout:
            noise *= np.float32(4.0)
        inten = img * speckle + noise
        db = 10.0 * np.log10(np.maximum(inten, 1e-12))
        lo, hi = s.display_min_db, s.display_max_db
        full = 255.0 if s.dtype == "uint8" else 65535.0
        out = np.clip((db - lo) / (hi - lo), 0.0, 1.0) * full
        return (out + 0.5).astype(np.uint8 if s.dtype == "uint8" else np.uint16)
