"""Configuration of ``uwfuse fuse`` (the [fuse] table): every constant of the paper.

Defaults equal the paper (Sec. V, Eq. 8 and 11, Tables I–II). Variances are in GTSAM tangent
units: rad² for rotation, m² for translation (docs/design.md: the paper's numbers taken as those
units). Each class's ``RANGES`` gives the valid interval of its numbers (``uwfuse.config``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar, Literal

from uwfuse.config_schema import check_tree
from uwfuse.errors import ConfigError

#: a variance (or a multiplier of one): positive, at most 1e6
_VAR = "[1e-20, 1e6]"


#: every sensor a graph may hold, in their fixed order: the two whose motions make the chain
#: of nodes, then the vehicle's own navigation sensors (absolute factors on its nodes)
SENSORS = ("sonar", "camera", "depth", "attitude", "dvl", "ins")
MOTION_SENSORS = ("sonar", "camera")


def sensor_order(sensors: tuple[str, ...]) -> tuple[str, ...]:
    """The known sensors among ``sensors``, in the fixed order of :data:`SENSORS`."""
    return tuple(s for s in SENSORS if s in sensors)


def motion_sensors(sensors: tuple[str, ...]) -> tuple[str, ...]:
    """The sonar and/or camera among ``sensors`` (the graph's between-factors)."""
    return tuple(s for s in MOTION_SENSORS if s in sensors)


@dataclass(frozen=True)
class DepthFactorConfig:
    """Absolute depth factors (:mod:`uwfuse.fuse.nav_factors`), interpolated to the nodes."""

    RANGES: ClassVar = {
        "sigma_m": "(0, 1000]",
        "max_gap_s": "(0, 3600]",
        "lever_arm_m": "[-100, 100]",
    }

    #: σ of a depth sample whose input gives none, m: a Keller Series 33X class pressure
    #: transducer, 0.01 % of a 300 m full scale
    sigma_m: float = 0.03
    #: two samples further apart than this interpolate no node between them (a gap), s
    max_gap_s: float = 1.0
    #: position of the depth sensor in the body frame (FRD), m
    lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class AttitudeFactorConfig:
    """Absolute roll/pitch factors (:mod:`uwfuse.fuse.nav_factors`), interpolated to the
    nodes."""

    RANGES: ClassVar = {
        "sigma_deg": "(0, 90]",
        "max_gap_s": "(0, 3600]",
        "bias_sigma_deg": "[0, 90]",
        "bias_time_s": "(0, 1e6]",
    }

    #: σ of roll and pitch (the gravity direction), deg: a MEMS AHRS of the Xsens MTi-630
    #: class (0.25° RMS dynamic, noise and slow bias together)
    sigma_deg: float = 0.25
    #: two samples further apart than this interpolate no node between them (a gap), s
    max_gap_s: float = 1.0
    #: σ of the slow part of the roll/pitch error (a bias, first-order Gauss–Markov), deg,
    #: that the samples within `bias_time_s` share: each factor's variance is then σ² +
    #: bias² · n (n: the factors within one correlation time, at most all of them), so together
    #: they hold the bias once, not once per sample (0: every sample independent); with it
    #: set, `sigma_deg` is the fast part (the Xsens MTi-630 class: 0.1° noise, 0.2° bias)
    bias_sigma_deg: float = 0.0
    #: correlation time of that bias, s (the Xsens MTi-630 class: minutes)
    bias_time_s: float = 300.0
    #: Check the camera's rotations against the roll and pitch over each second; where they
    #: disagree by far more than both sensors' noise, the robust camera pairs keep only
    #: their yaw and horizontal direction (fused runs with the camera and the attitude;
    #: camera-only runs are not checked)
    check_camera: bool = True


@dataclass(frozen=True)
class DvlFactorConfig:
    """DVL translation factors (:mod:`uwfuse.fuse.nav_factors`): the locked velocity
    integrated over each camera interval."""

    RANGES: ClassVar = {
        "sigma_mps": "(0, 10]",
        "scale_sigma": "[0, 1]",
        "max_gap_s": "(0, 3600]",
    }

    #: σ of one velocity sample per axis, m/s: a Nortek DVL500 / Teledyne Pathfinder class
    #: DVL (a few mm/s single-ping noise)
    sigma_mps: float = 0.005
    #: σ of its scale error, a fraction of the speed (the class's ±0.1–0.5 % long-term
    #: accuracy), added to ``sigma_mps`` in quadrature
    scale_sigma: float = 0.005
    #: two locked samples further apart than this give no factor to the intervals between
    #: them (an outage), s
    max_gap_s: float = 1.0
    #: Scale the sonar's horizontal steps outside the DVL's lock to the locked DVL's speed
    #: (one factor per dive, measured inside the lock), so the sonar (and the camera's Eq. 8
    #: scale from it) carries the DVL's scale through its outages.
    scale_sonar: bool = True


@dataclass(frozen=True)
class InsFactorConfig:
    """INS increment factors (:mod:`uwfuse.fuse.nav_factors`): the vehicle's solution between
    consecutive nodes, only its parts no raw sensor in the graph holds."""

    RANGES: ClassVar = {
        "yaw_drift_deg_per_h": "(0, 3600]",
        "bias_time_s": "(0, 1e6]",
        "max_gap_s": "(0, 3600]",
    }

    #: heading drift of the INS, deg/h: a MEMS gyro's in-run bias instability (Xsens MTi-630
    #: class, 8–10 °/h), magnetic heading off
    yaw_drift_deg_per_h: float = 10.0
    #: time over which that bias is taken as constant, s
    bias_time_s: float = 600.0
    #: two solution samples further apart than this give no factor between them, s
    max_gap_s: float = 1.0


@dataclass(frozen=True)
class NoiseConfig:
    """Noise model endpoints (Table II) and the inlier threshold (Eq. 11)."""

    RANGES: ClassVar = {
        "inlier_threshold": "[1, 1000000]",
        "sonar_trans_var_max": _VAR,
        "sonar_trans_var_min": _VAR,
        "sonar_rot_var_max": _VAR,
        "sonar_rot_var_min": _VAR,
        "camera_trans_mult_max": _VAR,
        "camera_trans_mult_min": _VAR,
        "camera_rot_var_max": _VAR,
        "camera_rot_var_min": _VAR,
        "unobserved_var": "[1e-20, 1e12]",
        "camera_direction_sd_deg": "[0, 90)",
        "camera_across_var_min": _VAR,
        "camera_across_sd_per_rad_m": "[0, 100]",
        "camera_vertical_bias_deg": "[0, 90)",
        "camera_bias_time_s": "(0, 1e6]",
        "camera_rot_bias_deg_per_s": "[0, 100]",
    }

    #: Inliers at or above which an estimate is "robust" (Sec. V: 200).
    inlier_threshold: int = 200
    #: Sonar translational variance at 0 and ≥ threshold inliers, m² (Table I/II).
    sonar_trans_var_max: float = 1e-2
    sonar_trans_var_min: float = 1e-4
    #: Sonar rotational (yaw) variance at 0 and ≥ threshold inliers, rad² (Table I/II).
    sonar_rot_var_max: float = 1e-3
    sonar_rot_var_min: float = 1e-5
    #: Camera-only translational noise multiplier at 0 and ≥ threshold inliers (Eq. 13's
    #: camNoise: 1 → 1e-4), combined with the sonar variance by a geometric mean.
    camera_trans_mult_max: float = 1.0
    camera_trans_mult_min: float = 1e-4
    #: Camera rotational variance at 0 and ≥ threshold inliers, rad² (Table I/II).
    camera_rot_var_max: float = 1e-3
    camera_rot_var_min: float = 1e-5
    #: Variance given to the axes a sonar factor does not observe (z, roll, pitch): large
    #: enough to add no information, m² and rad².
    unobserved_var: float = 1e6
    #: > 0: a robust camera pair's translation (its direction times the sonar's scale) gets
    #: Eq. 13's variance along the direction (the scale's) and the direction's own error
    #: across it, max((|t| · tan(this))², ``camera_across_var_min``) m²: the camera
    #: direction's own error, deg (set it to your estimator's typical direction error; the
    #: floor binds for steps below 1 mm / tan(this)). 0 = Eq. 13 on all three axes, the paper
    #: (Tables II–III), which ties the direction's error to the sonar's translation
    #: (docs/design.md, "Departures from the paper")
    camera_direction_sd_deg: float = 1.0
    camera_across_var_min: float = 1e-6
    #: the direction's error across the step grows with the pair's rotation: this many
    #: metres of standard deviation per radian turned, added in quadrature (0 = none;
    #: ``calibrate`` fits it)
    camera_across_sd_per_rad_m: float = 0.0
    #: σ of the slow part of the camera direction's vertical error (its elevation, shared
    #: by the pairs within ``camera_bias_time_s``), deg: a robust pair's variance across its
    #: step in the vertical gets (|t| · tan(this))² · n, n the camera pairs within that time
    #: (at most all), so the pairs hold the bias once. 0 = every pair independent
    camera_vertical_bias_deg: float = 0.0
    #: correlation time of that bias (and of the camera rotation's below), s
    camera_bias_time_s: float = 300.0
    #: σ of the slow part of the camera's rotation rate error on the body's x, y, z (a rate
    #: bias its pairs within ``camera_bias_time_s`` share), deg/s: each interval's rotation
    #: variance on that axis gets (Δt · b)² · n, n the intervals within that time (at most
    #: all), so the chain holds the bias once. 0 = every pair independent
    camera_rot_bias_deg_per_s: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def validate(self) -> None:
        check_tree(self, "fuse.noise")
        for a in ("sonar_trans_var", "sonar_rot_var", "camera_trans_mult", "camera_rot_var"):
            if getattr(self, f"{a}_min") > getattr(self, f"{a}_max"):
                raise ConfigError(f"config key 'fuse.noise.{a}_min' must be ≤ '{a}_max'")


@dataclass(frozen=True)
class PriorConfig:
    """Prior factor on the first node: pose and variances (rotation rad², translation m²)."""

    RANGES: ClassVar = {
        "x_m": "[-1e7, 1e7]",
        "y_m": "[-1e7, 1e7]",
        "z_m": "[-1e7, 1e7]",
        "roll_deg": "[-360, 360]",
        "pitch_deg": "[-360, 360]",
        "yaw_deg": "[-360, 360]",
        "rot_var": _VAR,
        "trans_var": _VAR,
    }

    #: Start position in the world frame (NED), m.
    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0
    #: Start attitude (Z-Y-X Euler angles of the body in the world frame), deg.
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yaw_deg: float = 0.0
    #: Variances of the prior: rotation, rad²; translation, m².
    rot_var: float = 1e-10
    trans_var: float = 1e-10

    def validate(self) -> None:
        check_tree(self, "fuse.prior")


@dataclass(frozen=True)
class OptimizerConfig:
    """Levenberg–Marquardt settings (GTSAM ``LevenbergMarquardtParams``)."""

    RANGES: ClassVar = {
        "max_iterations": "[1, 100000]",
        "relative_error_tol": "[0, 1]",
        "absolute_error_tol": "[0, 1e30]",
        "stack_mib": "[8, 65536]",
    }

    #: Levenberg–Marquardt iterations at most.
    max_iterations: int = 100
    #: Stop when an iteration lowers the error by less than this share (GTSAM's default).
    relative_error_tol: float = 1e-5
    #: Absolute stop; 0 judges convergence relatively only, so scaling every variance by a
    #: constant gives the same solution (and covariances scaled by that constant).
    absolute_error_tol: float = 0.0
    #: GTSAM linear solver inside LM (``LevenbergMarquardtParams.setLinearSolverType``).
    linear_solver: Literal[
        "SEQUENTIAL_CHOLESKY", "MULTIFRONTAL_CHOLESKY", "SEQUENTIAL_QR", "MULTIFRONTAL_QR"
    ] = "SEQUENTIAL_CHOLESKY"
    #: Marginals from the QR factors: "chain" (backward recursion over the sequential Bayes
    #: net, the fast default) or "bayes_tree" (GTSAM's ``GaussianBayesTree.marginalCovariance``
    #: per node; the same numbers, but it can report an indeterminate system on very long
    #: chains with the anisotropic camera variance, where "chain" does not).
    marginals: Literal["chain", "bayes_tree"] = "chain"
    #: Stack for the thread that runs GTSAM's recursive elimination, MiB (GTSAM recurses
    #: once per Bayes-tree level; the default 8 MiB overflows near 100k chained nodes).
    stack_mib: int = 1024

    def validate(self) -> None:
        if self.max_iterations < 1:
            raise ConfigError("config key 'fuse.optimizer.max_iterations' must be ≥ 1")
        if self.stack_mib < 8:
            raise ConfigError("config key 'fuse.optimizer.stack_mib' must be ≥ 8")


@dataclass(frozen=True)
class FuseConfig:
    """Everything ``uwfuse fuse`` uses; the TOML table ``[fuse]``."""

    RANGES: ClassVar = {
        "scale_guard": "(0, 1)",
        "camera_lever_arm_m": "[-100, 100]",
        "sonar_min_inliers": "[0, 1000000]",
    }

    #: Eq. 8 guard: a unit-direction component below this is not divided by (paper: 0.1).
    scale_guard: float = 0.1
    #: Sensors whose factors enter the graph: "sonar" and/or "camera" (the chain of nodes),
    #: and "depth", "attitude", "dvl", "ins" (the vehicle's own, where the estimates folder
    #: has their depth.csv / attitude.csv / dvl.csv / nav.csv; listed but absent, they are
    #: left out).
    sensors: tuple[str, ...] = SENSORS
    #: Camera lens position in the body frame, m (FRD). The camera's direction is that of the
    #: lens, which in a turn also swings by (I − R)·p about the body origin; Eq. 8's scale
    #: and the factor take it out. Unset: from the estimates folder's manifest.json (where
    #: ``uwfuse estimate`` records the mount it used), else 0 (the paper: no lever arm).
    camera_lever_arm_m: tuple[float, float, float] | None = None
    #: A tilted sonar fan reads the body's heave as a surge (a descent away from the ice above
    #: lengthens every range): where the sonar CSV gives each pair's heave columns, the
    #: camera's heave (its direction's z times Eq. 8's scale) is taken out of the sonar's x,
    #: y, yaw, in the scale and in the sonar factor (not in a sonar-only run).
    sonar_heave_correction: bool = True
    #: With the camera in the graph, a sonar pair with motion but fewer inliers than this,
    #: over which the camera is robust on average (its intervals' inliers, 0 where it has no
    #: motion, average ≥ noise.inlier_threshold), has its translation held at the latest
    #: robust sonar velocity and keeps its own yaw, both at the largest variance; before the
    #: first robust sonar pair there is none to hold, and a weak pair is used as measured (the
    #: paper's rule).
    #: 0: every pair as measured (the paper). Not in a sonar-only run.
    sonar_min_inliers: int = 50
    #: The camera factor in a graph that also holds the sonar, whose robust velocity gave the
    #: camera its scale (Eq. 8). "direction": the camera constrains rotation and the
    #: translation across its direction only; along it the variance is ``unobserved_var``, so
    #: the sonar's scale is counted once (fused along-track variance: the sonar's). "paper":
    #: Eq. 13's translation variance along the direction too, as if the scale were an
    #: independent measurement (Table III, Fig. 7: the along-track variance halves). A
    #: camera-only run always has the paper's factor (no sonar factor to count the scale).
    camera_factor: Literal["direction", "paper"] = "direction"
    #: Which ``[fuse.noise]`` table the run uses. "auto": for estimates written by uwfuse's
    #: own front ends (``uwfuse estimate``) at a camera image size a shipped table was
    #: calibrated on (320×240, 640×480), that table (``sample_data/calibrated_*.toml``); for
    #: any other estimates the ``[fuse.noise]`` values (by default the paper's Table I).
    #: "config": the ``[fuse.noise]`` values as given. A config file with a ``[fuse.noise]``
    #: table and no ``noise_table`` reads as "config".
    noise_table: Literal["auto", "config"] = "auto"
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    prior: PriorConfig = field(default_factory=PriorConfig)
    optimizer: OptimizerConfig = field(default_factory=OptimizerConfig)
    depth: DepthFactorConfig = field(default_factory=DepthFactorConfig)
    attitude: AttitudeFactorConfig = field(default_factory=AttitudeFactorConfig)
    dvl: DvlFactorConfig = field(default_factory=DvlFactorConfig)
    ins: InsFactorConfig = field(default_factory=InsFactorConfig)

    def validate(self) -> None:
        if not 0 < self.scale_guard < 1:
            raise ConfigError("config key 'fuse.scale_guard' must be in (0, 1)")
        if not 0 <= self.sonar_min_inliers <= self.noise.inlier_threshold:
            raise ConfigError(
                "config key 'fuse.sonar_min_inliers' must be in [0, fuse.noise.inlier_threshold]"
            )
        arm = self.camera_lever_arm_m
        if arm is not None and (len(arm) != 3 or not all(math.isfinite(v) for v in arm)):
            raise ConfigError("config key 'fuse.camera_lever_arm_m' must be 3 finite numbers (m)")
        bad = [s for s in self.sensors if s not in SENSORS]
        if bad or not motion_sensors(self.sensors):
            raise ConfigError(
                f"config key 'fuse.sensors' must list 'sonar' and/or 'camera' (and may add "
                f"'depth', 'attitude', 'dvl', 'ins'), got {list(self.sensors)}"
            )
