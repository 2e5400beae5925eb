"""The vehicle's own navigation sensors in the simulator: pressure depth and a MEMS AHRS.

Each sensor samples the ground-truth path at its own rate from the mission start and draws
its noise from its own seeded generator (``default_rng([seed, 20])`` depth,
``default_rng([seed, 21])`` AHRS), so the camera and sonar of a seed are the same with or
without them. Classes and numbers: :class:`~uwfuse.sim.config.DepthSensorConfig`,
:class:`~uwfuse.sim.config.AhrsConfig`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from uwfuse.io.nav_inputs import AttitudeSamples, DepthSamples, NavInputs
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


def nav_samples(cfg: SimConfig, path: VehiclePath) -> NavInputs:
    """Every navigation sensor's samples of the mission (None for a sensor that is off)."""
    return NavInputs(depth_samples(cfg, path), ahrs_samples(cfg, path))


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
        self.events = sorted(ev)
        self.k = 0
        a = cfg.ahrs
        var_rp = np.radians(a.noise_deg) ** 2 + np.radians(a.bias_deg) ** 2
        var_y = np.radians(a.heading_noise_deg) ** 2 if a.heading else NO_HEADING_VAR
        self.att_cov = [var_rp, 0.0, 0.0, 0.0, var_rp, 0.0, 0.0, 0.0, var_y]

    def flush(self, until_ns: int | None = None) -> None:
        """Write every pending message stamped before ``until_ns`` (None: all)."""
        from uwfuse.geometry import matrix_to_quat_wxyz_batch, rpy_to_matrix_batch
        from uwfuse.io.nav_messages import enu_flu_from_ned_frd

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
            a = self.nav.attitude
            assert a is not None
            yaw = 0.0 if a.yaw_rad is None else float(a.yaw_rad[i])
            R = rpy_to_matrix_batch(np.array([[a.roll_rad[i], a.pitch_rad[i], yaw]]))
            q = matrix_to_quat_wxyz_batch(enu_flu_from_ned_frd(R))[0]
            self.mcap.write_imu(t_ns, q, self.att_cov)
