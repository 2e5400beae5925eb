"""``uwfuse calibrate``: run folders with ground truth → the ``[fuse.noise]`` table."""

from __future__ import annotations

import logging
from pathlib import Path

import click

from uwfuse.cli import options

log = logging.getLogger("uwfuse")


@click.command(name="calibrate")
@click.argument("run_dirs", nargs=-1, required=True, type=click.Path(path_type=Path))
@options.output_file_option(
    "noise.toml", "TOML file with the fitted [fuse.noise] table (for fuse / run --config)."
)
@click.option(
    "--holdout",
    multiple=True,
    type=click.Path(path_type=Path),
    help="Run folder checked but not fitted on (repeatable); default: the fitted runs.",
)
@options.file_option(
    "--plot", help="Also write a PNG of each factor's errors against inliers with both models."
)
@options.config_option
@options.overwrite_option
@options.verbosity_options
def command(run_dirs, output, holdout, plot, config_path, overwrite) -> None:
    """Fit each sensor's inlier-to-variance curve (Eq. 11) to runs with ground truth.

    RUN_DIR are `uwfuse run` folders (estimates/*.csv and ground_truth.csv); they are pooled.
    The fit is maximum likelihood under a Student-t, scaled so 95 % of the pairs lie in the
    model's 95 % ellipsoid. Prints the fit and each factor's coverage under the base table
    (--config's, else the default) and the fitted one.
    """
    from uwfuse.calibrate import calibrate_runs, noise_toml
    from uwfuse.config import load_config
    from uwfuse.io.atomic import check_overwrite

    outs = [output] + ([plot] if plot else [])
    check_overwrite(outs, overwrite)
    base = load_config(config_path)["fuse"].noise
    cal = calibrate_runs(list(run_dirs), base, list(holdout) or None)
    output.write_text(noise_toml(cal.noise, cal, len(run_dirs)), encoding="utf-8")
    for f, fit in cal.fits.items():
        click.echo(f"{f}: {fit}")
    click.echo("factor         pairs  inside 95 % (base → fitted)")
    for f in cal.before:
        click.echo(f"{f:<14} {cal.pairs[f]:>5}  {cal.before[f]:6.1%} → {cal.after[f]:6.1%}")
    if plot:
        from uwfuse.calibrate.plot import plot_calibration

        plot_calibration(cal, base, plot)
    log.info("calibrate: wrote %s", output)
