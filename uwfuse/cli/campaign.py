"""The campaign side of ``uwfuse run``: two or more inputs, or a Dask backend; the options
and the call that :mod:`uwfuse.cli.run` hands over to."""

from __future__ import annotations

import logging
from pathlib import Path

import click

from uwfuse.errors import RunError

log = logging.getLogger("uwfuse")


def backend_options(f):
    """``--scheduler``, ``--cluster``, ``--worker-memory``."""
    f = click.option(
        "--worker-memory",
        default=None,
        metavar="SIZE",
        help="Memory limit of each --cluster local:N worker (e.g. 2GiB; Dask restarts a "
        "worker past it). Default: Dask's share of RAM.",
    )(f)
    f = click.option(
        "--cluster",
        default=None,
        metavar="local:N",
        help="Run on a Dask LocalCluster of N single-threaded worker processes (needs "
        "uwfuse[cluster]).",
    )(f)
    return click.option(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="Run on a running Dask scheduler (e.g. tcp://head:8786); its workers read the "
        "inputs and write the run folders by path (shared storage).",
    )(f)


def run_many(
    inputs: list[Path],
    out_dir: Path,
    workers: int,
    scheduler: str | None,
    cluster: str | None,
    worker_memory: str | None,
    config_path: Path | None,
    ground_truth: Path | None,
    camera_topic: str | None,
    sonar_topic: str | None,
    overwrite: bool,
    origin=None,
) -> None:
    """A campaign (:func:`uwfuse.campaign.run_campaign`) of ``inputs`` into ``out_dir``, or
    one dive on a Dask backend when there is one input (placed on Earth at ``origin``, a
    :class:`~uwfuse.geodesy.Origin`, if given); raises :class:`RunError` (exit 1)
    when a dive failed, after campaign.csv and index.html are written."""
    from uwfuse.campaign import run_campaign, write_campaign
    from uwfuse.cluster import open_backend

    with open_backend(workers, scheduler, cluster, worker_memory) as be:
        if len(inputs) == 1:
            from uwfuse.pipeline import run_mission

            run_mission(
                inputs[0], out_dir, config_path=config_path, ground_truth=ground_truth,
                overwrite=overwrite, camera_topic=camera_topic, sonar_topic=sonar_topic,
                pool=be.executor, origin=origin,
            )  # fmt: skip
            return
        res = run_campaign(inputs, out_dir, be.executor, be.slots, config_path=config_path,
                           camera_topic=camera_topic, sonar_topic=sonar_topic,
                           keep_complete=not overwrite)  # fmt: skip
    write_campaign(out_dir, res)
    kept = sum(d.kept for d in res.dives)
    log.info("campaign: %d dives (%d kept from an earlier run), %d failed → %s",
             len(res.dives), kept, len(res.failed), out_dir / "campaign.csv")  # fmt: skip
    if res.failed:
        raise RunError(
            f"{len(res.failed)} of {len(res.dives)} dives failed: "
            + ", ".join(d.name for d in res.failed)
            + f" (see {out_dir / 'campaign.csv'})"
        )
