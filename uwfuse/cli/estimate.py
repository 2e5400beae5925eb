"""``uwfuse estimate``: dive log (MCAP or mission folder) → per-pair motion estimate CSVs."""

from __future__ import annotations

from pathlib import Path

import click

from uwfuse.cli.options import (
    FiniteFloat,
    config_option,
    output_folder_option,
    overwrite_option,
    show_progress,
    topic_options,
    verbosity_options,
    workers_option,
)


def _seconds_option(flag: str, dest: str, help: str, default=None, zero_ok: bool = False):
    """An option of a time in seconds: finite and > 0 (≥ 0 with ``zero_ok``)."""
    bound = FiniteFloat(min=0, min_open=not zero_ok)
    return click.option(flag, dest, type=bound, default=default, show_default=True, help=help)


@click.command(name="estimate")
@click.argument("input_path", metavar="INPUT", type=click.Path(path_type=str))
@output_folder_option(
    "out_dir", "Folder for sonar_estimates.csv, camera_estimates.csv and manifest.json."
)
@topic_options
@config_option
@workers_option
@_seconds_option(
    "--start",
    "start_s",
    "Skip frames before this time, s from the first camera/sonar frame.",
    zero_ok=True,
)
@_seconds_option("--end", "end_s", "Stop at this time, s from the first camera/sonar frame.")
@_seconds_option(
    "--max-gap",
    "max_gap_s",
    "Frame pairs further apart than this (s) are written with 0 inliers (warning: gap).",
    default=2.0,
)
@click.option(
    "--resume",
    is_flag=True,
    default=False,
    help="Continue an interrupted estimate from its checkpoints in OUTPUT/.partial/ "
    "(same input, config and options; the CSVs are identical to an uninterrupted run).",
)
@overwrite_option
@verbosity_options
@click.pass_context
def command(
    ctx: click.Context,
    input_path: str,
    out_dir: Path,
    camera_topic: str | None,
    sonar_topic: str | None,
    config_path: str | None,
    workers: int,
    start_s: float | None,
    end_s: float | None,
    max_gap_s: float,
    resume: bool,
    overwrite: bool,
) -> None:
    """Frame-to-frame sonar (x, y, yaw) and camera (roll, pitch, yaw, direction) motion.

    INPUT is an .mcap file (ROS 2), a ROS 1 .bag, a rosbag2 directory or .db3, or a mission
    folder (camera/, sonar/, camera.yaml, sonar.yaml). Writes one row per consecutive frame
    pair, in the body frame at t0; pairs that cannot be estimated get 0 inliers and empty
    motion.

    Faults are warned about, counted in the summary line and in manifest.json ("warnings"),
    and estimation goes on: undecodable frames are skipped (the pair bridges them), frames
    with a repeated or backward time are dropped, pairs across a gap longer than --max-gap
    get 0 inliers, a damaged MCAP is read up to the damage. Interrupted (Ctrl-C, SIGTERM:
    exit 130)? Run again with --resume.
    """
    from uwfuse.config import stage_config
    from uwfuse.estimate.pipeline import run_estimate

    if start_s is not None and start_s < 0:
        raise click.BadParameter("must be ≥ 0 (seconds)", param_hint="--start")
    if start_s is not None and end_s is not None and end_s <= start_s:
        raise click.BadParameter("must be after --start", param_hint="--end")
    cfg = stage_config(config_path, "estimate")
    run_estimate(
        input_path,
        out_dir,
        config=cfg,
        workers=workers,
        start_s=start_s,
        end_s=end_s,
        progress=show_progress(ctx),
        overwrite=overwrite,
        camera_topic=camera_topic,
        sonar_topic=sonar_topic,
        max_gap_s=max_gap_s,
        resume=resume,
    )
