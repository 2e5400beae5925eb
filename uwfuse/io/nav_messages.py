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
- DVL: ``geometry_msgs/msg/TwistWithCovarianceStamped`` ``twist.twist.linear``, in the axes of
  its ``header.frame_id`` → body FRD by ``R_frd_frame`` from the reader (the transform chain
  from the body frame where the log has one, e.g. a DVL yawed on its mount in /tf_static);
  without a chain, the body's own velocity in FLU (REP 103): ``v_frd = B · v_flu`` (a
  ``frame_id`` ending ``_frd``: FRD already); ``twist.covariance[0] < 0`` or a non-finite
  velocity is a sample without bottom lock (``valid`` 0).
- DVL: ``marine_acoustic_msgs/msg/Dvl`` ``velocity``, in the axes of its ``header.frame_id``
  (z where the DVL points, x forward: a down-looking DVL's frame is FRD, an up-looking one's
  FLU) → body FRD by ``R_frd_frame`` from the reader (:func:`dvl_from_dvl_msgs`); ``valid``
  only for a bottom (ice) track (``velocity_mode`` 1, not water track) with ≥ 3 good beams
  and a finite velocity (``velocity_covar`` −1 is "unknown", not invalid).
- INS: ``nav_msgs/msg/Odometry`` ``pose.pose``, the body FLU in world ENU →
  ``p_ned = A · p_enu`` and ``R_ned_frd`` as for the Imu (a ``header.frame_id`` ending
  ``_ned``: NED/FRD already).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from uwfuse.io.nav_inputs import AttitudeSamples, DepthSamples, DvlSamples, InsSamples
from uwfuse.io.ros_messages import MALFORMED, stamp_ns

FLUID_PRESSURE = "sensor_msgs/msg/FluidPressure"
IMU = "sensor_msgs/msg/Imu"
TWIST_COV = "geometry_msgs/msg/TwistWithCovarianceStamped"
DVL = "marine_acoustic_msgs/msg/Dvl"
ODOMETRY = "nav_msgs/msg/Odometry"

#: heading variance (rad²) at or above which an Imu orientation carries no heading
NO_HEADING_VAR = 1.0
#: ``Dvl.velocity_mode`` of a bottom (here: ice) track; 2 is water track
DVL_MODE_BOTTOM = 1
#: fewest good beams of a 3-D DVL velocity
MIN_GOOD_BEAMS = 3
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


def _first_per_stamp(t: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """(order, keep): stamp order, then the first of repeated stamps."""
    order = np.argsort(np.asarray(t, dtype=np.int64), kind="stable")
    t_ns = np.asarray(t, dtype=np.int64)[order]
    return order, np.concatenate([[True], np.diff(t_ns) > 0])


def dvl_from_twists(
    items: Iterable[tuple[int, Any]], axes: Callable[[str, int], np.ndarray | None] | None = None
) -> DvlSamples | None:
    """(log_time, TwistWithCovarianceStamped) → body FRD velocities (m/s) with their lock.

    ``axes(frame_id, stamp_ns)`` is ``R_frd_frame`` (3×3) where the log joins the message's
    frame to the body, else None: then the velocity is the body's in FLU (``*_frd``: FRD)."""
    t, v, ok = [], [], []
    for log_t, m in items:
        try:
            lin, cov = m.twist.twist.linear, list(m.twist.covariance)
            row = (stamp_ns(m, log_t), np.array([lin.x, lin.y, lin.z], dtype=float))
            frame = str(m.header.frame_id)
        except MALFORMED:
            continue
        good = np.isfinite(row[1]).all() and not (len(cov) == 36 and cov[0] < 0)
        R = axes(frame, row[0]) if axes is not None else None
        if R is None:
            R = np.eye(3) if frame.lower().endswith("_frd") else R_FLU_FRD
        t.append(row[0])
        v.append(np.asarray(R, float) @ row[1])
        ok.append(bool(good))
    return _dvl_samples(t, v, ok)


def dvl_from_dvl_msgs(
    items: Iterable[tuple[int, Any]], axes: Callable[[str, int], np.ndarray]
) -> DvlSamples | None:
    """(log_time, marine_acoustic_msgs Dvl) → body FRD velocities (m/s) with their lock.

    ``axes(frame_id, stamp_ns)`` is ``R_frd_frame`` (3×3), taking a vector in the message's
    frame into the body FRD. Only rotated: the lever arm's ω × r (the DVL's offset from the
    body origin while the body turns) is neglected."""
    t, v, ok = [], [], []
    for log_t, m in items:
        try:
            vel = m.velocity
            row = (stamp_ns(m, log_t), np.array([vel.x, vel.y, vel.z], dtype=float))
            mode, beams = int(m.velocity_mode), int(m.num_good_beams)
            frame = str(m.header.frame_id)
        except MALFORMED:
            continue
        finite = bool(np.isfinite(row[1]).all())
        good = finite and mode == DVL_MODE_BOTTOM and beams >= MIN_GOOD_BEAMS
        t.append(row[0])
        v.append(np.asarray(axes(frame, row[0]), float) @ row[1] if finite else row[1])
        ok.append(good)
    return _dvl_samples(t, v, ok)


def _dvl_samples(t: list[int], v: list[np.ndarray], ok: list[bool]) -> DvlSamples | None:
    """Stamp-ordered samples, the first of repeated stamps; NaN velocity where not valid."""
    if not t:
        return None
    order, keep = _first_per_stamp(t)
    t_ns = np.asarray(t, dtype=np.int64)[order][keep]
    valid = np.asarray(ok, dtype=bool)[order][keep]
    vel = np.asarray(v)[order][keep]
    vel[~valid] = np.nan
    return DvlSamples(t_ns, vel, valid)


def ins_from_odometry(items: Iterable[tuple[int, Any]]) -> InsSamples | None:
    """(log_time, Odometry) → the INS solution, body FRD in world NED."""
    from uwfuse.geometry import matrix_to_rpy_batch, quat_wxyz_to_matrix_batch

    t, p, q, ned = [], [], [], []
    for log_t, m in items:
        try:
            pose = m.pose.pose
            o, pp = pose.orientation, pose.position
            row = (stamp_ns(m, log_t), np.array([o.w, o.x, o.y, o.z], dtype=float))
            pos = np.array([pp.x, pp.y, pp.z], dtype=float)
            fid = str(m.header.frame_id).lower()
        except MALFORMED:
            continue
        if not (np.isfinite(row[1]).all() and np.isfinite(pos).all()):
            continue
        if not np.linalg.norm(row[1]) > 1e-9:
            continue
        t.append(row[0])
        q.append(row[1] / np.linalg.norm(row[1]))
        p.append(pos)
        ned.append(fid.endswith("_ned"))
    if not t:
        return None
    R = quat_wxyz_to_matrix_batch(np.asarray(q))
    P = np.asarray(p)
    enu = ~np.asarray(ned, dtype=bool)
    R[enu] = ned_frd_from_enu_flu(R[enu])
    P[enu] = P[enu] @ R_NED_ENU.T
    order, keep = _first_per_stamp(t)
    t_ns = np.asarray(t, dtype=np.int64)[order][keep]
    return InsSamples(t_ns, P[order][keep], matrix_to_rpy_batch(R)[order][keep])
