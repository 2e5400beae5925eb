"""Configuration of ``uwfuse estimate`` (the ``[estimate]`` table).

Nested frozen dataclasses; every field has a default, so an empty table is valid. Pixel
quantities refer to the image the tracker works on (the camera image; the sonar's Cartesian
tracking image). The sensor description the readers fall back on (mounts, intrinsics, fan
geometry) is the ``[input]`` table, :class:`~uwfuse.io.config.InputConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal

from uwfuse.errors import ConfigError
from uwfuse.io.config import InputConfig


@dataclass(frozen=True)
class SonarConfig:
    """Sonar front end: preprocessing, tracking image, 3-point rigid RANSAC (paper Sec. IV)."""

    RANGES: ClassVar = {
        "speckle_beam_fwhm_deg": "[0, 90]",
        "speckle_range_sigma_bins": "[0, 100]",
        "median_kernel": "[0, 255]",
        "surface_distance_m": "[0, 1000]",
        "ransac_threshold_px": "(0, 1000]",
        "min_inliers": "[3, 100000]",
    }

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
    #: log-compress intensities before normalising (for linear-amplitude uint16/32/float data)
    log_scale: bool = False
    #: where pixels are placed in metres: the sonar's own plane (x = r cos b, y = r sin b), or
    #: the imaged surface (a level plane above or below the vehicle, body axes), which removes
    #: the cos(elevation) shrink and the apparent motion of depth changes of a tilted fan;
    #: "auto": the surface when the fan centre is tilted more than 3° (sonar_image.AUTO_TILT_DEG)
    projection: Literal["auto", "sensor_plane", "surface_above", "surface_below"] = "auto"
    #: distance of the surface plane from the body origin, m (0 = from each ping's leading edge)
    surface_distance_m: float = 0.0
    #: inlier residual, px of the tracking image (converted to metres per frame)
    ransac_threshold_px: float = 1.5
    #: fewer inliers than this: the pair is a failure (written with 0 inliers)
    min_inliers: int = 12
    #: second pass (surface projection only): refit each pair in range/bearing with the
    #: camera's roll, pitch and climb over it, on a fitted plane height (uwfuse.estimate.
    #: sonar_aid); sonar_estimates.csv then carries it, sonar_only_estimates.csv the sonar
    #: alone. Off by default: it helps on survey legs and hurts in tight turns
    #: (docs/accuracy.md, "The camera-aided profile")
    camera_aid: bool = False
    #: what each ping is registered against: the ping before it ("consecutive", the paper),
    #: or the current keyframe, an earlier ping, for a longer baseline (uwfuse.estimate.
    #: sonar_keyframes; the rows then share their keyframe's t0, marked by the CSV's
    #: keyframe column)
    registration: Literal["consecutive", "keyframe"] = "consecutive"
    #: how a pair's motion is measured: corners tracked by LK and a rigid RANSAC fit ("lk",
    #: the paper), or that fit refined by direct registration of the whole despeckled views
    #: (ECC with a Euclidean motion on log intensity, uwfuse.estimate.sonar_dense); the
    #: inlier count stays the fit's
    method: Literal["lk", "ecc"] = "lk"

    def validate(self) -> None:
        if self.median_kernel > 1 and self.median_kernel % 2 == 0:
            raise ConfigError("estimate.sonar.median_kernel must be odd (or 0 for off)")


@dataclass(frozen=True)
class CameraConfig:
    """Camera front end: tracked corners, 5-point RANSAC (``cv2.findEssentialMat``)."""

    RANGES: ClassVar = {
        "flatfield_sigma_px": "(-inf, 1000]",
        "presmooth_sigma_px": "(-inf, 100]",
        "reset_period_s": "[0.5, 1e6]",
        "ransac_threshold_px": "(0, 100]",
        "direction_prior_cost_ratio": "[0, 100]",
        "cold_start_direction": "[-1, 1]",
        "refine_iterations": "[0, 1000]",
        "min_inliers": "[5, 100000]",
        "downscale": "[1, 64]",
    }

    #: illumination flat-field before tracking: divide by a Gaussian blur of this σ, px
    #: (0 = image width / 64, < 0 = off); removes the lamp's fixed-in-image light field
    #: (up to 1000 px)
    flatfield_sigma_px: float = 0.0
    #: Gaussian smoothing of the (flat-fielded) tracking image, σ px (0 = image width / 400,
    #: 1.6 px at 640; < 0 = off; up to 100 px), against the sensor's pixel noise, which makes
    #: LK read the flow short (and so the rotation in turns)
    presmooth_sigma_px: float = 0.0
    #: drop all tracks and re-detect at every multiple of this many seconds of stream time;
    #: makes results independent of how the stream is split over --workers (at least 0.5 s:
    #: each reset costs a fresh corner detection and a cold start of the direction)
    reset_period_s: float = 10.0
    #: RANSAC inlier threshold, px (Sampson distance, converted to normalised units by fx)
    ransac_threshold_px: float = 1.0
    #: choose between the planar twins by continuity of the motion direction: among refined
    #: candidates costing at most this many times the best, the one nearest the previous
    #: pair's direction (0 = off: the homography normal nearest the optical axis decides)
    direction_prior_cost_ratio: float = 1.5
    #: body-frame direction of travel assumed where the tracker has no previous direction
    #: (the stream's start, each reset period, after a failed pair): the planar twins are
    #: then told apart by it as by the previous direction. A survey vehicle moves forward;
    #: (0, 0, 0) = none (the homography normal alone decides, and can pick the twin)
    cold_start_direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    #: Gauss–Newton iterations refining (R, t) on the Sampson error of the inliers (0 = off)
    refine_iterations: int = 8
    #: write for each pair the direction of the chord centred on it (the trailing chord of the
    #: pair up to half a baseline later; the baseline: camera.DIRECTION_BASELINE_S of stream
    #: time), its rotation held at that direction, instead of its
    #: own trailing chord: a manoeuvre turns the direction of travel in the body frame, which
    #: a trailing chord follows half a baseline late. A pair's motion is then written up to
    #: half a baseline later
    direction_centred: bool = True
    #: fewer inliers than this (after cheirality): failure
    min_inliers: int = 15
    #: downscale factor applied to frames before tracking (1 = full size)
    downscale: int = 1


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
