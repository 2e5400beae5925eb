"""File-level ``fuse``: read an estimates folder, fuse, write the trajectory files."""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import numpy as np

from uwfuse.errors import InputError
from uwfuse.fuse import FuseResult, fuse_estimates
from uwfuse.fuse.config import FuseConfig, motion_sensors, sensor_order
from uwfuse.geodesy import Origin
from uwfuse.io.atomic import check_overwrite
from uwfuse.io.estimates import (
    CAMERA_FILE,
    MANIFEST_FILE,
    SONAR_FILE,
    SONAR_ONLY_FILE,
    CameraEstimates,
    SonarEstimates,
    read_camera_estimates,
    read_sonar_estimates,
)
from uwfuse.io.geojson import geojson_path_for, write_geojson
from uwfuse.io.nav_inputs import (
    ATTITUDE_FILE,
    DEPTH_FILE,
    DVL_FILE,
    INS_FILE,
    NAV_SENSORS,
    NavInputs,
    read_nav_dir,
)
from uwfuse.io.trajectory import cov_path_for, write_trajectory, write_tum

log = logging.getLogger("uwfuse.fuse")


def estimates_manifest(estimates_dir: str | Path) -> dict | None:
    """The estimates folder's ``manifest.json`` (what ``uwfuse estimate`` recorded), or None
    where there is none or it does not parse (estimates from another program)."""
    path = Path(estimates_dir) / MANIFEST_FILE
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as e:
        log.debug("%s: not read (%s)", path, e)
        return None
    return manifest if isinstance(manifest, dict) else None


def with_camera_lever_arm(
    cfg: FuseConfig, estimates_dir: str | Path, manifest: dict | None = None
) -> FuseConfig:
    """``cfg`` with ``camera_lever_arm_m`` taken from the estimates folder's ``manifest.json``
    (the camera mount ``uwfuse estimate`` used, ``T_body_sensor.camera``) when the config
    leaves it unset; unchanged when it is set or the manifest does not say (then 0).
    ``manifest``: that file already read (:func:`estimates_manifest`)."""
    if cfg.camera_lever_arm_m is not None:
        return cfg
    if manifest is None:
        manifest = estimates_manifest(estimates_dir)
    if manifest is None:
        return cfg
    try:
        T = manifest["T_body_sensor"]["camera"]
        x, y, z = (float(v) for v in np.asarray(T, dtype=float)[:3, 3])
        arm = (x, y, z)
    except (ValueError, KeyError, TypeError, IndexError):
        log.debug("%s: no camera mount recorded; camera lever arm 0", estimates_dir)
        return cfg
    if not all(np.isfinite(arm)):
        return cfg
    log.debug("camera lever arm %s m from %s", arm, estimates_dir)
    return dataclasses.replace(cfg, camera_lever_arm_m=arm)


def with_front_end_noise(
    cfg: FuseConfig, estimates_dir: str | Path, manifest: dict | None = None
) -> FuseConfig:
    """``cfg`` with the noise table shipped for uwfuse's own front ends at the camera image
    size the estimates folder's ``manifest.json`` records
    (:func:`~uwfuse.calibrate.shipped.table_for`), where ``cfg.noise_table`` is "auto" and
    the estimates are ``uwfuse estimate``'s; else unchanged (the ``[fuse.noise]`` values).
    ``manifest``: that file already read (:func:`estimates_manifest`)."""
    from uwfuse.calibrate.shipped import table_for
    from uwfuse.config import from_mapping
    from uwfuse.fuse.config import NoiseConfig

    if cfg.noise_table != "auto":
        return cfg
    if manifest is None:
        manifest = estimates_manifest(estimates_dir)
    if manifest is None or manifest.get("tool") != "uwfuse estimate":
        return cfg
    table = table_for(manifest.get("camera_image_px"))
    if table is None:
        return cfg
    log.info("noise table: %s", table.name)
    noise = from_mapping(NoiseConfig, dict(table.noise), "fuse.noise")
    return dataclasses.replace(cfg, noise=noise)


def config_for_estimates(cfg: FuseConfig, estimates_dir: str | Path) -> FuseConfig:
    """``cfg`` completed from the estimates folder's manifest, read once: the camera's lever
    arm (:func:`with_camera_lever_arm`) and the front end's noise table
    (:func:`with_front_end_noise`)."""
    manifest = estimates_manifest(estimates_dir)
    cfg = with_camera_lever_arm(cfg, estimates_dir, manifest)
    return with_front_end_noise(cfg, estimates_dir, manifest)


def _empty_camera() -> CameraEstimates:
    z = np.zeros(0)
    return CameraEstimates(z, z.copy(), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64))


def sonar_table(estimates_dir: str | Path, sensors: tuple[str, ...]) -> Path:
    """The sonar CSV a run with ``sensors`` fuses: ``sonar_only_estimates.csv`` for a
    sonar-only run where the folder has it (the sonar without the camera's aid, so the run is
    the sonar alone), else ``sonar_estimates.csv``."""
    d = Path(estimates_dir)
    if motion_sensors(sensors) == ("sonar",) and (d / SONAR_ONLY_FILE).exists():
        return d / SONAR_ONLY_FILE
    return d / SONAR_FILE


def read_estimates_dir(
    estimates_dir: str | Path, sensors: tuple[str, ...]
) -> tuple[SonarEstimates, CameraEstimates]:
    """Read both estimate tables from a folder. The sonar table is required whenever the
    sonar is used or scales the camera (always); the camera table may be absent only for a
    sonar-only run (nodes then sit at the sonar frames). The sonar table: :func:`sonar_table`."""
    d = Path(estimates_dir)
    if not d.is_dir():
        raise InputError(f"{d}: estimates folder not found")
    son_p, cam_p = sonar_table(d, sensors), d / CAMERA_FILE
    if son_p.name == SONAR_ONLY_FILE:
        log.info("sonar-only run: %s (the sonar without the camera's aid)", son_p)
    if not son_p.exists():
        raise InputError(f"{son_p}: file not found (the sonar estimates are needed for scale)")
    sonar = read_sonar_estimates(son_p)
    if cam_p.exists():
        camera = read_camera_estimates(cam_p)
    elif motion_sensors(sensors) == ("sonar",):
        camera = _empty_camera()
    else:
        raise InputError(f"{cam_p}: file not found")
    return sonar, camera


def read_navigation(
    estimates_dir: str | Path, sensors: tuple[str, ...], required: bool = False
) -> NavInputs:
    """The estimates folder's ``depth.csv`` / ``attitude.csv`` / ``dvl.csv`` / ``nav.csv``
    (:mod:`uwfuse.io.nav_inputs`)
    for the navigation sensors among ``sensors``. One listed but absent is left out, or, when
    ``required`` (named on the command line), an InputError."""
    d = Path(estimates_dir)
    files = {"depth": DEPTH_FILE, "attitude": ATTITUDE_FILE, "dvl": DVL_FILE, "ins": INS_FILE}
    wanted = [s for s in NAV_SENSORS if s in sensors]
    missing = [files[s] for s in wanted if not (d / files[s]).is_file()]
    if required and missing:
        raise InputError(
            f"{d}: no {', '.join(missing)} for --sensors {','.join(sensors)} (the input had "
            "no such samples, or `uwfuse estimate` did not copy them)"
        )
    nav = read_nav_dir(d)
    return NavInputs(
        nav.depth if "depth" in wanted else None,
        nav.attitude if "attitude" in wanted else None,
        nav.dvl if "dvl" in wanted else None,
        nav.ins if "ins" in wanted else None,
    )


def run_fuse(
    estimates_dir: str | Path,
    output: str | Path,
    cfg: FuseConfig,
    tum_path: str | Path | None = None,
    overwrite: bool = False,
    sensors: tuple[str, ...] | None = None,
    origin: Origin | None = None,
) -> FuseResult:
    """Fuse ``estimates_dir`` into ``output`` (trajectory.csv), ``<stem>_cov.npy`` and
    optionally a TUM file; with ``origin`` (where the world frame is on Earth) latitude and
    longitude columns and ``<stem>.geojson``. Outputs are written atomically, after the
    solve succeeded."""
    output = Path(output)
    cov_path = cov_path_for(output)
    outs = [output, cov_path] + ([Path(tum_path)] if tum_path else [])
    if origin is not None:
        outs.append(geojson_path_for(output))
    check_overwrite(outs, overwrite)
    use = sensor_order(sensors or cfg.sensors)
    sonar, camera = read_estimates_dir(estimates_dir, use)
    nav = read_navigation(estimates_dir, use, required=sensors is not None)
    cfg = config_for_estimates(cfg, estimates_dir)
    result = fuse_estimates(sonar, camera, cfg, sensors=use, nav=nav)
    write_trajectory(output, result.trajectory, cov_path, origin)
    if tum_path:
        write_tum(tum_path, result.trajectory)
    if origin is not None:
        write_geojson(geojson_path_for(output), result.trajectory, origin)
    return result
