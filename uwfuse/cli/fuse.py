"""``uwfuse fuse``: estimate CSVs → trajectory.csv (+ trajectory_cov.npy, optional TUM)."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import click

from uwfuse.cli import options

log = logging.getLogger("uwfuse")


def parse_sensors(ctx: click.Context, param: click.Parameter, value: str | None):
    if value is None:
        return None
    from uwfuse.fuse.config import SENSORS, motion_sensors, sensor_order

    items = tuple(s.strip() for s in value.split(",") if s.strip())
    bad = [s for s in items if s not in SENSORS]
    if bad or not motion_sensors(items):
        raise click.BadParameter(
            f"expected sonar and/or camera, optionally with depth and/or attitude (e.g. "
            f"'sonar,camera,depth,attitude'), got {value!r}",
            param_hint="--sensors",
        )
    return sensor_order(items)


def _parse_pose(ctx: click.Context, param: click.Parameter, value: str | None):
    if value is None:
        return None
    try:
        pose = tuple(float(v) for v in value.split(","))
    except ValueError:
        pose = ()
    if len(pose) != 6 or not all(math.isfinite(v) for v in pose):
        raise click.BadParameter(
            f"expected x,y,z,roll,pitch,yaw (m and degrees, 6 numbers), got {value!r}",
            param_hint="--start-pose",
        )
    return pose


@click.command(name="fuse")
@click.argument("estimates_dir", required=False, type=click.Path(path_type=Path))
@options.output_file_option(
    "trajectory.csv",
    "Trajectory CSV to write; the N×6×6 covariances go to <stem>_cov.npy beside it.",
)
@click.option(
    "--sensors",
    callback=parse_sensors,
    default=None,
    help="Factors to use, any of sonar,camera,depth,attitude with sonar or camera among them "
    "(default: the config's, all four; depth and attitude where ESTIMATES_DIR has depth.csv / "
    "attitude.csv). sonar or camera alone: the single-sensor baselines (camera-only still "
    "takes its scale from sonar). Named here, depth or attitude must be there.",
)
@options.file_option(
    "--tum", help="Also write the trajectory in TUM format (t tx ty tz qx qy qz qw) for evo."
)
@options.file_option(
    "--ground-truth",
    help="ground_truth.csv or TUM file: the prior (start pose) is its pose at the first "
    "camera frame, as `uwfuse run` sets it.",
)
@click.option(
    "--start-pose",
    callback=_parse_pose,
    default=None,
    metavar="X,Y,Z,ROLL,PITCH,YAW",
    help="Start pose for the prior: world NED metres and Z-Y-X degrees. Default: the "
    "config's [fuse.prior] (the origin, level, heading north).",
)
@click.option("--show-config", is_flag=True, help="Print the effective config as TOML and exit.")
@options.config_option
@options.overwrite_option
@options.verbosity_options
def command(
    estimates_dir, output, sensors, tum, ground_truth, start_pose, show_config, config_path,
    overwrite,
) -> None:  # fmt: skip
    """Fuse sonar and camera estimates in a GTSAM factor graph (paper Sec. V).

    Reads ESTIMATES_DIR/sonar_estimates.csv and camera_estimates.csv, and depth.csv /
    attitude.csv where present (formats: docs/design.md in the uwfuse repository),
    optimizes with Levenberg–Marquardt and writes every node's pose with its marginal
    covariance (position covariance in the world frame, m²; rotation standard deviations, °).
    """
    from uwfuse.config import load_config

    cfg = load_config(config_path)["fuse"]
    if sensors is not None:
        import dataclasses

        cfg = dataclasses.replace(cfg, sensors=sensors)
    if ground_truth is not None and start_pose is not None:
        raise click.UsageError("give --ground-truth or --start-pose, not both")
    if start_pose is not None:
        from uwfuse.pipeline import with_start_pose

        cfg = with_start_pose(cfg, start_pose)
    if show_config:
        from uwfuse.config_doc import commented_toml

        click.echo(commented_toml({"fuse": cfg}), nl=False)
        return
    if estimates_dir is None:
        raise click.UsageError("missing argument ESTIMATES_DIR")

    from uwfuse.fuse.pipeline import run_fuse

    if ground_truth is not None:
        cfg = _prior_from_ground_truth(cfg, estimates_dir, ground_truth)

    from uwfuse.io.atomic import output_lock

    with output_lock(output):
        result = run_fuse(
            estimates_dir, output, cfg, tum_path=tum, overwrite=overwrite, sensors=sensors
        )
    log.info(
        "fuse: %d nodes, %d factors (%s), %d LM iterations, error %.6g → %.6g, %.2f s",
        result.nodes,
        result.factors,
        "+".join(result.sensors),
        result.iterations,
        result.initial_error,
        result.final_error,
        result.seconds.get("total", 0.0),
    )
    log.debug("fuse: stage seconds %s; counts %s", result.seconds, result.counts)


def _prior_from_ground_truth(cfg, estimates_dir: Path, ground_truth: Path):
    """``cfg`` with its prior at the ground truth's pose at the graph's first node (the first
    camera frame), as ``uwfuse run`` does."""
    from uwfuse.errors import InputError
    from uwfuse.fuse.pipeline import read_estimates_dir
    from uwfuse.pipeline import first_frame_time, prior_from_ground_truth, read_ground_truth_file

    gt = read_ground_truth_file(ground_truth)
    sonar, camera = read_estimates_dir(estimates_dir, cfg.sensors)
    t0 = first_frame_time(sonar, camera)
    if t0 is None or len(gt) == 0:
        raise InputError(f"{ground_truth}: no ground truth or no estimates to start from")
    out = prior_from_ground_truth(cfg, gt, t0)
    p = out.prior
    log.info(
        "fuse: start pose from %s at t=%.3f s: %.3f, %.3f, %.3f m, %.2f, %.2f, %.2f deg",
        ground_truth, t0, p.x_m, p.y_m, p.z_m, p.roll_deg, p.pitch_deg, p.yaw_deg,
    )  # fmt: skip
    return out
