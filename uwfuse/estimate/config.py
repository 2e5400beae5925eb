"""Configuration of ``uwfuse estimate`` (the ``[estimate]`` table).

Nested frozen dataclasses; every field has a default, so an empty table is valid. Pixel
quantities refer to the image the tracker works on (the camera image; the sonar's Cartesian
tracking image). The sensor description the readers fall back on (mounts, intrinsics, fan
geometry) is the ``[input]`` table, :class:`~uwfuse.io.config.InputConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from uwfuse.errors import ConfigError
from uwfuse.io.config import InputConfig


@dataclass(frozen=True)
class CornerConfig:
    """Shi–Tomasi corners (``cv2.goodFeaturesToTrack``)."""

    max_corners: int = 400
    quality_level: float = 0.01
    min_distance_px: float = 8.0
    block_size: int = 5


@dataclass(frozen=True)
class FlowConfig:
    """Pyramidal Lucas–Kanade (``cv2.calcOpticalFlowPyrLK``) with a forward–backward check."""

    window_px: int = 21
    max_level: int = 3
    max_iterations: int = 30
    epsilon: float = 0.01
    fb_threshold_px: float = 1.0


@dataclass(frozen=True)
class SonarConfig:
    """Sonar front end: preprocessing, tracking image, 3-point rigid RANSAC (paper Sec. IV)."""

    #: against speckle on polar pings: a Gaussian of the sonar's horizontal beam width across
    #: the beams (its FWHM, deg; 0 = off, then the median kernel below) and of this σ along
    #: range (range bins). Speckle is independent from cell to cell while the echo is already
    #: smooth over one beam width and the pulse, so this keeps the echo and averages the
    #: speckle away (the matched filter); the median's 5 × 5 cells also blur the echo along
    #: range, where the step shows. Set it to your sonar's horizontal beam width from its
    #: data sheet (the simulator's P900-45 class, ``sim.sonar.azimuth_beamwidth_deg``: 1°)
    speckle_beam_fwhm_deg: float = 1.0
    speckle_range_sigma_bins: float = 1.0
    #: median-blur kernel (odd, 0/1 = off): Cartesian fans, polar pings without the Gaussian
    #: above, and the leading edge (the surface projection's plane height) of every ping
    median_kernel: int = 5
    #: Gaussian sigma on the Cartesian tracking image (px, 0 = off); a blur here makes LK
    #: under-read the shift (it weights the sensor-fixed level against the moving texture)
    gaussian_sigma_px: float = 0.0
    #: log-compress intensities before normalising (for linear-amplitude uint16/32/float data)
    log_scale: bool = False
    #: CLAHE clip limit (0 = off; its tiles are fixed in the image, so they pull toward zero
    #: motion: off by default)
    clahe_clip: float = 0.0
    #: divide the tracking image by its local mean (Gaussian σ, px of the tracking image; 0 =
    #: off): removes the sensor-fixed range/grazing level that biases LK towards zero motion
    flatfield_sigma_px: float = 10.0
    #: Cartesian tracking-image cell size, m (0 = the median range-bin spacing)
    resolution_m: float = 0.0
    #: longest side of the Cartesian tracking image, px (coarser cells beyond it)
    max_image_px: int = 1000
    #: pixels eroded from the fan mask so the (sensor-fixed) fan border gives no corners
    border_margin_px: int = 12
    #: where pixels are placed in metres: the sonar's own plane (x = r cos b, y = r sin b), or
    #: the imaged surface (a level plane above or below the vehicle, body axes), which removes
    #: the cos(elevation) shrink and the apparent motion of depth changes of a tilted fan;
    #: "auto": the surface when the fan centre is tilted more than auto_tilt_deg
    projection: Literal["auto", "sensor_plane", "surface_above", "surface_below"] = "auto"
    auto_tilt_deg: float = 3.0
    #: distance of the surface plane from the body origin, m (0 = from each ping's leading edge)
    surface_distance_m: float = 0.0
    leading_edge_fraction: float = 0.5
    #: dense corners (4 px apart): at the camera's 8 px spacing a 256-bin ping has too few
    #: corners to reach the fusion's 200-inlier threshold even when every match fits
    corners: CornerConfig = field(
        default_factory=lambda: CornerConfig(
            max_corners=800, quality_level=0.005, min_distance_px=4.0
        )
    )
    flow: FlowConfig = field(default_factory=lambda: FlowConfig(max_iterations=50, epsilon=0.001))
    ransac_iterations: int = 400
    #: inlier residual, px of the tracking image (converted to metres per frame)
    ransac_threshold_px: float = 1.5
    #: fewer inliers than this: the pair is a failure (written with 0 inliers)
    min_inliers: int = 12
    seed: int = 0
    #: second pass (surface projection only): refit each pair in range/bearing with the
    #: camera's roll, pitch and climb over it, on a fitted plane height (uwfuse.estimate.
    #: sonar_aid); sonar_estimates.csv then carries it, sonar_only_estimates.csv the sonar
    #: alone. Off by default: it helps on survey legs and hurts in tight turns
    #: (docs/accuracy.md, "The camera-aided profile")
    camera_aid: bool = False
    #: the fitted plane height's offset from the leading-edge plane: its inverse-variance
    #: weighted median over ± this many pairs
    aid_window_pairs: int = 10

    def validate(self) -> None:
        if self.median_kernel > 1 and self.median_kernel % 2 == 0:
            raise ConfigError("estimate.sonar.median_kernel must be odd (or 0 for off)")
        if self.speckle_beam_fwhm_deg < 0 or self.speckle_range_sigma_bins < 0:
            raise ConfigError("estimate.sonar.speckle_beam_fwhm_deg/range_sigma_bins must be ≥ 0")
        if self.min_inliers < 3:
            raise ConfigError("estimate.sonar.min_inliers must be ≥ 3 (the 3-point model)")
        if self.ransac_iterations < 1 or self.ransac_threshold_px <= 0:
            raise ConfigError("estimate.sonar: ransac_iterations ≥ 1, ransac_threshold_px > 0")
        if self.aid_window_pairs < 0:
            raise ConfigError("estimate.sonar.aid_window_pairs must be ≥ 0")


@dataclass(frozen=True)
class CameraConfig:
    """Camera front end: tracked corners, 5-point RANSAC (``cv2.findEssentialMat``)."""

    corners: CornerConfig = field(default_factory=CornerConfig)
    flow: FlowConfig = field(default_factory=FlowConfig)
    #: illumination flat-field before tracking: divide by a Gaussian blur of this σ, px
    #: (0 = image width / 64, < 0 = off); removes the lamp's fixed-in-image light field
    flatfield_sigma_px: float = 0.0
    #: Gaussian smoothing of the (flat-fielded) tracking image, σ px (0 = image width / 400,
    #: 1.6 px at 640; < 0 = off), against the sensor's pixel noise, which makes LK read the
    #: flow short (and so the rotation in turns)
    presmooth_sigma_px: float = 0.0
    #: re-detect corners when fewer tracks than this survive
    redetect_below: int = 200
    #: drop all tracks and re-detect at every multiple of this many seconds of stream time;
    #: makes results independent of how the stream is split over --workers
    reset_period_s: float = 10.0
    #: RANSAC inlier threshold, px (Sampson distance, converted to normalised units by fx)
    ransac_threshold_px: float = 1.0
    ransac_confidence: float = 0.999
    #: RANSAC flavour around the 5-point solver (OpenCV USAC_ACCURATE, RANSAC, USAC_MAGSAC)
    method: Literal["usac_accurate", "ransac", "magsac"] = "usac_accurate"
    #: resolve the planar twin of near-planar scenes through the homography's decomposition
    planar_check: bool = True
    #: scene counts as planar when the homography keeps this fraction of the 5-point inliers
    planar_ratio: float = 0.8
    #: choose between the planar twins by continuity of the motion direction: among refined
    #: candidates costing at most this many times the best, the one nearest the previous
    #: pair's direction (0 = off: the homography normal nearest the optical axis decides)
    direction_prior_cost_ratio: float = 1.5
    #: refine each pair's rotation once more with its direction held at the chord's
    rotation_given_direction: bool = True
    #: body-frame direction of travel assumed where the tracker has no previous direction
    #: (the stream's start, each reset period, after a failed pair): the planar twins are
    #: then told apart by it as by the previous direction. A survey vehicle moves forward;
    #: (0, 0, 0) = none (the homography normal alone decides, and can pick the twin)
    cold_start_direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    #: Gauss–Newton iterations refining (R, t) on the Sampson error of the inliers (0 = off)
    refine_iterations: int = 8
    #: translation direction over a baseline of this many frames (1 = the pair only)
    direction_baseline_frames: int = 20
    #: write for each pair the direction of the chord centred on it (the trailing chord of the
    #: pair up to half a baseline later), its rotation held at that direction, instead of its
    #: own trailing chord: a manoeuvre turns the direction of travel in the body frame, which
    #: a trailing chord follows half a baseline late. A pair's motion is then written up to
    #: half a baseline of frames later
    direction_centred: bool = True
    #: cheirality test: points beyond this many baselines count as at infinity
    max_depth_baselines: float = 10000.0
    #: fewer inliers than this (after cheirality): failure
    min_inliers: int = 15
    #: median flow below this (px) means "no parallax": rotation only, translation unknown
    min_parallax_px: float = 0.3
    #: downscale factor applied to frames before tracking (1 = full size)
    downscale: int = 1

    def validate(self) -> None:
        if self.min_inliers < 5:
            raise ConfigError("estimate.camera.min_inliers must be ≥ 5 (the 5-point model)")
        if self.reset_period_s <= 0:
            raise ConfigError("estimate.camera.reset_period_s must be > 0")
        if self.downscale < 1:
            raise ConfigError("estimate.camera.downscale must be ≥ 1")


@dataclass(frozen=True)
class EstimateConfig:
    """Front-end parameters (paper Sec. IV, refs [11]–[14])."""

    sonar: SonarConfig = field(default_factory=SonarConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    #: what the readers need where the input lacks it: the ``[input]`` table (the config
    #: loader fills it in; ``uwfuse.config.load_config``)
    input: InputConfig = field(default_factory=InputConfig)

    def validate(self) -> None:
        self.sonar.validate()
        self.camera.validate()
