"""Configuration of ``uwfuse simulate`` (the ``[sim]`` table).

Frozen dataclasses, nested one table per part: ``[sim.world]``, ``[sim.vehicle]``,
``[sim.camera]``, ``[sim.sonar]``, ``[sim.depth]``, ``[sim.ahrs]``. Units are in the key names
(``_m``, ``_deg``, ``_s``, ``_hz``); frames follow docs/design.md (world NED, body FRD,
camera optical x right / y down / z out of the lens, sonar x along the fan's centre beam /
y starboard / z down).

The CLI options ``--duration``, ``--scenario``, ``--seed``, ``--camera-size`` and
``--surface`` override the matching keys of a ``--config`` file. Each class's ``RANGES``
gives the valid interval of its numbers (``uwfuse.config``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np

from uwfuse.config_schema import check_tree
from uwfuse.errors import ConfigError

Matrix4 = tuple[tuple[float, ...], ...]

SCENARIOS = ("nominal", "dropouts", "featureless", "turns")
SURFACES = ("ice", "seafloor")

#: R_body_optical (rows; its columns are the optical axes in the body frame) of a camera
#: looking up (optical z = body −z): image right = starboard, image down = forward.
CAMERA_UP_R = ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0))
#: R_body_optical of a camera looking down (optical z = body +z): image right = starboard,
#: image up = forward.
CAMERA_DOWN_R = ((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))


@dataclass(frozen=True)
class WorldConfig:
    """The surface the sensors see: a seeded height field with reflectance.

    Ice (``surface = "ice"``): the underside of the ice at NED depth ``ice_base_depth_m``
    (flat refrozen level), with pressure ridges/keels hanging down by up to ``keel_depth_m``.
    Seafloor: the same relief mirrored, the floor at ``seafloor_depth_m`` and mounds rising
    by up to ``keel_depth_m``.
    """

    RANGES: ClassVar = {
        "ice_base_depth_m": "[0, 1000]",
        "seafloor_depth_m": "(0, 11000]",
        "keel_depth_m": "[0, 100]",
        "n_keels": "[0, 10000]",
        "keel_width_m": "(0, 1000]",
        "roughness_m": "[0, 10]",
        "lead_fraction": "[0, 1)",
        "texture_contrast": "[0, 10]",
        "feature_density_per_100m2": "[0, 1000]",
        "feature_contrast": "[0, 1]",
    }

    #: Depth of the ice's flat base level and of the seafloor (NED), m.
    ice_base_depth_m: float = 1.5
    seafloor_depth_m: float = 22.0
    #: Largest keel draft below the base level (or mound height above the seafloor), m.
    keel_depth_m: float = 4.0
    #: Number of keels (long ridges of Gaussian cross-section) in the mission area.
    n_keels: int = 10
    #: Keel cross-section half-width (1 σ), m, drawn uniformly from this interval.
    keel_width_m: tuple[float, float] = (1.5, 5.0)
    #: Rubble roughness of the relief (multi-octave), m RMS.
    roughness_m: float = 0.35
    #: Fraction of the area covered by smooth refrozen leads (no rubble, low contrast).
    lead_fraction: float = 0.15
    #: Contrast of the self-similar reflectance (multi-octave noise), fraction of mean.
    texture_contrast: float = 0.25
    #: Strong features (dark brine drainage spots / sediment patches) per 100 m².
    feature_density_per_100m2: float = 4.0
    feature_contrast: float = 0.6


@dataclass(frozen=True)
class VehicleConfig:
    """Smooth 6-DOF survey motion: legs joined by turns, depth changes, small roll/pitch."""

    RANGES: ClassVar = {
        "speed_min_mps": "(0, 20]",
        "speed_max_mps": "(0, 20]",
        "leg_duration_s": "(0, 1e6]",
        "turn_angle_deg": "[-360, 360]",
        "turn_duration_s": "(0, 1e6]",
        "clearance_m": "[0, 1000]",
        "depth_change_m": "[0, 1000]",
        "depth_period_s": "(0, 1e6]",
        "roll_amplitude_deg": "[0, 90)",
        "roll_period_s": "(0, 1e6]",
        "pitch_amplitude_deg": "[0, 90)",
        "pitch_period_s": "(0, 1e6]",
        "sway_amplitude_mps": "[0, 20]",
        "initial_yaw_deg": "[-360, 360]",
    }

    #: Forward speed varies smoothly between these, m/s.
    speed_min_mps: float = 0.3
    speed_max_mps: float = 1.5
    #: Straight survey leg duration, s (legs alternate with turns).
    leg_duration_s: float = 14.0
    #: Turn: heading change, deg, and duration, s.
    turn_angle_deg: float = 90.0
    turn_duration_s: float = 8.0
    #: Clearance from the surface's base level at the start, m (ice: below it; seafloor: above).
    clearance_m: float = 4.5
    #: Peak-to-peak depth change over the mission, m, and its period, s.
    depth_change_m: float = 3.0
    depth_period_s: float = 40.0
    roll_amplitude_deg: float = 1.5
    roll_period_s: float = 6.0
    pitch_amplitude_deg: float = 1.0
    pitch_period_s: float = 9.0
    #: Small sway (sideslip) velocity amplitude, m/s.
    sway_amplitude_mps: float = 0.05
    initial_yaw_deg: float = 30.0

    def validate(self) -> None:
        if not 0 < self.speed_min_mps <= self.speed_max_mps:
            raise ConfigError("config keys 'sim.vehicle.speed_*_mps': need 0 < min ≤ max")


@dataclass(frozen=True)
class CameraConfig:
    """Pinhole camera with OpenCV distortion, ray-cast against the surface."""

    RANGES: ClassVar = {
        "width": "[16, 8192]",
        "height": "[16, 8192]",
        "fps": "(0, 1000]",
        "hfov_deg": "(0, 179]",
        "fx": "(0, 1e6]",
        "fy": "(0, 1e6]",
        "cx": "[-1e6, 1e6]",
        "cy": "[-1e6, 1e6]",
        "distortion": "[-100, 100]",
        "R_body_sensor": "[-1, 1]",
        "t_body_sensor_m": "[-100, 100]",
        "jpeg_quality": "[1, 100]",
        "attenuation_per_m": "[0, 10]",
        "backscatter": "[0, 10]",
        "vignetting": "[0, 10]",
        "light_offset_m": "[-100, 100]",
        "read_noise": "[0, 1000]",
        "shot_noise": "[0, 100]",
        "target_mean": "(0, 255]",
        "motion_blur_samples": "[1, 1000]",
        "exposure_s": "[0, 10]",
    }

    #: Image size, px, and frame rate, Hz (frames per second).
    width: int = 640
    height: int = 480
    fps: float = 30.0
    #: Horizontal field of view used when ``fx`` is not given, deg.
    hfov_deg: float = 80.0
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    #: OpenCV order (k1, k2, p1, p2, k3).
    distortion: tuple[float, ...] = (-0.08, 0.02, 0.0004, -0.0003, 0.0)
    #: Rotation body → optical frame columns (3×3); None: looking up at ice, down at seafloor.
    R_body_sensor: tuple[tuple[float, float, float], ...] | None = None
    #: Lens position in the body frame, m (FRD).
    t_body_sensor_m: tuple[float, float, float] = (0.4, 0.0, -0.15)
    #: MCAP image message: "png" or "jpeg" CompressedImage, or "raw" sensor_msgs/Image.
    #: The folder layout uses the same choice (png files for "png"/"raw", jpg for "jpeg").
    encoding: Literal["png", "jpeg", "raw"] = "png"
    jpeg_quality: int = 92
    #: Water: attenuation coefficient, 1/m, and backscatter (veiling light) strength.
    attenuation_per_m: float = 0.1
    backscatter: float = 0.12
    #: Lamp cone: fall-off of illumination with angle off the optical axis (0 = even).
    vignetting: float = 0.55
    #: Lamp offset from the lens in the optical frame, m (uneven lighting).
    light_offset_m: tuple[float, float, float] = (0.25, -0.1, 0.0)
    #: Sensor read noise, grey levels RMS, and shot noise gain.
    read_noise: float = 1.2
    shot_noise: float = 0.08
    #: Target mean grey level of the auto-exposure.
    target_mean: float = 100.0
    #: Motion blur: sub-frame samples averaged over ``exposure_s`` (1 = none).
    motion_blur_samples: int = 1
    exposure_s: float = 0.01

    def validate(self) -> None:
        if len(self.distortion) not in (4, 5, 8):
            raise ConfigError("config key 'sim.camera.distortion' must have 4, 5 or 8 values")
        if self.R_body_sensor is not None:
            R = np.asarray(self.R_body_sensor, float)
            if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
                raise ConfigError("config key 'sim.camera.R_body_sensor' must be a 3×3 rotation")

    def intrinsics(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) in pixels, filling the defaults from ``hfov_deg`` and the size."""
        fx = (
            self.fx
            if self.fx is not None
            else 0.5 * self.width / np.tan(np.radians(self.hfov_deg) / 2)
        )
        fy = self.fy if self.fy is not None else fx
        cx = self.cx if self.cx is not None else (self.width - 1) / 2.0
        cy = self.cy if self.cy is not None else (self.height - 1) / 2.0
        return float(fx), float(fy), float(cx), float(cy)


@dataclass(frozen=True)
class SonarConfig:
    """Forward-looking imaging sonar, BlueView P900-45 class."""

    RANGES: ClassVar = {
        "n_beams": "[2, 4096]",
        "n_ranges": "[2, 8192]",
        "range_min_m": "(0, 1000)",
        "range_max_m": "(0, 1000]",
        "fov_deg": "(0, 180)",
        "vertical_aperture_deg": "(0, 90)",
        "azimuth_beamwidth_deg": "(0, 90]",
        "tilt_deg": "[-90, 90]",
        "t_body_sensor_m": "[-100, 100]",
        "frequency_hz": "(0, 1e8]",
        "sound_speed_mps": "[1000, 2000]",
        "ping_overhead_s": "[0, 10]",
        "ping_s_per_m": "[0, 1]",
        "ping_jitter": "[0, 1)",
        "ping_offset_s": "[0, 3600]",
        "speckle_looks": "(0, 1e9]",
        "scene_speckle_cell_m": "[0.08, 100]",
        "noise_floor_db": "[-200, 100]",
        "noise_floor_db_per_m": "[-10, 10]",
        "display_min_db": "[-200, 200]",
        "display_max_db": "[-200, 200]",
    }

    #: Beams (columns) and range bins (rows) of each ping.
    n_beams: int = 256
    n_ranges: int = 512
    #: Nearest and farthest range, m.
    range_min_m: float = 1.0
    range_max_m: float = 30.0
    #: Horizontal field of view and vertical aperture (full width at half maximum), deg.
    fov_deg: float = 45.0
    vertical_aperture_deg: float = 20.0
    #: Horizontal -3 dB beam width (blurs the image across beams), deg.
    azimuth_beamwidth_deg: float = 1.0
    #: Tilt of the fan's centre beam toward the surface (up for ice, down for seafloor), deg.
    tilt_deg: float = 12.0
    #: Sonar head position in the body frame, m (FRD).
    t_body_sensor_m: tuple[float, float, float] = (0.9, 0.0, -0.1)
    frequency_hz: float = 900e3
    sound_speed_mps: float = 1440.0
    #: Ping period = clip(overhead + per_m·range_max, 0.067, 1.0) s, times (1 ± jitter).
    ping_overhead_s: float = 0.06
    ping_s_per_m: float = 0.004
    ping_jitter: float = 0.1
    #: Start of the first ping after the first camera frame, s (not synchronised).
    ping_offset_s: float = 0.0137
    #: Per-ping multiplicative speckle: gamma with this many looks (mean 1), drawn afresh for
    #: every ping and cell.
    speckle_looks: float = 6.0
    #: "ping": the only speckle is the per-ping gamma above (two pings from the same pose share
    #: none of it). "scene": the echo is summed coherently from point scatterers fixed on the
    #: surface (a lattice of ``scene_speckle_cell_m``, complex Gaussian amplitudes, each with the
    #: two-way phase of its own range at ``frequency_hz``), so pings from one pose share their
    #: speckle, a turn carries it along, and a move decorrelates it as the aspect of each
    #: resolution cell changes (on the centre beam slowly, off axis within centimetres), as a
    #: real sonar's; the per-ping gamma then stands for what else differs between pings (its
    #: looks set how well two pings from one pose correlate).
    #: The lattice must be at least two surface samples (2 / ``sim.sonar.SAMPLES_PER_M``:
    #: 0.08 m); 8 cm is coarser than a 30 m fan's beams are apart at 256 beams, so far-range
    #: cells hold few scatterers.
    speckle_model: Literal["ping", "scene"] = "ping"
    scene_speckle_cell_m: float = 0.08
    #: Noise floor after gain, dB re the mean surface return at 10 m, and its rise per m.
    noise_floor_db: float = -22.0
    noise_floor_db_per_m: float = 0.25
    #: Display: dB window mapped onto the image's grey levels.
    display_min_db: float = -28.0
    display_max_db: float = 18.0
    dtype: Literal["uint8", "uint16"] = "uint8"
    #: Folder layout file type for pings.
    file_format: Literal["png", "npy"] = "png"

    def validate(self) -> None:
        if not self.range_min_m < self.range_max_m:
            raise ConfigError("config keys 'sim.sonar.range_*_m': need range_min_m < range_max_m")
        if not self.display_min_db < self.display_max_db:
            raise ConfigError(
                "config keys 'sim.sonar.display_*_db': need display_min_db < display_max_db"
            )

    def ping_period_s(self) -> float:
        """Nominal ping period for the configured range, s (67 ms … 1 s, as the P900-45)."""
        return float(
            np.clip(self.ping_overhead_s + self.ping_s_per_m * self.range_max_m, 0.067, 1.0)
        )

    def ranges(self) -> np.ndarray:
        """(n_ranges,) centre range of each row, m, from range_min_m to range_max_m."""
        return np.linspace(self.range_min_m, self.range_max_m, self.n_ranges)

    def bearings(self) -> np.ndarray:
        """(n_beams,) bearing of each column, rad, from −fov/2 (port) to +fov/2 (starboard)."""
        h = np.radians(self.fov_deg) / 2
        return np.linspace(-h, h, self.n_beams)


@dataclass(frozen=True)
class DepthSensorConfig:
    """Pressure depth sensor at the body origin, Keller Series 33X class (digital
    piezoresistive transducer, accuracy ≈ 0.01 % of full scale typical): depth + white noise
    of σ = ``noise_fs`` · ``full_scale_m`` (0.03 m at 300 m) + ``offset_m``, at ``rate_hz``.
    Written as depth.csv (``t, depth_m, sigma_m``) and as the absolute pressure
    p = ``surface_pressure_pa`` + ρ g depth of a ``sensor_msgs/msg/FluidPressure``."""

    RANGES: ClassVar = {
        "rate_hz": "(0, 1000]",
        "full_scale_m": "(0, 11000]",
        "noise_fs": "[0, 0.1]",
        "offset_m": "[-100, 100]",
        "water_density_kg_m3": "[900, 1100]",
        "surface_pressure_pa": "[0, 2e5]",
        "gravity_mps2": "[9.7, 9.9]",
    }

    #: Write the sensor's samples (new files and topics only: camera and sonar unchanged).
    enabled: bool = True
    rate_hz: float = 10.0
    #: Full-scale range, m, and the noise σ as a fraction of it.
    full_scale_m: float = 300.0
    noise_fs: float = 1e-4
    #: Constant zero offset, m (a surface pressure set wrong).
    offset_m: float = 0.0
    #: Water density, kg/m³, surface (atmospheric) pressure, Pa, and gravity, m/s², of the
    #: pressure written to the MCAP (the reader's ``[input.nav]`` must match to read depth).
    water_density_kg_m3: float = 1027.0
    surface_pressure_pa: float = 101325.0
    gravity_mps2: float = 9.80665


@dataclass(frozen=True)
class AhrsConfig:
    """MEMS AHRS, Xsens MTi-630 class (roll/pitch 0.2° RMS static, 0.25° dynamic; gyro
    in-run bias stability 8°/h): roll and pitch with white noise ``noise_deg`` plus a slowly
    varying bias (first-order Gauss–Markov, σ ``bias_deg``, correlation time ``bias_time_s``)
    at ``rate_hz``. Magnetic heading is unusable near the magnetic poles, so it is off by
    default (``heading``); on, it is yaw + white noise ``heading_noise_deg`` + a drift of
    ``heading_drift_deg_per_h`` (the gyro's bias instability integrated). Written as
    attitude.csv and as ``sensor_msgs/msg/Imu`` orientations (ENU/FLU, REP 103)."""

    RANGES: ClassVar = {
        "rate_hz": "(0, 1000]",
        "noise_deg": "[0, 10]",
        "bias_deg": "[0, 10]",
        "bias_time_s": "(0, 1e6]",
        "heading_noise_deg": "[0, 90]",
        "heading_drift_deg_per_h": "[0, 3600]",
    }

    #: Write the sensor's samples (new files and topics only: camera and sonar unchanged).
    enabled: bool = True
    rate_hz: float = 20.0
    noise_deg: float = 0.1
    bias_deg: float = 0.2
    bias_time_s: float = 300.0
    heading: bool = False
    heading_noise_deg: float = 1.0
    heading_drift_deg_per_h: float = 10.0


@dataclass(frozen=True)
class SimConfig:
    """Simulator parameters: one synthetic dive."""

    RANGES: ClassVar = {
        "duration_s": "(0, 86400]",
        "seed": "[0, 4294967295]",
        "start_time_s": "[0, 4e9]",
        "dropout_windows": "[3, 1000]",
    }

    #: Length of the dive, s.
    duration_s: float = 60.0
    #: "nominal": survey under ridged ice; "dropouts": camera and sonar out in turn
    #: (``dropout_windows``); "featureless": a flat refrozen lead, both sensors weak;
    #: "turns": tight turns between short legs, with depth changes (uwfuse.sim.scenarios).
    scenario: Literal["nominal", "dropouts", "featureless", "turns"] = "nominal"
    #: What the sensors look at: the ice above or the seafloor below.
    surface: Literal["ice", "seafloor"] = "ice"
    #: Seed of every random draw (world, motion, noise): the same seed, the same dive.
    seed: int = 0
    #: Time of the first camera frame, s since the UNIX epoch.
    start_time_s: float = 1_700_000_000.0
    #: Dropout scenario: the mission is cut in this many equal windows: ok, camera out,
    #: sonar out, camera out, sonar out, …, and the last window is ok again (paper Fig. 8).
    dropout_windows: int = 6
    world: WorldConfig = field(default_factory=WorldConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    sonar: SonarConfig = field(default_factory=SonarConfig)
    depth: DepthSensorConfig = field(default_factory=DepthSensorConfig)
    ahrs: AhrsConfig = field(default_factory=AhrsConfig)

    def validate(self) -> None:
        """Every number of the tree in range (also after command-line overrides)."""
        check_tree(self, "sim")

    def replace(self, **kw) -> SimConfig:
        """A copy with top-level keys or ``camera=``/``sonar=`` dicts of nested keys replaced."""
        out = {}
        for k, v in kw.items():
            if isinstance(v, dict):
                out[k] = dataclasses.replace(getattr(self, k), **v)
            else:
                out[k] = v
        return dataclasses.replace(self, **out)
