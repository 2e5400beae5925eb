"""``uwfuse run``: one command from dive log to trajectory, metrics and report."""

from __future__ import annotations

import logging
from pathlib import Path

import click

from uwfuse.cli.campaign import backend_options, run_many
from uwfuse.cli.fuse import parse_sensors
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
@click.argument(
    "inputs", metavar="INPUT...", nargs=-1, required=True, type=click.Path(path_type=Path)
)
@click.option(
    "-o",
    "--output",
    "run_dir",
    required=True,
    type=click.Path(path_type=Path),
    help="Run folder to create (estimates/, trajectory.csv, baselines/, report.html…); "
    "with several inputs, the campaign folder (a run folder each, campaign.csv, index.html).",
)
@click.option(
    "--ground-truth",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="ground_truth.csv (t, x_m…, degrees) or TUM file. Default: the mission "
    "folder's ground_truth.csv or a PoseStamped topic of the MCAP, if any.",
)
@click.option(
    "--resume",
    is_flag=True,
    default=False,
    help="Continue a failed or interrupted run from its checkpoints (in .RUN_DIR.partial/ "
    "beside RUN_DIR; same input, config and options).",
)
@click.option(
    "--sensors",
    callback=parse_sensors,
    default=None,
    help="Sensors of the fused run, any of sonar,camera,depth,attitude with sonar or camera "
    "among them (default: every one the input has). Named here, depth or attitude must be "
    "there. The baselines sonar, camera (and, with depth or attitude, sonar+camera and each "
    "single sensor with them) are fused beside it.",
)
@workers_option
@backend_options
@camera_topic_option
@sonar_topic_option
@config_option
@overwrite_option
@verbosity_options
@click.pass_context
def command(
    ctx,
    inputs,
    run_dir,
    ground_truth,
    resume,
    sensors,
    workers,
    scheduler,
    cluster,
    worker_memory,
    camera_topic,
    sonar_topic,
    config_path,
    overwrite,
) -> None:
    """Estimate, fuse (fused and both single-sensor baselines), evaluate and report.

    INPUT is an .mcap file or a mission folder. Everything goes into RUN_DIR, including
    manifest.json (inputs with hashes, effective config, stage timings). The run is built
    beside RUN_DIR and swapped in when complete: a failed or interrupted run leaves RUN_DIR
    as it was (continue it with --resume); one command at a time writes a RUN_DIR. Several
    INPUTs are a campaign: RUN_DIR/<dive>/ each, campaign.csv, index.html; a re-run keeps
    finished dives.
    """
    from uwfuse.pipeline import run_mission

    if len(inputs) > 1 or scheduler or cluster:
        if len(inputs) > 1 and ground_truth is not None:
            raise click.UsageError("--ground-truth takes one input (each dive has its own)")
        if sensors is not None:
            raise click.UsageError("--sensors takes one input (a campaign fuses what it finds)")
        run_many(list(inputs), run_dir, workers, scheduler, cluster, worker_memory,
                 config_path, ground_truth, camera_topic, sonar_topic, overwrite)  # fmt: skip
        return
    (input_path,) = inputs

    m = run_mission(
        input_path, run_dir, config_path=config_path, ground_truth=ground_truth,
        workers=workers, overwrite=overwrite, progress=show_progress(ctx),
        camera_topic=camera_topic, sonar_topic=sonar_topic, resume=resume, sensors=sensors,
    )  # fmt: skip
    t = m["stage_timings"]
    log.info(
        "run: %s in %.1f s (%s)",
        run_dir,
        sum(t.values()),
        ", ".join(f"{k} {v:.1f} s" for k, v in t.items()),
    )
    log.info("%s", headline(run_dir / "metrics.json"))


def headline(metrics_path: Path) -> str:
    """One line per run of ``metrics.json``: unaligned ATE RMSE and final drift (of the true
    path) where there is ground truth, else path length and final σ."""
    import json

    m = json.loads(metrics_path.read_text(encoding="utf-8"))
    lines = []
    for name, tr in (m.get("trajectories") or {}).items():
        ev = tr.get("evaluation") or {}
        rmse = (((ev.get("ate") or {}).get("unaligned") or {}).get("translation_m") or {}).get(
            "rmse"
        )
        drift = ev.get("drift") or {}
        label = name.replace("_", "-")
        if rmse is not None and drift.get("final_pct") is not None:
            lines.append(
                f"  {label}: ATE RMSE {rmse:.3f} m (unaligned), final drift "
                f"{drift['final_pct']:.2f} % ({drift['final_error_m']:.3f} m over the "
                f"{drift['path_length_m']:.1f} m true path)"
            )
        else:
            sd = tr.get("final_position_sd_m")
            sd_s = "–" if sd is None else f"{sd:.3f} m"
            lines.append(
                f"  {label}: path {tr.get('path_length_m', 0.0):.1f} m, final σ {sd_s} "
                "(no ground truth)"
            )
    return "result:\n" + "\n".join(lines)
