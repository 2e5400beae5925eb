"""Vehicle motion: a smooth 6-DOF survey, evaluated at any time.

Body FRD in world NED (docs/design.md). Heading follows a schedule of straight legs and turns
(raised-cosine yaw rate, lawnmower order right, right, left, left, …); surge speed varies
slowly between the configured limits and slows in turns; a small sway; depth changes
smoothly by a few metres; roll and pitch oscillate a little, roll banks into turns and pitch
follows the depth rate. Position is the exact integral of the velocity on a 200 Hz grid,
interpolated linearly in between (error ≪ 1 mm).
"""

from __future__ import annotations

import numpy as np

from uwfuse.geometry import make_T, rpy_to_matrix_batch
from uwfuse.sim.config import SimConfig


class VehiclePath:
    """Ground-truth pose as a function of time ``t`` (s from the mission start)."""

    DT = 0.005

    def __init__(self, cfg: SimConfig):
        vc = cfg.vehicle
        rng = np.random.default_rng([cfg.seed, 3])
        turns = cfg.scenario == "turns"
        leg = 5.0 if turns else vc.leg_duration_s
        turn_dur = 6.0 if turns else vc.turn_duration_s
        turn_ang = np.radians(150.0 if turns else vc.turn_angle_deg)
        depth_amp = (5.0 if turns else vc.depth_change_m) / 2.0
        depth_period = 20.0 if turns else vc.depth_period_s

        T = cfg.duration_s + 2.0
        t = np.arange(0.0, T + self.DT, self.DT)
        self.t = t
        # yaw rate schedule
        yaw_rate = np.zeros_like(t)
        period = leg + turn_dur
        k = np.floor(t / period)
        tau = t - k * period - leg  # time inside the turn (<0: on a leg)
        in_turn = (tau >= 0) & (tau < turn_dur)
        direction = np.where((k.astype(int) // 2) % 2 == 0, 1.0, -1.0)  # R, R, L, L
        shape = 1.0 - np.cos(2 * np.pi * np.clip(tau, 0, turn_dur) / turn_dur)
        yaw_rate[in_turn] = (direction * turn_ang / turn_dur * shape)[in_turn]
        yaw = np.radians(vc.initial_yaw_deg) + _cumtrapz(yaw_rate, self.DT)

        mid = 0.5 * (vc.speed_min_mps + vc.speed_max_mps)
        half = 0.5 * (vc.speed_max_mps - vc.speed_min_mps)
        ph = rng.uniform(0, 2 * np.pi, 4)
        speed = mid + 0.45 * half * np.sin(2 * np.pi * t / 23.0 + ph[0])
        speed -= 0.35 * half * np.abs(yaw_rate) / (turn_ang / turn_dur * 2 + 1e-9)
        speed = np.clip(speed, vc.speed_min_mps, vc.speed_max_mps)
        sway = vc.sway_amplitude_mps * np.sin(2 * np.pi * t / 11.0 + ph[1])

        vx = speed * np.cos(yaw) - sway * np.sin(yaw)
        vy = speed * np.sin(yaw) + sway * np.cos(yaw)
        x = _cumtrapz(vx, self.DT)
        y = _cumtrapz(vy, self.DT)
        s = 1.0 if cfg.surface == "ice" else -1.0
        base = cfg.world.ice_base_depth_m if s > 0 else cfg.world.seafloor_depth_m
        z0 = base + s * vc.clearance_m
        # depth: smooth excursion away from the surface by up to 2·depth_amp
        z = z0 + s * depth_amp * (1.0 - np.cos(2 * np.pi * t / depth_period))
        zdot = np.gradient(z, self.DT)

        roll = np.radians(vc.roll_amplitude_deg) * np.sin(2 * np.pi * t / vc.roll_period_s + ph[2])
        roll += 0.15 * yaw_rate * speed  # bank into turns (small)
        pitch = np.radians(vc.pitch_amplitude_deg) * np.sin(
            2 * np.pi * t / vc.pitch_period_s + ph[3]
        )
        pitch -= np.arctan2(zdot, np.maximum(speed, 0.1)) * 0.5  # nose down when descending

        self.pos = np.stack([x, y, z], axis=1)
        self.rpy = np.stack([roll, pitch, yaw], axis=1)

    def pose(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Positions (N, 3) NED m and roll/pitch/yaw (N, 3) rad (yaw unwrapped) at times t (s)."""
        t = np.atleast_1d(np.asarray(t, float))
        pos = np.stack([np.interp(t, self.t, self.pos[:, i]) for i in range(3)], axis=1)
        rpy = np.stack([np.interp(t, self.t, self.rpy[:, i]) for i in range(3)], axis=1)
        return pos, rpy

    def T_world_body(self, t: float) -> np.ndarray:
        """4×4 pose of the body in the world at time t (s)."""
        pos, rpy = self.pose(t)
        return make_T(rpy_to_matrix_batch(rpy)[0], pos[0])

    def xy_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.pos[:, :2].min(axis=0), self.pos[:, :2].max(axis=0)

    def z_range(self) -> tuple[float, float]:
        return float(self.pos[:, 2].min()), float(self.pos[:, 2].max())


def _cumtrapz(v: np.ndarray, dt: float) -> np.ndarray:
    out = np.zeros_like(v)
    out[1:] = np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)
    return out
