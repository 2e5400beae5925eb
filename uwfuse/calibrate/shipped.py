"""The noise tables uwfuse ships and the pooled per-factor check behind each.

A run's consistency verdict comes from the calibration's pooled check (thousands of pairs on
dives not used for the fit), not from the run's own NEES (one dive is one draw, its nodes are
correlated). :func:`check_for` names the table a run used by its ``[fuse.noise]`` values.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

#: Table I of the paper (Sec. V): chosen "based on relative considerations", not calibrated.
PAPER_TABLE_I = {
    "inlier_threshold": 200,
    "sonar_trans_var_max": 1e-2,
    "sonar_trans_var_min": 1e-4,
    "sonar_rot_var_max": 1e-3,
    "sonar_rot_var_min": 1e-5,
    "camera_trans_mult_max": 1.0,
    "camera_trans_mult_min": 1e-4,
    "camera_rot_var_max": 1e-3,
    "camera_rot_var_min": 1e-5,
}


@dataclass(frozen=True)
class CoverageCheck:
    """One shipped table's pooled check: per factor type, the pairs checked and their share
    inside the model's 95 % ellipsoid under the paper's Table I (``before``) and this table
    (``after``); a consistent model holds about 95 %."""

    name: str
    fitted_on: str
    checked_on: str
    noise: Mapping[str, float]
    pairs: Mapping[str, int]
    before: Mapping[str, float]
    after: Mapping[str, float]


#: sample_data/calibrated_320x240.toml, fitted by ``uwfuse calibrate`` with the paper's table
#: as the base (the default [fuse.noise] keeps Table I's variances).
CALIBRATED_320X240 = CoverageCheck(
    name="sample_data/calibrated_320x240.toml (calibrated on uwfuse's own front ends)",
    fitted_on="12 simulated dives (nominal and turns, seeds 200-211, 20 s, 320x240)",
    checked_on="12 simulated dives not used for the fit (nominal and turns, seeds 100-111, "
    "20 s, 320x240)",
    noise={
        "inlier_threshold": 200,
        "sonar_trans_var_max": 0.07633235133007316,
        "sonar_trans_var_min": 0.0018692086375835016,
        "sonar_rot_var_max": 0.00030318874643928725,
        "sonar_rot_var_min": 3.3387575910947217e-06,
        "camera_trans_mult_max": 1.0,
        "camera_trans_mult_min": 0.0018692086375835016,
        "camera_rot_var_max": 0.001,
        "camera_rot_var_min": 2.6486958828189866e-07,
        "camera_direction_sd_deg": 1.278991595536248,
        "camera_across_var_min": 5.872241238909761e-10,
        "camera_across_sd_per_rad_m": 0.10015686260909183,
        "camera_vertical_bias_deg": 0.6909569241166943,
    },
    pairs={"sonar_trans": 1198, "sonar_rot": 1198, "camera_rot": 7058, "camera_dir": 7058},
    before={"sonar_trans": 0.625, "sonar_rot": 0.982, "camera_rot": 1.0, "camera_dir": 1.0},
    after={"sonar_trans": 0.967, "sonar_rot": 0.959, "camera_rot": 0.944, "camera_dir": 0.963},
)

#: sample_data/calibrated_640x480.toml: the same fit on 640×480 dives. The camera's per-pair
#: errors shrink with the image size, so each size has its own table.
CALIBRATED_640X480 = CoverageCheck(
    name="sample_data/calibrated_640x480.toml (calibrated on uwfuse's own front ends, 640x480)",
    fitted_on="12 simulated dives (nominal and turns, seeds 200-211, 20 s, 640x480)",
    checked_on="12 simulated dives not used for the fit (nominal and turns, seeds 100-111, "
    "20 s, 640x480)",
    noise={
        "inlier_threshold": 200,
        "sonar_trans_var_max": 0.07633235133007316,
        "sonar_trans_var_min": 0.0018692086375835016,
        "sonar_rot_var_max": 0.00030318874643928725,
        "sonar_rot_var_min": 3.3387575910947217e-06,
        "camera_trans_mult_max": 1.0,
        "camera_trans_mult_min": 0.0018692086375835016,
        "camera_rot_var_max": 0.001,
        "camera_rot_var_min": 5.562203802726971e-08,
        "camera_direction_sd_deg": 0.29555326791679176,
        "camera_across_var_min": 5.448400110853527e-09,
        "camera_across_sd_per_rad_m": 0.04409823003612687,
        "camera_vertical_bias_deg": 0.12098777296748267,
    },
    pairs={"sonar_trans": 1198, "sonar_rot": 1198, "camera_rot": 7178, "camera_dir": 7178},
    before={"sonar_trans": 0.625, "sonar_rot": 0.982, "camera_rot": 1.0, "camera_dir": 1.0},
    after={"sonar_trans": 0.967, "sonar_rot": 0.959, "camera_rot": 0.954, "camera_dir": 0.957},
)

SHIPPED = (CALIBRATED_320X240, CALIBRATED_640X480)


def _same(noise: Mapping, ref: Mapping) -> bool:
    try:
        return all(math.isclose(float(noise[k]), float(v), rel_tol=1e-6) for k, v in ref.items())
    except (KeyError, TypeError, ValueError):
        return False


def check_for(noise: Mapping | None) -> CoverageCheck | str | None:
    """The shipped table whose values ``noise`` (a ``[fuse.noise]`` mapping) has, with its
    check; the string ``"paper"`` for the paper's Table I variances (uncalibrated); None for
    any other table (its check is the one ``uwfuse calibrate`` printed and wrote into its
    noise.toml)."""
    if not isinstance(noise, Mapping):
        return None
    for c in SHIPPED:
        if _same(noise, c.noise):
            return c
    return "paper" if _same(noise, PAPER_TABLE_I) else None
