"""``uwfuse run``: one command from dive log to trajectory, metrics and report."""

from __future__ import annotations

import logging
from pathlib import Path

import click

from uwfuse.cli.options import (
    camera_topic_option,
    config_option,
    overwrite_option,
    show_progress,
    sonar_topic_option,
    verbosity_options,
    workers_option,
)

log = logging.getLogger("uwfuse")


@click.command(name="run")
@click.argument("input_path", metavar="INPUT", type=click.Path(path_type=Path))
@click.option(
    "-o",
    "--output",
    "run_dir",
    required=True,
    type=click.Path(path_type=Path),
    help="Run folder to create (estimates/, trajectory.csv, baselines/, report.html…).",
)
@click.option(
    "--ground-truth",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="ground_truth.csv (t, x_m…, degrees) or TUM file. Default: the mission "
    "folder's ground_truth.csv or a PoseStamped topic of the MCAP, if any.",
)
@workers_option
@camera_topic_option
@sonar_topic_option
@config_option
@overwrite_option
@verbosity_options
@click.pass_context
def command(
    ctx,
    input_path,
    run_dir,
    ground_truth,
    workers,
    camera_topic,
    sonar_topic,
    config_path,
    overwrite,
) -> None:
    """Estimate, fuse (fused and both single-sensor baselines), evaluate and report.

    INPUT is an .mcap file or a mission folder. Everything goes into RUN_DIR, including
    manifest.json (inputs with hashes, effective config, stage timings).
    """
    from uwfuse.pipeline import run_mission

    m = run_mission(
        input_path, run_dir, config_path=config_path, ground_truth=ground_truth,
        workers=workers, overwrite=overwrite, progress=show_progress(ctx),
        camera_topic=camera_topic, sonar_topic=sonar_topic,
    )  # fmt: skip
    t = m["stage_timings"]
    log.info(
        "run: %s in %.1f s (%s)",
        run_dir,
        sum(t.values()),
        ", ".join(f"{k} {v:.1f} s" for k, v in t.items()),
    )
