"""Camera renderer: pinhole with OpenCV distortion, ray cast against the world's height field.

Per frame: rays through a coarse pixel grid (every ``RAYCAST_STEP`` px, undistorted with
``cv2.undistortPoints``) are marched from the nearest possible surface level to the farthest
and the first crossing is refined by the secant method (so keels occlude what is behind
them); the ray length is interpolated bilinearly to every pixel and the hit point recomputed
on the pixel's own ray. Image formation: reflectance (averaged over the pixel footprint) ×
Lambert shading from a lamp beside the lens with a cone beam pattern (uneven lighting) ×
inverse-square spreading × attenuation ``exp(−c (d_lamp + d_cam))``, plus backscatter
``b (1 − exp(−c d_cam))`` in the lit water; auto-exposure (smoothed over frames), shot and
read noise, uint8. Frames are rendered at the true pose of their timestamp.
"""

from __future__ import annotations

import cv2
import numpy as np

from uwfuse.geometry import make_T
from uwfuse.sim.config import CAMERA_DOWN_R, CAMERA_UP_R, SimConfig, camera_forward_r
from uwfuse.sim.world import World

#: ray casting runs on a grid this many px apart, bilinear in between
RAYCAST_STEP = 6


def camera_T_body_sensor(cfg: SimConfig) -> np.ndarray:
    """4×4 pose of the camera optical frame in the body frame."""
    c = cfg.camera
    mount = c.mount if c.mount != "auto" else ("up" if cfg.surface == "ice" else "down")
    if c.R_body_sensor is not None:
        R = np.asarray(c.R_body_sensor, float)
    elif mount == "forward":
        R = camera_forward_r(c.forward_tilt_deg, cfg.surface)
    else:
        R = np.asarray(CAMERA_UP_R if mount == "up" else CAMERA_DOWN_R, float)
    return make_T(R, np.asarray(c.t_body_sensor_m, float))


def camera_matrix(cfg: SimConfig) -> np.ndarray:
    fx, fy, cx, cy = cfg.camera.intrinsics()
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def _unit_rays(K: np.ndarray, D: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Unit ray directions (N, 3) in the optical frame for pixel coordinates u, v."""
    pts = np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
    n = cv2.undistortPoints(pts, K, D, None, None, None, crit).reshape(-1, 2)
    r = np.concatenate([n, np.ones((len(n), 1))], axis=1)
    return r / np.linalg.norm(r, axis=1, keepdims=True)


class CameraRenderer:
    """Renders grayscale uint8 frames of the world from body poses."""

    def __init__(self, cfg: SimConfig, world: World):
        self.cfg = cfg
        c = cfg.camera
        self.world = world
        self.W, self.H = c.width, c.height
        self.K = camera_matrix(cfg)
        self.D = np.asarray(c.distortion, float)
        self.T_bs = camera_T_body_sensor(cfg)
        self.fx = float(self.K[0, 0])
        step = RAYCAST_STEP
        wc = int(np.ceil((self.W - 1) / step)) + 1
        hc = int(np.ceil((self.H - 1) / step)) + 1
        uc = np.linspace(0, self.W - 1, wc)
        vc = np.linspace(0, self.H - 1, hc)
        Uc, Vc = np.meshgrid(uc, vc)
        self.coarse_shape = (hc, wc)
        self.rays_coarse = _unit_rays(self.K, self.D, Uc, Vc)  # (hc*wc, 3)
        u = np.arange(self.W, dtype=np.float32)
        v = np.arange(self.H, dtype=np.float32)
        self.map_u = np.broadcast_to(u / (self.W - 1) * (wc - 1), (self.H, self.W)).astype(
            np.float32
        )
        self.map_v = np.broadcast_to(
            (v / (self.H - 1) * (hc - 1))[:, None], (self.H, self.W)
        ).astype(np.float32)
        U, V = np.meshgrid(u, v)
        rays = _unit_rays(self.K, self.D, U, V).astype(np.float32)
        self.rays = [rays[:, i].reshape(self.H, self.W).copy() for i in range(3)]
        self.cos_axis = self.rays[2]
        self.cone_k = np.float32(1.0 + 3.0 * c.vignetting)
        self.cos_axis_k = self.cos_axis**self.cone_k  # backscatter beam pattern, per pixel
        self.log_gain: float | None = None
        s = world.sign
        Z = world.Z
        self.z_near = float(Z.max() if s > 0 else Z.min())
        self.z_far = float(Z.min() if s > 0 else Z.max())

    def raycast_coarse(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Distance along unit rays d (N, 3) from o to the first surface hit (inf: none)."""
        w = self.world
        s = w.sign
        dz = d[:, 2]
        toward = (dz * -s) > 1e-3  # ice: rays going up (dz < 0)
        dzs = np.where(toward, dz, -s * 1e-3)
        t_near = np.maximum((self.z_near - o[2]) / dzs, 0.0)
        t_far = np.maximum((self.z_far - o[2]) / dzs, t_near + 1e-3)
        t_far = np.minimum(t_far, 80.0)
        n_steps = 32
        f32 = np.float32
        ts = (
            t_near[None, :] + (t_far - t_near)[None, :] * np.linspace(0, 1, n_steps)[:, None]
        ).astype(f32)
        d32 = d.astype(f32)
        px = f32(o[0]) + ts * d32[None, :, 0]
        py = f32(o[1]) + ts * d32[None, :, 1]
        pz = f32(o[2]) + ts * d32[None, :, 2]
        zs = w.height(px, py)
        g = s * (pz - zs)  # < 0 in water (ice: point below the surface → pz > zs → ...)
        # ice (s=1): water is at larger z than the surface: pz > zs ⇒ g > 0 in water
        inside = g <= 0
        first = np.argmax(inside, axis=0)
        hit = inside[first, np.arange(len(first))] & toward
        i1 = np.maximum(first, 1)
        i0 = i1 - 1
        cols = np.arange(len(first))
        ta, tb = ts[i0, cols], ts[i1, cols]
        ga, gb = g[i0, cols], g[i1, cols]
        for _ in range(4):  # secant / regula falsi refinement
            tm = ta + (tb - ta) * ga / np.where(np.abs(ga - gb) > 1e-9, ga - gb, 1e-9)
            tm = np.clip(tm, np.minimum(ta, tb), np.maximum(ta, tb))
            pm = o[None, :] + tm[:, None] * d
            zm = w.height(pm[:, 0].astype(np.float32), pm[:, 1].astype(np.float32))
            gm = s * (pm[:, 2] - zm)
            left = gm > 0
            ta = np.where(left, tm, ta)
            ga = np.where(left, gm, ga)
            tb = np.where(left, tb, tm)
            gb = np.where(left, gb, gm)
        t_hit = np.where(np.abs(ga) < np.abs(gb), ta, tb)
        t_hit = np.where(first == 0, t_near, t_hit)
        return np.where(hit, t_hit, np.inf)

    def signal(self, T_wb: np.ndarray, degrade: str | None = None) -> tuple[np.ndarray, float]:
        """Noise-free irradiance S (H, W) float32 at body pose ``T_wb`` (4×4) and the frame's
        auto-exposure target (log gain). ``degrade``: None, ``"turbid"``, ``"dark"``.

        Depends on nothing but the pose, so frames can be rendered in any order or process;
        the exposure state that links consecutive frames is applied by :meth:`finish`.
        """
        c = self.cfg.camera
        T_wc = T_wb @ self.T_bs
        R = T_wc[:3, :3].astype(np.float32)
        o = T_wc[:3, 3]
        d_coarse = self.rays_coarse @ T_wc[:3, :3].T
        t_c = self.raycast_coarse(o, d_coarse)
        valid_c = np.isfinite(t_c)
        t_c = np.where(valid_c, t_c, 60.0).astype(np.float32).reshape(self.coarse_shape)
        t = cv2.remap(
            t_c, self.map_u, self.map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        rx, ry, rz = self.rays
        X, Y, Zp = (self._world_coord(R[i], float(o[i]), t, rx, ry, rz) for i in range(3))
        (nx, ny, nz), gain, feat = self.world.normal_and_extras(X, Y)
        footprint = t / np.float32(self.fx)
        refl = self.world.reflectance(X, Y, footprint, gain=gain, feat=feat, z=Zp)
        del footprint, gain, feat
        atten = c.attenuation_per_m
        back = c.backscatter
        lamp = 1.0
        if degrade == "turbid":
            atten, back, lamp = 1.6, back * 3.0, 0.5
        elif degrade == "dark":
            lamp = 0.01
        L = o + T_wc[:3, :3] @ np.asarray(c.light_offset_m, float)
        # in-place float32 arithmetic, same operations in the same order as the plain
        # expressions in the comments (bit-identical frames, fewer temporaries)
        lx = np.subtract(np.float32(L[0]), X, out=X)  # lx = L[0] - X
        ly = np.subtract(np.float32(L[1]), Y, out=Y)
        lz = np.subtract(np.float32(L[2]), Zp, out=Zp)
        # dl = sqrt(lx² + ly² + lz²) + 1e-3
        dl = lx * lx
        dl += ly * ly
        dl += lz * lz
        np.sqrt(dl, out=dl)
        dl += np.float32(1e-3)
        # cos_i = max((nx lx + ny ly + nz lz) / dl, 0)
        cos_i = np.multiply(nx, lx, out=nx)
        cos_i += np.multiply(ny, ly, out=ny)
        cos_i += np.multiply(nz, lz, out=nz)
        cos_i /= dl
        np.maximum(cos_i, 0.0, out=cos_i)
        axis = T_wc[:3, 2].astype(np.float32)
        # cos_lamp = max(−(a0 lx + a1 ly + a2 lz) / dl, 0)
        cos_lamp = np.multiply(axis[0], lx, out=lx)
        cos_lamp += np.multiply(axis[1], ly, out=ly)
        cos_lamp += np.multiply(axis[2], lz, out=lz)
        np.negative(cos_lamp, out=cos_lamp)
        cos_lamp /= dl
        np.maximum(cos_lamp, 0.0, out=cos_lamp)
        k = self.cone_k
        cone = cos_lamp**k  # (``**``: numpy's own fast paths for special exponents)
        # sig = refl cos_i cone / dl² exp(−atten (dl + t))
        sig = np.multiply(refl, cos_i, out=refl)
        sig *= cone
        dl2 = np.multiply(dl, dl, out=cone)
        sig /= dl2
        e = np.add(dl, t, out=dl)
        e *= np.float32(-atten)
        np.exp(e, out=e)
        sig *= e
        # backsc = back·0.02 · cos_axis^k · (1 − exp(−atten t))
        backsc = np.multiply(np.float32(back * 0.02), self.cos_axis_k, out=cos_i)
        et = np.multiply(np.float32(-atten), t, out=t)
        np.exp(et, out=et)
        np.subtract(1.0, et, out=et)
        backsc *= et
        # S = lamp (4 sig + backsc)
        sig *= np.float32(4.0)
        sig += backsc
        S = np.multiply(np.float32(lamp), sig, out=sig)
        # auto-exposure target: mean → target_mean, 99.5th percentile ≤ 240
        sub = S[::4, ::4]
        m = float(np.mean(sub)) + 1e-12
        p99 = float(np.percentile(sub, 99.5)) + 1e-12
        lg = min(np.log(c.target_mean / m), np.log(240.0 / p99))
        return S, lg

    @staticmethod
    def _world_coord(Ri, oi, t, rx, ry, rz) -> np.ndarray:
        """o_i + t (R_i0 rx + R_i1 ry + R_i2 rz), float32, evaluated left to right."""
        d = Ri[0] * rx
        d += Ri[1] * ry
        d += Ri[2] * rz
        d *= t
        return np.add(np.float32(oi), d, out=d)

    @staticmethod
    def next_gain(prev: float | None, lg: float) -> float:
        """Auto-exposure state (log gain) after a frame with target ``lg``: smoothed over
        frames (0.7 / 0.3), limited to gains 1 … 1e8."""
        g = lg if prev is None else 0.7 * prev + 0.3 * lg
        return float(np.clip(g, np.log(1.0), np.log(1e8)))

    def finish(self, S: np.ndarray, log_gain: float, rng: np.random.Generator) -> np.ndarray:
        """Expose irradiance ``S`` with gain ``exp(log_gain)``, add shot and read noise, uint8."""
        c = self.cfg.camera
        img = S * np.float32(np.exp(log_gain))
        noise = rng.standard_normal(img.shape, dtype=np.float32)
        # img + noise · sqrt(read² + shot · max(img, 0))
        var = np.maximum(img, 0)
        var *= np.float32(c.shot_noise)
        np.add(np.float32(c.read_noise**2), var, out=var)
        np.sqrt(var, out=var)
        noise *= var
        img += noise
        img += np.float32(0.5)
        np.clip(img, 0, 255, out=img)
        return img.astype(np.uint8)
