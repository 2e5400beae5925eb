"""The noise tables uwfuse ships and the pooled per-factor check behind each.

A run's consistency verdict comes from the calibration's pooled check (thousands of pairs on
dives not used for the fit), not from the run's own NEES (one dive is one draw, its nodes are
correlated). :func:`check_for` names the table a run used by its ``[fuse.noise]`` values.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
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
    #: the camera image size (width, height) px of the dives it was fitted on
    image_px: tuple[int, int]
    fitted_on: str
    checked_on: str
    noise: Mapping[str, float | tuple[float, ...]]
    pairs: Mapping[str, int]
    before: Mapping[str, float]
    after: Mapping[str, float]


#: sample_data/calibrated_320x240.toml, fitted by ``uwfuse calibrate`` with the paper's table
#: as the base: the default for ``uwfuse estimate``'s estimates from a 320×240 camera.
CALIBRATED_320X240 = CoverageCheck(
    name="sample_data/calibrated_320x240.toml (calibrated on uwfuse's own front ends)",
    image_px=(320, 240),
    fitted_on="12 simulated dives (nominal and turns, seeds 200-211, 20 s, 320x240)",
    checked_on="12 simulated dives not used for the fit (nominal and turns, seeds 100-111, "
    "20 s, 320x240)",
    noise={
        "inlier_threshold": 200,
        "sonar_trans_var_max": 0.0757361183998821,
        "sonar_trans_var_min": 0.0018331843642664495,
        "sonar_rot_var_max": 0.00032092200332655725,
        "sonar_rot_var_min": 3.5831868218904377e-06,
        "camera_trans_mult_max": 1.0,
        "camera_trans_mult_min": 0.0018331843642664495,
        "camera_rot_var_max": 0.001,
        "camera_rot_var_min": 2.502704920307162e-07,
        "camera_direction_sd_deg": 1.2756324428582346,
        "camera_across_var_min": 5.422961463239593e-09,
        "camera_across_sd_per_rad_m": 0.10157854537024551,
        "camera_vertical_bias_deg": 0.6917599796047829,
        "camera_rot_bias_deg_per_s": (0.0563684949335199, 0.15548932812224087, 0.05756633785567247),
    },
    pairs={"sonar_trans": 1198, "sonar_rot": 1198, "camera_rot": 7057, "camera_dir": 7057},
    before={"sonar_trans": 0.626, "sonar_rot": 0.983, "camera_rot": 1.0, "camera_dir": 0.981},
    after={"sonar_trans": 0.966, "sonar_rot": 0.958, "camera_rot": 0.911, "camera_dir": 0.935},
)

#: sample_data/calibrated_640x480.toml: the same fit on 640×480 dives. The camera's per-pair
#: errors shrink with the image size, so each size has its own table.
CALIBRATED_640X480 = CoverageCheck(
    name="sample_data/calibrated_640x480.toml (calibrated on uwfuse's own front ends, 640x480)",
    image_px=(640, 480),
    fitted_on="12 simulated dives (nominal and turns, seeds 200-211, 20 s, 640x480)",
    checked_on="12 simulated dives not used for the fit (nominal and turns, seeds 100-111, "
    "20 s, 640x480)",
    noise={
        "inlier_threshold": 200,
        "sonar_trans_var_max": 0.0757361183998821,
        "sonar_trans_var_min": 0.0018331843642664495,
        "sonar_rot_var_max": 0.00032092200332655725,
        "sonar_rot_var_min": 3.5831868218904377e-06,
        "camera_trans_mult_max": 1.0,
        "camera_trans_mult_min": 0.0018331843642664495,
        "camera_rot_var_max": 0.001,
        "camera_rot_var_min": 5.6426933021583877e-08,
        "camera_direction_sd_deg": 0.29321914879349975,
        "camera_across_var_min": 5.289709568746949e-09,
        "camera_across_sd_per_rad_m": 0.0446972189668743,
        "camera_vertical_bias_deg": 0.1042863071835109,
        "camera_rot_bias_deg_per_s": (
            0.02263348950254822,
            0.037773181289278354,
            0.0066882366987651345,
        ),
    },
    pairs={"sonar_trans": 1198, "sonar_rot": 1198, "camera_rot": 7178, "camera_dir": 7178},
    before={"sonar_trans": 0.626, "sonar_rot": 0.983, "camera_rot": 1.0, "camera_dir": 1.0},
    after={"sonar_trans": 0.966, "sonar_rot": 0.958, "camera_rot": 0.956, "camera_dir": 0.958},
)

SHIPPED = (CALIBRATED_320X240, CALIBRATED_640X480)


def _close(a: object, b: object) -> bool:
    """Config values equal (numbers to 1e-6 relative, arrays element by element)."""
    if isinstance(b, tuple | list):
        return isinstance(a, tuple | list) and len(a) == len(b) and all(map(_close, a, b))
    return math.isclose(float(a), float(b), rel_tol=1e-6)  # type: ignore[arg-type]


def _same(noise: Mapping, ref: Mapping) -> bool:
    try:
        return all(_close(noise[k], v) for k, v in ref.items())
    except (KeyError, TypeError, ValueError):
        return False


def table_for(image_px: Sequence[int] | None) -> CoverageCheck | None:
    """The shipped table calibrated at camera image size ``image_px`` ((width, height) px),
    None for any other size."""
    try:
        w, h = (int(v) for v in image_px)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        return None
    return next((c for c in SHIPPED if c.image_px == (w, h)), None)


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
