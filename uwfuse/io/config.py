"""Configuration of the readers (the ``[input]`` table): what the input does not say itself.

Every value here is used only where the input carries none (camera.yaml / sonar.yaml / MCAP
metadata ``uwfuse.camera`` / ``uwfuse.sonar`` / ``sensor_msgs/msg/CameraInfo``), except the
mounts, ``[x, y, z, roll_deg, pitch_deg, yaw_deg]`` of the sensor frame in the body (FRD)
frame: set, they win over the input's (:mod:`uwfuse.io.mounts`).
Each class's ``RANGES`` gives the valid interval of its numbers (``uwfuse.config``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal

from uwfuse.errors import ConfigError

#: a mount: x, y, z within ±100 m of the body origin, angles within ±360°
_MOUNT = ("[-100, 100]",) * 3 + ("[-360, 360]",) * 3

#: keys of the ``[input]`` table that older configs set in ``[estimate]`` (same names there)
MOVED_FROM_ESTIMATE = (
    "fan",
    "camera_extrinsic",
    "sonar_extrinsic",
    "camera_intrinsics",
    "stamp_slack_s",
    "sonar_image_layout",
)


@dataclass(frozen=True)
class FanConfig:
    """Geometry of a sonar published as a Cartesian fan image (BlueView ``image_mono``).

    Fan apex at pixel (``origin_col``, ``origin_row``), forward = up the image, starboard = right.
    Negative origins mean "bottom centre"; ``m_per_px`` 0 means ``range_max_m / height``.
    """

    RANGES: ClassVar = {
        "range_min_m": "[0, 10000)",
        "range_max_m": "(0, 10000]",
        "fov_deg": "(0, 360]",
        "origin_col": "[-1e6, 1e6]",
        "origin_row": "[-1e6, 1e6]",
        "m_per_px": "[0, 1000]",
    }

    #: nearest and farthest range the fan image shows, m
    range_min_m: float = 0.0
    range_max_m: float = 30.0
    #: horizontal field of view of the fan, deg
    fov_deg: float = 45.0
    #: fan apex, pixel column and row (negative: bottom centre of the image)
    origin_col: float = -1.0
    origin_row: float = -1.0
    #: metres per pixel of the fan image (0: range_max_m / image height)
    m_per_px: float = 0.0

    def validate(self) -> None:
        if not self.range_min_m < self.range_max_m:
            raise ConfigError(
                "config keys 'input.fan.range_*_m': need range_min_m < range_max_m, got "
                f"{self.range_min_m!r} and {self.range_max_m!r}"
            )


@dataclass(frozen=True)
class NavInputConfig:
    """How the navigation messages read (:mod:`uwfuse.io.nav_messages`): a pressure → depth
    (p − surface) / (ρ g), and the frames of an ``sensor_msgs/msg/Imu`` orientation."""

    RANGES: ClassVar = {
        "water_density_kg_m3": "[900, 1100]",
        "surface_pressure_pa": "[0, 2e5]",
        "gravity_mps2": "[9.7, 9.9]",
    }

    #: water density, kg/m³ (sea water ≈ 1027, fresh 1000)
    water_density_kg_m3: float = 1027.0
    #: pressure at the surface (the atmosphere's), Pa
    surface_pressure_pa: float = 101325.0
    #: gravity, m/s² (standard; 9.78 at the equator … 9.83 at the poles)
    gravity_mps2: float = 9.80665
    #: frames of an Imu orientation: "auto" (NED/FRD where the header's frame_id ends in _ned
    #: or _frd, else REP 103's ENU/FLU), "enu_flu" or "ned_frd"
    imu_frames: Literal["auto", "enu_flu", "ned_frd"] = "auto"


@dataclass(frozen=True)
class InputConfig:
    """Sensor description for inputs that lack it (docs/design.md, "Folder input")."""

    RANGES: ClassVar = {
        "camera_extrinsic": _MOUNT,
        "sonar_extrinsic": _MOUNT,
        "camera_intrinsics": ("(0, 1e6]", "(0, 1e6]", "[-1e6, 1e6]", "[-1e6, 1e6]"),
        "stamp_slack_s": "[0, 86400]",
        "max_chunk_mib": "(0, 1e6]",
        "max_image_mpx": "(0, 1e5]",
        "outlier_factor": "(0, 1e6]",
        "outlier_min_s": "(0, 1e9]",
        "sound_speed_mps": "[0, 2000]",
        "camera_time_offset_s": "[-86400, 86400]",
        "sonar_time_offset_s": "[-86400, 86400]",
    }

    fan: FanConfig = field(default_factory=FanConfig)
    nav: NavInputConfig = field(default_factory=NavInputConfig)
    #: camera mount [x, y, z, roll_deg, pitch_deg, yaw_deg] of the optical frame (x right,
    #: y down, z out of the lens) in the body; set, it wins over the log's. Unset: the log's
    #: (camera.yaml, uwfuse.camera metadata, /tf_static, /tf; docs/design.md, "Mounts")
    camera_extrinsic: tuple[float, float, float, float, float, float] | None = None
    #: sonar mount [x, y, z, roll_deg, pitch_deg, yaw_deg] of the sonar frame (x along the
    #: fan's centre, y starboard, z down) in the body; set, it wins; unset: the log's
    sonar_extrinsic: tuple[float, float, float, float, float, float] | None = None
    #: the body frame of the log's transform tree (REP 105 ``base_link``, FLU unless its name
    #: ends in ``_frd``); mounts from /tf_static and /tf are chains from it
    body_frame: str = "base_link"
    #: a sensor whose mount is found nowhere gets a forward-looking one (camera optical z =
    #: body x, sonar level; warning ``assumed_mounts``) instead of an error
    assume_mounts: bool = False
    #: intrinsics for a camera whose input has none: fx, fy, cx, cy (px; cx, cy < 0: image
    #: centre). Unset: such a camera is an error
    camera_intrinsics: tuple[float, float, float, float] | None = None
    #: header stamps may lag the MCAP log time by up to this much (s); used for seeking
    stamp_slack_s: float = 10.0
    #: how the sonar image is laid out when it comes as a plain sensor_msgs/Image
    sonar_image_layout: Literal["cartesian", "polar"] = "cartesian"
    #: largest uncompressed size an MCAP chunk may declare (MiB); a larger chunk is skipped
    #: unread (warning ``mcap_oversized_chunks``)
    max_chunk_mib: float = 256.0
    #: largest pixel count (width × height, millions) an image may declare; a larger frame is
    #: skipped before decoding (warning ``oversized_frames``)
    max_image_mpx: float = 50.0
    #: a frame time more than ``outlier_factor`` × the interquartile range of its stream's
    #: times (and at least ``outlier_min_s`` seconds) outside that range is dropped
    #: (warning ``outlier_timestamp``)
    outlier_factor: float = 4.0
    outlier_min_s: float = 600.0
    #: accept camera intrinsics that fail the sanity checks (horizontal field of view outside
    #: 10°…170°, fx/fy outside 0.8…1.25, principal point outside the image); focal lengths
    #: that are not positive numbers are refused regardless
    accept_intrinsics: bool = False
    #: speed of sound in the water: sonar ranges a ping computed at another speed
    #: (ProjectedSonarImage ``sound_speed``, Oculus ``speedOfSoundUsed``) are rescaled by the
    #: ratio (0: ranges as the pings give them)
    sound_speed_mps: float = 0.0
    #: convention of ProjectedSonarImage beam directions: "x_forward" (the message
    #: definition: X forward, Z down), "z_forward" (older: Z forward, +Y to port) or "auto"
    #: (detected per message)
    sonar_beam_convention: Literal["auto", "x_forward", "z_forward"] = "auto"
    #: added to every camera / sonar time stamp as read (s): the clock offset of that sensor
    camera_time_offset_s: float = 0.0
    sonar_time_offset_s: float = 0.0

    @property
    def max_chunk_bytes(self) -> int:
        return int(self.max_chunk_mib * 2**20)

    @property
    def max_image_pixels(self) -> int:
        return int(self.max_image_mpx * 1e6)
