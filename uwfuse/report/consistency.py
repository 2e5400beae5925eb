"""The report's consistency paragraph: which noise table the run used and the pooled
per-factor check behind it (``uwfuse calibrate``), in place of a per-dive verdict."""

from __future__ import annotations

import html

from uwfuse.calibrate.shipped import CoverageCheck, check_for
from uwfuse.report.rundir import RunData, config_of

E = html.escape

#: factor type → what its row checks
FACTOR_LABELS = {
    "sonar_trans": "sonar translation (x, y)",
    "sonar_rot": "sonar rotation (yaw)",
    "camera_rot": "camera rotation",
    "camera_dir": "camera direction (across its step)",
}

ONE_DRAW = (
    "One dive's NEES is one draw, and its nodes are correlated: the curve above shows how the "
    "error compares with the covariance over the dive, not whether the covariances are "
    "consistent. That is checked over many pairs, per factor type, by "
    "<code>uwfuse calibrate</code>."
)


def _check_table(c: CoverageCheck) -> str:
    rows = "".join(
        f'<tr><td class="k">{E(FACTOR_LABELS.get(f, f))}</td><td>{c.pairs[f]}</td>'
        f"<td>{100 * c.before[f]:.1f}</td><td>{100 * c.after[f]:.1f}</td></tr>"
        for f in c.after
    )
    return (
        '<table class="calibration"><tr><th class="k">factor</th><th>pairs</th>'
        "<th>inside 95 %, paper's Table I [%]</th><th>inside 95 %, this table [%]</th></tr>"
        f"{rows}</table>"
    )


def consistency_section(data: RunData) -> str:
    """HTML: the noise table the run used (``fuse.noise`` of manifest.json's config) and the
    pooled per-factor check uwfuse ships for it, or that it has none."""
    fuse = config_of(data.manifest).get("fuse") or {}
    noise = fuse.get("noise")
    parts = ["<h3>Consistency of the noise model</h3>", f'<p class="meta">{ONE_DRAW}</p>']
    found = check_for(noise)
    if noise is None:
        parts.append("<p>No [fuse.noise] table recorded in manifest.json: no check to quote.</p>")
    elif found == "paper":
        parts.append(
            "<p>Noise table: <strong>the paper's Table I, uncalibrated</strong> (its variances "
            "were chosen on relative considerations, not fitted to this front end's errors): "
            "its σ and NEES have no calibration behind them. Run <code>uwfuse calibrate</code> "
            "on runs with ground truth for a fitted table.</p>"
        )
    elif isinstance(found, CoverageCheck):
        how = (
            f", chosen for the estimates' {found.image_px[0]}×{found.image_px[1]} camera "
            '(<code>[fuse] noise_table = "auto"</code>)'
            if fuse.get("noise_table") == "auto"
            else ""
        )
        parts.append(
            f"<p>Noise table: <strong>{E(found.name)}</strong>{how}, fitted on "
            f"{E(found.fitted_on)}. "
            f"Its check, on {E(found.checked_on)}: the share of each factor type's pairs whose "
            "error against the truth lies inside the model's 95 % ellipsoid (about 95 % if the "
            "model is consistent).</p>" + _check_table(found)
        )
    else:
        parts.append(
            "<p>Noise table: <strong>not one uwfuse ships</strong>. Its per-factor check is the "
            "one <code>uwfuse calibrate</code> printed when it fitted the table (and wrote as "
            "comments at the top of its noise.toml); a table not fitted that way is "
            "uncalibrated.</p>"
        )
    return "".join(parts)
