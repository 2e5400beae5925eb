"""ROS 2 navigation messages → :mod:`uwfuse.io.nav_inputs` records, frames converted here.

- depth: ``sensor_msgs/msg/FluidPressure`` (absolute pressure, Pa): depth =
  (p − ``[input.nav] surface_pressure_pa``) / (``water_density_kg_m3`` · ``gravity_mps2``),
  m positive down; ``variance`` (Pa², 0 = unknown) gives σ = √variance / (ρ g).
- attitude: ``sensor_msgs/msg/Imu`` ``orientation``. REP 103 writes it as the body FLU
  (x forward, y left, z up) in a world ENU frame; uwfuse's frames are body FRD in world NED:
  ``R_ned_frd = A · R_enu_flu · B`` with ``A`` = R_ned_enu (x↔y, z → −z) and ``B`` =
  R_flu_frd = diag(1, −1, −1). A ``header.frame_id`` ending ``_ned`` or ``_frd`` is taken as
  NED/FRD already (``[input.nav] imu_frames`` overrides). ``orientation_covariance[0] = −1``
  (no orientation) drops the message; a heading variance (element 8) ≥
  :data:`NO_HEADING_VAR` rad² means no usable heading (a MEMS AHRS near the poles).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from uwfuse.io.nav_inputs import AttitudeSamples, DepthSamples
from uwfuse.io.ros_messages import MALFORMED, stamp_ns

FLUID_PRESSURE = "sensor_msgs/msg/FluidPressure"
IMU = "sensor_msgs/msg/Imu"

#: heading variance (rad²) at or above which an Imu orientation carries no heading
NO_HEADING_VAR = 1.0
#: R_ned_enu: NED axes from ENU (north = y_enu, east = x_enu, down = −z_enu); its own inverse
R_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: R_flu_frd: FLU body axes from FRD; its own inverse
R_FLU_FRD = np.diag([1.0, -1.0, -1.0])


def ned_frd_from_enu_flu(R_enu_flu: np.ndarray) -> np.ndarray:
    """(N, 3, 3) orientations of an FLU body in ENU → of the FRD body in NED."""
    return R_NED_ENU @ np.asarray(R_enu_flu, float) @ R_FLU_FRD


def enu_flu_from_ned_frd(R_ned_frd: np.ndarray) -> np.ndarray:
    """The inverse of :func:`ned_frd_from_enu_flu` (both factors are their own inverses)."""
    return R_NED_ENU @ np.asarray(R_ned_frd, float) @ R_FLU_FRD


def depth_from_pressures(
    items: Iterable[tuple[int, Any]], density: float, surface_pa: float, gravity: float
) -> DepthSamples | None:
    """(log_time, FluidPressure) → depths in stamp order; malformed or non-finite messages
    are left out. σ per sample where every message has a variance > 0, else None."""
    t, d, var = [], [], []
    for log_t, m in items:
        try:
            row = (stamp_ns(m, log_t), float(m.fluid_pressure), float(m.variance))
        except MALFORMED:
            continue
        if not np.isfinite(row[1:]).all():
            continue
        t.append(row[0])
        d.append((row[1] - surface_pa) / (density * gravity))
        var.append(row[2])
    if not t:
        return None
    order = np.argsort(np.asarray(t), kind="stable")
    v = np.asarray(var)[order]
    sigma = np.sqrt(v) / (density * gravity) if (v > 0).all() else None
    t_ns = np.asarray(t, dtype=np.int64)[order]
    keep = np.concatenate([[True], np.diff(t_ns) > 0])  # repeated stamps: the first
    return DepthSamples(
        t_ns[keep], np.asarray(d)[order][keep], None if sigma is None else sigma[keep]
    )


def attitude_from_imu(
    items: Iterable[tuple[int, Any]], frames: str = "auto"
) -> AttitudeSamples | None:
    """(log_time, Imu) → roll, pitch (and heading where it has one) of the FRD body in NED.
    ``frames``: "auto" (by ``header.frame_id``, see the module doc), "enu_flu" or "ned_frd"."""
    from uwfuse.geometry import matrix_to_rpy_batch, quat_wxyz_to_matrix_batch

    t, q, ned, heading = [], [], [], []
    for log_t, m in items:
        try:
            o, cov = m.orientation, list(m.orientation_covariance)
            row = (stamp_ns(m, log_t), (o.w, o.x, o.y, o.z))
            qv = np.asarray(row[1], dtype=float)
            fid = str(m.header.frame_id).lower()
        except MALFORMED:
            continue
        if len(cov) == 9 and cov[0] == -1:
            continue  # no orientation estimate (REP 145)
        if not np.isfinite(qv).all() or not np.linalg.norm(qv) > 1e-9:
            continue
        t.append(row[0])
        q.append(qv / np.linalg.norm(qv))
        ned.append(frames == "ned_frd" or (frames == "auto" and fid.endswith(("_ned", "_frd"))))
        heading.append(len(cov) == 9 and 0 <= cov[8] < NO_HEADING_VAR)
    if not t:
        return None
    R = quat_wxyz_to_matrix_batch(np.asarray(q))
    flu = ~np.asarray(ned, dtype=bool)
    R[flu] = ned_frd_from_enu_flu(R[flu])
    rpy = matrix_to_rpy_batch(R)
    order = np.argsort(np.asarray(t), kind="stable")
    t_ns = np.asarray(t, dtype=np.int64)[order]
    keep = np.concatenate([[True], np.diff(t_ns) > 0])
    rpy = rpy[order][keep]
    has = np.asarray(heading, dtype=bool)[order][keep]
    yaw = np.where(has, rpy[:, 2], np.nan) if has.any() else None
    return AttitudeSamples(t_ns[keep], rpy[:, 0], rpy[:, 1], yaw)
