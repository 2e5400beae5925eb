"""``ProjectedSonarImage`` beam directions → bearings, tilt and the sonar mount; sound speed.

Two conventions are in use for the unit vectors of ``beam_directions``:

- ``x_forward`` (current; the message definition, marine_acoustic_msgs
  ``ProjectedSonarImage.msg``: "The X-axis is centered in the plane of the fan ('forward'),
  with Z down, in order to be consistent with the NED convention"): X forward, +Y starboard,
  Z down. Bearing ``atan2(y, x)``, positive to starboard; the elevation of the directions,
  ``atan2(-z, x)`` (positive up), is the tilt of the fan.
- ``z_forward`` (older; as ``sonar_image_proc`` reads it, ``sonar_image_msg_interface.h``:
  ``az = atan2(-1 * pt.y, pt.z)``, and as the Oculus driver and the message's own migration
  rule ``bmr/order00_projected_sonar_image.bmr`` write it: ``Vector3(0, -sin(az), cos(az))``
  for azimuth ``az`` positive to starboard): Z forward, **+Y to port**. Bearing
  ``atan2(-y, z)``. No tilt is taken from this convention (the sign of its X is not settled).

The convention is detected per message from which of |x|, |z| dominates over the beams (a fan
tilted more than 45° in the current convention would read as the older one: set
``[input] sonar_beam_convention`` to say which it is). Data are range-major in both:
``data[(range * beam_count + beam) * size]`` (``sonar_image_msg_interface.h``, ``index()``).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from uwfuse.geometry import rot_y

Convention = Literal["x_forward", "z_forward"]
#: what ``[input] sonar_beam_convention`` may say
CONVENTIONS = ("auto", "x_forward", "z_forward")
#: a tilt (rad) below this is no tilt; two tilts closer than this agree
TILT_TOLERANCE_RAD = math.radians(0.5)


def beam_convention(dirs: np.ndarray, forced: str = "auto") -> Convention:
    """The convention of (n, 3) beam directions: ``forced`` unless it is ``"auto"``, else
    ``z_forward`` where the mean |z| exceeds the mean |x|."""
    if forced in ("x_forward", "z_forward"):
        return forced  # type: ignore[return-value]
    if len(dirs) == 0:
        return "x_forward"
    ax, az = np.abs(dirs[:, 0]).mean(), np.abs(dirs[:, 2]).mean()
    return "z_forward" if az > ax else "x_forward"


def beam_tilt(dirs: np.ndarray, convention: Convention) -> float:
    """Tilt of the fan (rad, positive up = a positive pitch of the sonar frame about its y):
    the median elevation ``atan2(-z, x)`` of the current convention's beam directions; 0 for
    the older convention and for an untilted fan (below :data:`TILT_TOLERANCE_RAD`)."""
    if convention != "x_forward" or len(dirs) == 0:
        return 0.0
    t = float(np.median(np.arctan2(-dirs[:, 2], dirs[:, 0])))
    return t if abs(t) >= TILT_TOLERANCE_RAD else 0.0


def beam_bearings(dirs: np.ndarray, convention: Convention | None = None) -> np.ndarray:
    """(n, 3) beam directions → (n,) bearings (rad, positive to starboard) in the fan's own
    frame (x along the centre beam, the tilt of :func:`beam_tilt` taken out)."""
    if len(dirs) == 0:
        return np.zeros(0)
    conv = convention or beam_convention(dirs)
    if conv == "z_forward":
        return np.arctan2(-dirs[:, 1], dirs[:, 2])
    tilt = beam_tilt(dirs, conv)
    if tilt != 0.0:  # into the tilted frame: d_fan = Ry(tilt)ᵀ d
        dirs = dirs @ rot_y(tilt)
    return np.arctan2(dirs[:, 1], dirs[:, 0])


def mount_tilt(T_body_sensor: np.ndarray) -> float:
    """Elevation (rad, positive up) of a sonar mount's x axis in the body (FRD) frame."""
    R = np.asarray(T_body_sensor, dtype=float)[:3, :3]
    return math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))


def tilted_mount(
    T_body_sensor: np.ndarray, tilt_rad: float, explicit: bool | None = None, where: str = ""
) -> tuple[np.ndarray, str | None]:
    """The sonar mount given the beams' tilt: (4×4 mount, warning or None).

    A mount that says no tilt (``explicit`` False, or None with its x axis level: a mount of
    the frame the beams are given in) takes the beams' tilt (``T_body_sensor @ Ry(tilt)``); a
    mount that says one (``explicit`` True, e.g. set in the config, or None with a tilted x
    axis) is kept, and a beams' tilt differing from it by more than
    :data:`TILT_TOLERANCE_RAD` is a warning. An untilted fan changes nothing."""
    T = np.asarray(T_body_sensor, dtype=float)
    if tilt_rad == 0.0:
        return T, None
    own = mount_tilt(T)
    says = explicit if explicit is not None else abs(own) >= TILT_TOLERANCE_RAD
    if not says:
        out = T.copy()
        out[:3, :3] = T[:3, :3] @ rot_y(tilt_rad)
        return out, None
    if abs(own - tilt_rad) > TILT_TOLERANCE_RAD:
        return T, (
            f"{where}the beam directions' elevation gives a sonar tilt of "
            f"{math.degrees(tilt_rad):.2f}° but the mount says {math.degrees(own):.2f}°; "
            "using the mount"
        )
    return T, None


def rescaled_ranges(ranges_m: np.ndarray, ping_sound_speed: float, water_m_s: float) -> np.ndarray:
    """Ranges the sonar computed at ``ping_sound_speed`` (m/s) rescaled to the water's
    ``water_m_s``: ``r · water / ping`` (range = c · t / 2). Unchanged where either is unset
    (0, not finite) or they are equal."""
    c = float(ping_sound_speed)
    if not (water_m_s > 0 and math.isfinite(c) and c > 0) or c == water_m_s:
        return ranges_m
    return np.asarray(ranges_m, dtype=float) * (water_m_s / c)
