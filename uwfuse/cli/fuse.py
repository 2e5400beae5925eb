"""``uwfuse fuse``: estimate CSVs → trajectory.csv (+ trajectory_cov.npy, optional TUM)."""

from __future__ import annotations

import logging
from pathlib import Path

import click

from uwfuse.cli.options import config_option, overwrite_option, verbosity_options

log = logging.getLogger("uwfuse")


def _parse_sensors(ctx: click.Context, param: click.Parameter, value: str | None):
    if value is None:
        return None
    items = tuple(s.strip() for s in value.split(",") if s.strip())
    bad = [s for s in items if s not in ("sonar", "camera")]
    if bad or not items:
        raise click.BadParameter(
            f"expected 'sonar', 'camera' or 'sonar,camera', got {value!r}", param_hint="--sensors"
        )
    from uwfuse.fuse.config import sensor_order

    return sensor_order(items)


@click.command(name="fuse")
@click.argument("estimates_dir", required=False, type=click.Path(path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    default=Path("trajectory.csv"),
    show_default=True,
    help="Trajectory CSV to write; the N×6×6 covariances go to <stem>_cov.npy beside it.",
)
@click.option(
    "--sensors",
    callback=_parse_sensors,
    default=None,
    help="Factors to use: sonar,camera (default, from config), sonar or camera "
    "(single-sensor baselines; camera-only still takes its scale from sonar).",
)
@click.option(
    "--tum",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write the trajectory in TUM format (t tx ty tz qx qy qz qw) for evo.",
)
@click.option("--show-config", is_flag=True, help="Print the effective config as TOML and exit.")
@config_option
@overwrite_option
@verbosity_options
def command(estimates_dir, output, sensors, tum, show_config, config_path, overwrite) -> None:
    """Fuse sonar and camera estimates in a GTSAM factor graph (paper Sec. V).

    Reads ESTIMATES_DIR/sonar_estimates.csv and camera_estimates.csv (formats:
    docs/design.md in the uwfuse repository),
    optimizes with Levenberg–Marquardt and writes every node's pose with its marginal
    covariance (position covariance in the world frame, m²; rotation standard deviations, °).
    """
    from uwfuse.config import load_config, to_toml

    cfg = load_config(config_path)["fuse"]
    if sensors is not None:
        import dataclasses

        cfg = dataclasses.replace(cfg, sensors=sensors)
    if show_config:
        click.echo(to_toml(cfg, "fuse"), nl=False)
        return
    if estimates_dir is None:
        raise click.UsageError("missing argument ESTIMATES_DIR")

    from uwfuse.fuse.pipeline import run_fuse

    result = run_fuse(estimates_dir, output, cfg, tum_path=tum, overwrite=overwrite)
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
