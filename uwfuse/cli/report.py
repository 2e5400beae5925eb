"""``uwfuse report RUN_DIR``: regenerate report.html and figures/*.png from a run folder."""

from __future__ import annotations

import logging

import click

from uwfuse.cli.options import overwrite_option, verbosity_options

log = logging.getLogger("uwfuse")


@click.command(name="report")
@click.argument("run_dir", type=click.Path(path_type=str))
@click.option(
    "-o",
    "--output",
    "output",
    type=click.Path(dir_okay=False, path_type=str),
    default=None,
    help="Where to write the HTML report.  [default: RUN_DIR/report.html]",
)
@overwrite_option
@verbosity_options
def command(run_dir: str, output: str | None, overwrite: bool) -> None:
    """Regenerate the report of a run folder written by `uwfuse run`.

    Reads trajectory.csv (+ trajectory_cov.npy), baselines/, estimates/, ground_truth.csv,
    metrics.json and manifest.json where present, redraws RUN_DIR/figures/*.png and writes one
    self-contained HTML file (figures embedded, opens offline). Missing pieces are skipped and
    listed in the report; a folder without trajectory.csv is an error. An existing report
    (RUN_DIR/report.html or the -o file) is replaced only with --overwrite; RUN_DIR/figures/
    is redrawn with every report.
    """
    from pathlib import Path

    from uwfuse.io.atomic import check_overwrite, output_lock
    from uwfuse.report import write_report

    with output_lock(run_dir):  # the lock `uwfuse run` holds on the folder
        target = Path(output) if output is not None else Path(run_dir) / "report.html"
        check_overwrite([target], overwrite)
        path = write_report(run_dir, output)
    log.info("wrote %s", path)
