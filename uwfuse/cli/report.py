"""``uwfuse report RUN_DIR``: regenerate report.html and figures/*.png from a run folder."""

from __future__ import annotations

import logging

import click

from uwfuse.cli.options import verbosity_options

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
@verbosity_options
def command(run_dir: str, output: str | None) -> None:
    """Regenerate the report of a run folder written by `uwfuse run`.

    Reads trajectory.csv (+ trajectory_cov.npy), baselines/, estimates/, ground_truth.csv,
    metrics.json and manifest.json where present, redraws RUN_DIR/figures/*.png and writes one
    self-contained HTML file (figures embedded, opens offline). Missing pieces are skipped and
    listed in the report; a folder without trajectory.csv is an error.
    """
    from uwfuse.io.atomic import output_lock
    from uwfuse.report import write_report

    with output_lock(run_dir):  # the lock `uwfuse run` holds on the folder
        path = write_report(run_dir, output)
    log.info("wrote %s", path)
