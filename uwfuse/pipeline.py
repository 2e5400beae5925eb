"""``uwfuse run``: dive log → estimates → fused trajectory and baselines → metrics → report.

One function, :func:`run_mission`, calling each stage's own function in turn; the CLI wraps it.
Run folder layout::

    RUN_DIR/
      estimates/            sonar_estimates.csv, camera_estimates.csv, manifest.json
      trajectory.csv        fused (+ trajectory_cov.npy, trajectory.tum)
      trajectory.mcap       fused, baselines and ground truth for Foxglove (io.trajectory_mcap)
      trajectory.geojson    with --origin: the track on the map (io.geojson; baselines too)
      baselines/sonar/      trajectory.csv (+ _cov.npy, .tum): sonar factors only
      baselines/camera/     trajectory.csv (+ _cov.npy, .tum): camera factors only
      baselines/ins/        trajectory.csv, .tum: the vehicle's own INS solution (nav.csv), where
                            the input has one, at the fused run's stamps (no covariance)
      baselines/sonar+camera/, baselines/sonar+depth+attitude/, …: where the input has
                            navigation sensors (depth.csv / attitude.csv), the paper's pair
                            and each single sensor with them (:func:`run_sets`)
      ground_truth.csv      where ground truth was found (+ ground_truth.tum, for evo)
      metrics.json          evaluation (uwfuse.evaluate)
      report.html, figures/*.png
      manifest.json         format (schema), version, inputs (sizes, sha256), effective
                            config, timings

The run folder is one transaction: the run is built in ``.RUN_DIR.partial`` beside it and
renamed into place at the end (a previous RUN_DIR is kept until then, and removed after the
swap), all under :func:`~uwfuse.io.atomic.output_lock`. A failed or interrupted run leaves
RUN_DIR as it was, and its ``.partial`` sibling (the estimate's checkpoints) for ``--resume``.

Ground truth comes from ``--ground-truth`` (ground_truth.csv or TUM), else the mission folder's
``ground_truth.csv``, else a ``geometry_msgs/msg/PoseStamped`` topic in the MCAP. Where ground
truth exists, the start pose is known: the prior of every fusion is the ground-truth pose at
the first camera frame.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import struct
import time
from concurrent.futures import Executor
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from uwfuse import __version__
from uwfuse.errors import InputError, OutputExistsError
from uwfuse.io.config import InputConfig
from uwfuse.io.sources import input_files

if TYPE_CHECKING:
    from uwfuse.fuse.config import FuseConfig

log = logging.getLogger("uwfuse.run")

BASELINES = {"sonar": ("sonar",), "camera": ("camera",)}
#: format of the run folder's ``manifest.json`` (its ``schema`` key); the number goes up when a
#: key changes meaning or goes away, not when one is added
MANIFEST_SCHEMA = "uwfuse.run-manifest/1"


def sha256_of(path: Path, files: list[Path] | None = None) -> str:
    """SHA-256 of a file, or of a folder (relative paths and contents of every file, sorted)."""
    h = hashlib.sha256()
    for f in files if files is not None else input_files(path):
        if path.is_dir():
            h.update(str(f.relative_to(path)).encode() + b"\0")
        with f.open("rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def describe_input(path: Path, output: Path | None = None) -> dict[str, Any]:
    """Path, size (bytes) and SHA-256 of one input file or folder (without the files of
    ``output``, a run folder inside it), for manifest.json."""
    from uwfuse.io.atomic import input_files_outside

    files = input_files_outside(input_files(path), output)
    size = sum(f.stat().st_size for f in files)
    return {"path": str(path.resolve()), "size_bytes": int(size), "sha256": sha256_of(path, files)}


def read_ground_truth_file(path: str | Path):
    """A ground-truth file as a Trajectory: TUM (``.tum``, ``.txt``) or ground_truth.csv."""
    from uwfuse.io.trajectory import read_ground_truth, read_tum

    p = Path(path)
    return read_tum(p) if p.suffix.lower() in (".tum", ".txt") else read_ground_truth(p)


def first_frame_time(sonar, camera) -> float | None:
    """The time (s) the graph's first node stands at: the first camera frame, else the first
    sonar frame (a sonar-only run without camera estimates), else None."""
    if len(camera):
        return float(camera.t0[0])
    return float(sonar.t0[0]) if len(sonar) else None


def with_start_pose(fuse_cfg, pose: tuple[float, ...]):
    """The fusion config with its prior at ``pose`` = (x, y, z m, roll, pitch, yaw deg),
    world NED."""
    x, y, z, r, p, yw = (float(v) for v in pose)
    prior = dataclasses.replace(
        fuse_cfg.prior, x_m=x, y_m=y, z_m=z, roll_deg=r, pitch_deg=p, yaw_deg=yw
    )
    return dataclasses.replace(fuse_cfg, prior=prior)


#: the prior's keys in a run manifest's fuse config (the start pose the run used)
PRIOR_KEYS = ("x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg")


def fuse_config_of_run(run_dir: str | Path, base: FuseConfig | None = None) -> FuseConfig:
    """``base`` (default ``FuseConfig()``) with the camera lever arm (m, body frame) and the
    start pose a run folder's ``manifest.json`` records for its fusion: the config to re-fuse
    that run's ``estimates/`` as ``run`` did, with other settings (noise table, sensors) the
    caller's."""
    from uwfuse.fuse.config import FuseConfig

    used = json.loads((Path(run_dir) / "manifest.json").read_text(encoding="utf-8"))
    used = used["config"]["fuse"]
    cfg = dataclasses.replace(
        base if base is not None else FuseConfig(),
        camera_lever_arm_m=tuple(float(v) for v in used["camera_lever_arm_m"]),
    )
    return with_start_pose(cfg, tuple(used["prior"][k] for k in PRIOR_KEYS))


def load_ground_truth(
    ground_truth: str | Path | None,
    input_path: Path,
    input_cfg: InputConfig | None = None,
    camera_topic: str | None = None,
    sonar_topic: str | None = None,
) -> Any:
    """Ground truth as a :class:`~uwfuse.io.trajectory.Trajectory`, or None (see module doc).
    The topics are the ones ``estimate`` was given (so the input opens the same way)."""
    from uwfuse.io.trajectory import Trajectory

    if ground_truth is not None:
        return read_ground_truth_file(ground_truth)
    from uwfuse.io.sources import open_source

    gt = open_source(input_path, input_cfg, camera_topic, sonar_topic).ground_truth()
    if gt is None or len(gt.t_ns) == 0:
        return None
    return Trajectory.from_ns(gt.t_ns, gt.positions_xyz, gt.orientations_rpy)


def prior_from_ground_truth(fuse_cfg, gt, t0: float):
    """The fusion config with its prior set to the ground-truth pose nearest to ``t0`` (s)."""
    i = int(np.argmin(np.abs(gt.t - t0)))
    if abs(gt.t[i] - t0) > 0.5:
        log.warning(
            "ground truth starts %.3f s from the first camera frame; prior left as configured",
            abs(gt.t[i] - t0),
        )
        return fuse_cfg
    return with_start_pose(fuse_cfg, (*gt.positions_xyz[i], *np.degrees(gt.orientations_rpy[i])))


def run_sets(fused: tuple[str, ...]) -> dict[str, tuple[str, ...]]:
    """The sensor sets a run fuses, by name: ``fused`` (the sensors it found and was asked
    for), the single-sensor :data:`BASELINES` and, where ``fused`` holds navigation sensors,
    the paper's pair ``sonar+camera``; where it holds depth or attitude, the single sensors
    and the pair with those absolute ones (``sonar+depth+attitude``, ``camera+depth+
    attitude``, ``sonar+camera+depth+attitude``; the DVL and INS left out): a name is its
    sensors joined by ``+``."""
    from uwfuse.fuse.config import sensor_order
    from uwfuse.io.nav_inputs import NAV_SENSORS

    sets = {"fused": fused, **BASELINES}
    absolute = tuple(s for s in fused if s in ("depth", "attitude"))
    if any(s in NAV_SENSORS for s in fused):
        pairs = [("sonar", "camera")]
        if absolute:
            pairs += [("sonar", *absolute), ("camera", *absolute), ("sonar", "camera", *absolute)]
        for extra in pairs:
            extra = sensor_order(extra)
            if extra != sensor_order(fused):
                sets["+".join(extra)] = extra
    return sets


def fused_sensors(estimates_dir: Path, fuse_cfg, sensors: tuple[str, ...] | None):
    """The sensors the fused run uses: ``sensors`` (given: the navigation ones among them must
    be in the estimates folder) or the config's, the navigation ones only where present."""
    from uwfuse.fuse.config import motion_sensors, sensor_order
    from uwfuse.fuse.pipeline import read_navigation

    want = sensor_order(sensors or fuse_cfg.sensors)
    have = read_navigation(estimates_dir, want, required=sensors is not None).sensors()
    return tuple(s for s in want if s in motion_sensors(want) or s in have)


def ins_baseline(run_dir: Path, t_ns: np.ndarray, origin: Any = None):
    """The vehicle's INS solution (the estimates folder's ``nav.csv``) at the fused run's
    stamps, written to ``baselines/ins/`` (trajectory.csv, .tum, no covariance); None where
    the input has none (:mod:`uwfuse.evaluate.ins_baseline`)."""
    from uwfuse.evaluate.ins_baseline import ins_trajectory
    from uwfuse.io.geojson import geojson_path_for, write_geojson
    from uwfuse.io.nav_inputs import INS_FILE, read_ins
    from uwfuse.io.trajectory import write_trajectory, write_tum

    p = run_dir / "estimates" / INS_FILE
    tr = ins_trajectory(read_ins(p), t_ns) if p.is_file() else None
    if tr is None:
        return None
    folder = run_dir / "baselines" / "ins"
    write_trajectory(folder / "trajectory.csv", tr, None, origin)
    write_tum(folder / "trajectory.tum", tr)
    if origin is not None:
        write_geojson(geojson_path_for(folder / "trajectory.csv"), tr, origin, "uwfuse ins")
    return tr


def staging_dir(run_dir: Path) -> Path:
    """The sibling folder a run of ``run_dir`` is built in."""
    return run_dir.parent / f".{run_dir.name}.partial"


def swap_in(staging: Path, run_dir: Path) -> None:
    """Rename ``staging`` onto ``run_dir``; a previous ``run_dir`` is moved aside first and
    removed after (never following a symlink)."""
    import os

    from uwfuse.io.atomic import remove_tree

    old = run_dir.parent / f".{run_dir.name}.old-{os.getpid()}"
    if run_dir.is_symlink() or run_dir.exists():
        os.replace(run_dir, old)
    try:
        os.replace(staging, run_dir)
    except BaseException:
        if old.exists() or old.is_symlink():
            os.replace(old, run_dir)  # put the previous run back
        raise
    remove_tree(old)


def run_mission(
    input_path: str | Path,
    run_dir: str | Path,
    config_path: str | Path | None = None,
    ground_truth: str | Path | None = None,
    workers: int = 1,
    overwrite: bool = False,
    progress: bool = False,
    camera_topic: str | None = None,
    sonar_topic: str | None = None,
    resume: bool = False,
    pool: Executor | None = None,
    sensors: tuple[str, ...] | None = None,
    origin: Any = None,
) -> dict[str, Any]:
    """Run every stage on one dive log into ``run_dir`` (one transaction, see the module
    doc); returns the run manifest. ``resume``: reuse the estimate checkpoints of a failed
    or interrupted run of the same input, config and options. ``sensors``: what the fused
    run uses (default: the config's ``[fuse] sensors``, every sensor the log has; the
    baselines beside it: :func:`run_sets`). ``pool``: an executor (local
    processes, or a Dask client's) that runs the estimate's windows, the fusions and
    the report, reading and writing the staging folder by path; None: ``workers`` local
    processes for the windows, the rest in this process. ``origin``: where the world frame
    is on Earth (:class:`~uwfuse.geodesy.Origin`): the trajectory CSVs gain latitude and
    longitude and a ``trajectory.geojson`` track goes beside each."""
    from uwfuse.io.atomic import is_output_file, output_lock, remove_tree

    input_path = Path(input_path)
    run_dir = Path(run_dir)
    if not input_path.exists():
        raise InputError(f"{input_path}: no such file or folder")
    for what, p in (("input", input_path), ("--ground-truth", ground_truth),
                    ("--config", config_path)):  # fmt: skip
        if p is not None and is_output_file(p, run_dir):
            raise InputError(f"{p}: the {what} is inside the run folder {run_dir}, which the "
                             "run replaces: choose another --output")  # fmt: skip
    with output_lock(run_dir):
        if run_dir.is_dir() and any(run_dir.iterdir()) and not overwrite:
            raise OutputExistsError(f"output exists: {run_dir} (use --overwrite to replace it)")
        if run_dir.exists() and not run_dir.is_dir():
            raise OutputExistsError(f"{run_dir}: exists and is not a folder")
        staging = staging_dir(run_dir)
        if staging.is_symlink() or not (resume and staging.is_dir()):
            remove_tree(staging)  # a link is unlinked, never followed
        staging.mkdir(exist_ok=True)
        manifest = _run_into(
            input_path, staging, config_path, ground_truth, workers, progress,
            camera_topic, sonar_topic, resume, run_dir, pool, sensors, origin,
        )  # fmt: skip
        swap_in(staging, run_dir)
    return manifest


def _run_into(
    input_path: Path,
    run_dir: Path,
    config_path: str | Path | None,
    ground_truth: str | Path | None,
    workers: int,
    progress: bool,
    camera_topic: str | None,
    sonar_topic: str | None,
    resume: bool,
    output_root: Path,
    pool: Executor | None = None,
    sensors: tuple[str, ...] | None = None,
    origin: Any = None,
) -> dict[str, Any]:
    """Every stage into the (staging) folder ``run_dir`` of the run folder ``output_root``;
    returns the run manifest."""
    from uwfuse.config import load_config, to_mapping
    from uwfuse.estimate.pipeline import run_estimate
    from uwfuse.evaluate.summary import evaluate_run, json_safe
    from uwfuse.fuse.pipeline import config_for_estimates, read_estimates_dir
    from uwfuse.io.atomic import write_text
    from uwfuse.io.geojson import geojson_path_for, write_geojson
    from uwfuse.io.trajectory import cov_path_for, write_ground_truth, write_trajectory, write_tum
    from uwfuse.io.trajectory_mcap import write_trajectory_mcap
    from uwfuse.stages import fuse_all, write_report_on

    cfgs = load_config(config_path)
    timings: dict[str, float] = {}

    t = time.perf_counter()
    est_summary = run_estimate(
        input_path, run_dir / "estimates", cfgs["estimate"], workers=workers,
        progress=progress, overwrite=True, camera_topic=camera_topic, sonar_topic=sonar_topic,
        resume=resume, lock=False, output_root=output_root, pool=pool,
    )  # fmt: skip
    timings["estimate"] = time.perf_counter() - t

    gt = load_ground_truth(ground_truth, input_path, cfgs["input"], camera_topic, sonar_topic)
    camera = read_estimates_dir(run_dir / "estimates", ("sonar", "camera"))[1]
    fuse_cfg = config_for_estimates(cfgs["fuse"], run_dir / "estimates")
    if gt is not None and len(camera):
        fuse_cfg = prior_from_ground_truth(fuse_cfg, gt, float(camera.t0[0]))
        write_ground_truth(run_dir / "ground_truth.csv", gt)
        write_tum(run_dir / "ground_truth.tum", gt)  # for evo

    runs: dict[str, Any] = {}
    # the sonar-only baseline is the sonar alone: its table without the camera's aid, if any
    sets = run_sets(fused_sensors(run_dir / "estimates", fuse_cfg, sensors))
    for name, (res, seconds) in fuse_all(run_dir / "estimates", sets, fuse_cfg, pool).items():
        folder = run_dir if name == "fused" else run_dir / "baselines" / name
        csv_path = folder / "trajectory.csv"
        write_trajectory(csv_path, res.trajectory, cov_path_for(csv_path), origin)
        write_tum(folder / "trajectory.tum", res.trajectory)
        if origin is not None:
            write_geojson(geojson_path_for(csv_path), res.trajectory, origin, f"uwfuse {name}")
        runs[name] = res
        timings[f"fuse_{name}"] = seconds
        log.info(
            "fuse %s: %d nodes, %d factors, %d LM iterations, error %.6g → %.6g, %.2f s",
            name, res.nodes, res.factors, res.iterations, res.initial_error,
            res.final_error, timings[f"fuse_{name}"],
        )  # fmt: skip

    t = time.perf_counter()
    extra = [k for k in sets if k != "fused" and k not in BASELINES]
    trajs = {k: runs[k].trajectory for k in sets}
    ins = ins_baseline(run_dir, runs["fused"].trajectory.t_ns, origin)
    if ins is not None:  # the vehicle's own solution (nav.csv), evaluated like the others
        trajs["ins"] = ins
    metrics = evaluate_run(
        trajs["fused"],
        {f"{k}_only": trajs[k] for k in BASELINES} | {k: trajs[k] for k in extra}
        | ({"ins": ins} if ins is not None else {}),
        gt,
    )  # fmt: skip
    if extra or ins is not None:  # navigation sensors: the sensors of each trajectory
        names = {"fused": "fused", **{k: f"{k}_only" for k in BASELINES}}
        metrics["sensors"] = {names.get(k, k): list(runs[k].sensors) for k in sets}
        if ins is not None:
            metrics["sensors"]["ins"] = ["ins"]
    write_text(run_dir / "metrics.json", json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    timings["evaluate"] = time.perf_counter() - t

    t = time.perf_counter()
    try:
        write_trajectory_mcap(
            run_dir / "trajectory.mcap", runs["fused"].trajectory,
            baselines={k.replace("+", "_"): trajs[k] for k in trajs if k != "fused"},
            ground_truth=gt,
        )  # fmt: skip
    except (struct.error, OverflowError) as e:  # a time a ROS stamp cannot hold
        t = runs["fused"].trajectory.t
        raise InputError(
            f"{input_path}: frame times {t.min():.9g}…{t.max():.9g} s do not fit a ROS stamp "
            f"(0 ≤ s < 2³¹) for trajectory.mcap ({e}); check the input's times"
        ) from e
    timings["export"] = time.perf_counter() - t

    manifest = {
        "schema": MANIFEST_SCHEMA,
        "tool": "uwfuse run",
        "version": __version__,
        "inputs": [describe_input(input_path, output_root)]
        + ([describe_input(Path(ground_truth))] if ground_truth else []),
        # the sections the run used ([input] is inside the estimate's; [sim] is the simulator's)
        "config": {"fuse": to_mapping(fuse_cfg), "estimate": to_mapping(cfgs["estimate"])},
        "stage_timings": timings,
        "counts": {
            "estimate": est_summary.get("counts", {}),
            **{f"fuse_{k}": r.counts for k, r in runs.items()},
        },
        "warnings": est_summary.get("warnings", {}),
        "fuse": {k: r.summary() for k, r in runs.items()},
        "ground_truth": "given" if ground_truth else ("found in input" if gt is not None else None),
        "workers": workers,
        "origin": None if origin is None else origin.as_dict(),
    }
    write_text(run_dir / "manifest.json", json.dumps(json_safe(manifest), indent=2) + "\n")
    t = time.perf_counter()
    write_report_on(run_dir, pool, output_root)
    timings["report"] = time.perf_counter() - t
    # again, now that timings (the manifest's stage_timings) holds the report's too
    write_text(run_dir / "manifest.json", json.dumps(json_safe(manifest), indent=2) + "\n")
    return manifest
