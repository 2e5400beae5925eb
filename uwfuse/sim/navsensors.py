"""The vehicle's own navigation in the simulator: pressure depth, a MEMS AHRS, a DVL and
the INS solution dead-reckoned from them.

Each sensor samples the ground-truth path at its own rate from the mission start and draws
its noise from its own seeded generator (``default_rng([seed, 20])`` depth,
``default_rng([seed, 21])`` AHRS, ``[seed, 22]`` DVL), so the camera and sonar of a seed are
the same with or without them. Classes and numbers: :class:`~uwfuse.sim.config.DepthSensorConfig`,
:class:`~uwfuse.sim.config.AhrsConfig`, :class:`~uwfuse.sim.config.DvlConfig`,
:class:`~uwfuse.sim.config.InsConfig`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from uwfuse.io.nav_inputs import (
    AttitudeSamples,
    DepthSamples,
    DvlSamples,
    InsSamples,
    NavInputs,
)
from uwfuse.sim.config import SimConfig
from uwfuse.sim.vehicle import VehiclePath

#: heading variance written to an Imu orientation without heading, rad² (≥ the reader's
#: ``NO_HEADING_VAR``: no usable heading)
NO_HEADING_VAR = 1e6


def _times(cfg: SimConfig, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(t_rel s, t_ns) of a sensor sampling at ``rate_hz`` from the mission start."""
    n = int(np.floor(cfg.duration_s * rate_hz + 1e-9))
    t_rel = np.arange(n) / rate_hz
    start = int(round(cfg.start_time_s * 1e9))
    return t_rel, start + np.round(t_rel * 1e9).astype(np.int64)


def gauss_markov(rng: np.random.Generator, n: int, sigma: float, dt: float, tau: float):
    """(n,) first-order Gauss–Markov process, stationary σ ``sigma``, correlation ``tau`` s."""
    a = np.exp(-dt / tau)
    w = rng.standard_normal(n) * sigma
    out = np.empty(n)
    if n:
        out[0] = w[0]
    for k in range(1, n):
        out[k] = a * out[k - 1] + np.sqrt(1.0 - a * a) * w[k]
    return out


def depth_samples(cfg: SimConfig, path: VehiclePath) -> DepthSamples | None:
    """Depth of the body origin with the sensor's noise (None: the sensor is off)."""
    c = cfg.depth
    if not c.enabled:
        return None
    t_rel, t_ns = _times(cfg, c.rate_hz)
    rng = np.random.default_rng([cfg.seed, 20])
    sigma = c.noise_fs * c.full_scale_m
    z = path.pose(t_rel)[0][:, 2] if len(t_rel) else np.zeros(0)
    d = z + c.offset_m + sigma * rng.standard_normal(len(t_rel))
    return DepthSamples(t_ns, d, np.full(len(t_rel), sigma))


def ahrs_samples(cfg: SimConfig, path: VehiclePath) -> AttitudeSamples | None:
    """Roll, pitch (and heading if on) with the AHRS's noise and bias (None: off)."""
    c = cfg.ahrs
    if not c.enabled:
        return None
    t_rel, t_ns = _times(cfg, c.rate_hz)
    n = len(t_rel)
    rng = np.random.default_rng([cfg.seed, 21])
    dt = 1.0 / c.rate_hz
    rpy = path.pose(t_rel)[1] if n else np.zeros((0, 3))
    noise, bias = np.radians(c.noise_deg), np.radians(c.bias_deg)
    roll = rpy[:, 0] + noise * rng.standard_normal(n)
    roll += gauss_markov(rng, n, bias, dt, c.bias_time_s)
    pitch = rpy[:, 1] + noise * rng.standard_normal(n)
    pitch += gauss_markov(rng, n, bias, dt, c.bias_time_s)
    yaw = None
    if c.heading:
        drift = np.radians(c.heading_drift_deg_per_h) / 3600.0 * t_rel
        y = rpy[:, 2] + drift + np.radians(c.heading_noise_deg) * rng.standard_normal(n)
        yaw = np.arctan2(np.sin(y), np.cos(y))
    return AttitudeSamples(t_ns, roll, pitch, yaw)


def body_velocity(path: VehiclePath, t_rel: np.ndarray, h: float = 1e-3) -> np.ndarray:
    """(N, 3) velocity of the body origin in the body frame (FRD), m/s (central difference
    of the path over ±``h`` s)."""
    from uwfuse.geometry import rpy_to_matrix_batch

    if not len(t_rel):
        return np.zeros((0, 3))
    v_w = (path.pose(t_rel + h)[0] - path.pose(t_rel - h)[0]) / (2 * h)
    R = rpy_to_matrix_batch(path.pose(t_rel)[1])
    return np.einsum("nji,nj->ni", R, v_w)


def dvl_samples(cfg: SimConfig, path: VehiclePath, surface_z=None, windows=()) -> DvlSamples | None:
    """Body velocity with the DVL's scale error and noise; ``valid`` False where the range
    to the surface (``surface_z(x, y)`` world z, m; None: always in range) exceeds
    ``range_m`` or in a ``dvl`` outage window (None: the DVL is off)."""
    c = cfg.dvl
    if not c.enabled:
        return None
    t_rel, t_ns = _times(cfg, c.rate_hz)
    rng = np.random.default_rng([cfg.seed, 22])
    v = body_velocity(path, t_rel) * (1.0 + c.scale_error)
    v = v + c.noise_mps * rng.standard_normal(v.shape)
    valid = np.ones(len(t_rel), dtype=bool)
    if surface_z is not None and len(t_rel):
        p = path.pose(t_rel)[0]
        valid &= np.abs(p[:, 2] - surface_z(p[:, 0], p[:, 1])) <= c.range_m
    for w in windows:
        if w.sensor == "dvl":
            valid &= ~((t_rel >= w.start_s) & (t_rel < w.end_s))
    return DvlSamples(t_ns, v, valid)


def ins_solution(
    cfg: SimConfig, path: VehiclePath, dvl: DvlSamples | None, ahrs: AttitudeSamples | None,
    depth: DepthSamples | None,
) -> InsSamples | None:  # fmt: skip
    """The vehicle's dead-reckoned solution at ``ins.rate_hz`` (None: off or no DVL): from
    the true start pose, p += R(roll, pitch, yaw) · v Δt with v the latest locked DVL sample
    (held through an outage; zero before the first), roll and pitch the AHRS's (the truth
    where it is off), yaw the true one plus the gyro bias integrated; z the depth sensor's
    where it is on."""
    from uwfuse.geometry import rpy_to_matrix_batch

    c = cfg.ins
    if not c.enabled or dvl is None:
        return None
    t_rel, t_ns = _times(cfg, c.rate_hz)
    n = len(t_rel)
    if n == 0:
        return None
    dt = 1.0 / c.rate_hz
    p_true, rpy_true = path.pose(t_rel)
    rpy = rpy_true.copy()
    if ahrs is not None and len(ahrs):
        ta = (ahrs.t_ns - t_ns[0]) * 1e-9
        rpy[:, 0] = np.interp(t_rel, ta, ahrs.roll_rad)
        rpy[:, 1] = np.interp(t_rel, ta, ahrs.pitch_rad)
    rpy[:, 2] = rpy[:, 2] + np.radians(c.gyro_bias_deg_per_h) / 3600.0 * t_rel
    rpy[:, 2] = np.arctan2(np.sin(rpy[:, 2]), np.cos(rpy[:, 2]))
    lk = dvl.locked()
    t_dvl = (lk.t_ns - t_ns[0]) * 1e-9
    j = np.searchsorted(t_dvl, t_rel, side="right") - 1
    v = np.zeros((n, 3))
    if len(lk):
        v = np.where((j >= 0)[:, None], lk.v_mps[np.clip(j, 0, len(lk) - 1)], 0.0)
    step = np.einsum("nij,nj->ni", rpy_to_matrix_batch(rpy), v) * dt
    p = p_true[0] + np.vstack([np.zeros(3), np.cumsum(step[:-1], axis=0)])
    if depth is not None and len(depth):
        p[:, 2] = np.interp(t_rel, (depth.t_ns - t_ns[0]) * 1e-9, depth.depth_m)
    return InsSamples(t_ns, p, rpy)


def nav_samples(cfg: SimConfig, path: VehiclePath, surface_z=None, windows=()) -> NavInputs:
    """Every navigation sensor's samples of the mission (None for a sensor that is off)."""
    d, a = depth_samples(cfg, path), ahrs_samples(cfg, path)
    v = dvl_samples(cfg, path, surface_z, windows)
    return NavInputs(d, a, v, ins_solution(cfg, path, v, a, d))


class NavMcapStream:
    """The navigation messages of a mission, written into the MCAP in time order between the
    camera frames and sonar pings: :meth:`flush` writes those stamped before a time."""

    def __init__(self, cfg: SimConfig, nav: NavInputs, mcap: Any):
        self.cfg, self.nav, self.mcap = cfg, nav, mcap
        ev: list[tuple[int, int, int]] = []
        if nav.depth is not None:
            ev += [(int(t), 0, i) for i, t in enumerate(nav.depth.t_ns)]
        if nav.attitude is not None:
            ev += [(int(t), 1, i) for i, t in enumerate(nav.attitude.t_ns)]
        if nav.dvl is not None:
            ev += [(int(t), 2, i) for i, t in enumerate(nav.dvl.t_ns)]
        if nav.ins is not None:
            ev += [(int(t), 3, i) for i, t in enumerate(nav.ins.t_ns)]
        self.events = sorted(ev)
        self.k = 0
        a = cfg.ahrs
        var_rp = np.radians(a.noise_deg) ** 2 + np.radians(a.bias_deg) ** 2
        var_y = np.radians(a.heading_noise_deg) ** 2 if a.heading else NO_HEADING_VAR
        self.att_cov = [var_rp, 0.0, 0.0, 0.0, var_rp, 0.0, 0.0, 0.0, var_y]

    def flush(self, until_ns: int | None = None) -> None:
        """Write every pending message stamped before ``until_ns`` (None: all)."""
        from uwfuse.geometry import matrix_to_quat_wxyz_batch, rpy_to_matrix_batch
        from uwfuse.io.nav_messages import R_FLU_FRD, R_NED_ENU, enu_flu_from_ned_frd

        c = self.cfg.depth
        while self.k < len(self.events) and (until_ns is None or self.events[self.k][0] < until_ns):
            t_ns, kind, i = self.events[self.k]
            self.k += 1
            if kind == 0:
                d = self.nav.depth
                assert d is not None and d.sigma_m is not None
                rho_g = c.water_density_kg_m3 * c.gravity_mps2
                p = c.surface_pressure_pa + rho_g * float(d.depth_m[i])
                self.mcap.write_pressure(t_ns, p, (rho_g * float(d.sigma_m[i])) ** 2)
                continue
            if kind == 2:
                v = self.nav.dvl
                assert v is not None
                ok = bool(v.valid[i])
                v_flu = R_FLU_FRD @ v.v_mps[i] if ok else None
                self.mcap.write_dvl(t_ns, v_flu, self.cfg.dvl.noise_mps**2)
                continue
            if kind == 3:
                s = self.nav.ins
                assert s is not None
                R = rpy_to_matrix_batch(s.rpy_rad[i : i + 1])
                q = matrix_to_quat_wxyz_batch(enu_flu_from_ned_frd(R))[0]
                self.mcap.write_odometry(t_ns, R_NED_ENU @ s.positions_xyz[i], q)
                continue
            a = self.nav.attitude
            assert a is not None
            yaw = 0.0 if a.yaw_rad is None else float(a.yaw_rad[i])
            R = rpy_to_matrix_batch(np.array([[a.roll_rad[i], a.pitch_rad[i], yaw]]))
            q = matrix_to_quat_wxyz_batch(enu_flu_from_ned_frd(R))[0]
            self.mcap.write_imu(t_ns, q, self.att_cov)
