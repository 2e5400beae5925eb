"""File-level ``fuse``: read an estimates folder, fuse, write the trajectory files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uwfuse.errors import InputError
from uwfuse.fuse import FuseResult, fuse_estimates
from uwfuse.fuse.config import FuseConfig, sensor_order
from uwfuse.io.atomic import check_overwrite
from uwfuse.io.estimates import (
    CAMERA_FILE,
    SONAR_FILE,
    CameraEstimates,
    SonarEstimates,
    read_camera_estimates,
    read_sonar_estimates,
)
from uwfuse.io.trajectory import cov_path_for, write_trajectory, write_tum


def _empty_camera() -> CameraEstimates:
    z = np.zeros(0)
    return CameraEstimates(z, z.copy(), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64))


def read_estimates_dir(
    estimates_dir: str | Path, sensors: tuple[str, ...]
) -> tuple[SonarEstimates, CameraEstimates]:
    """Read both estimate tables from a folder. The sonar table is required whenever the
    sonar is used or scales the camera (always); the camera table may be absent only for a
    sonar-only run (nodes then sit at the sonar frames)."""
    d = Path(estimates_dir)
    if not d.is_dir():
        raise InputError(f"{d}: estimates folder not found")
    son_p, cam_p = d / SONAR_FILE, d / CAMERA_FILE
    if not son_p.exists():
        raise InputError(f"{son_p}: file not found (the sonar estimates are needed for scale)")
    sonar = read_sonar_estimates(son_p)
    if cam_p.exists():
        camera = read_camera_estimates(cam_p)
    elif sensors == ("sonar",):
        camera = _empty_camera()
    else:
        raise InputError(f"{cam_p}: file not found")
    return sonar, camera


def run_fuse(
    estimates_dir: str | Path,
    output: str | Path,
    cfg: FuseConfig,
    tum_path: str | Path | None = None,
    overwrite: bool = False,
    sensors: tuple[str, ...] | None = None,
) -> FuseResult:
    """Fuse ``estimates_dir`` into ``output`` (trajectory.csv), ``<stem>_cov.npy`` and
    optionally a TUM file. Outputs are written atomically, after the solve succeeded."""
    output = Path(output)
    cov_path = cov_path_for(output)
    outs = [output, cov_path] + ([Path(tum_path)] if tum_path else [])
    check_overwrite(outs, overwrite)
    use = sensor_order(sensors or cfg.sensors)
    sonar, camera = read_estimates_dir(estimates_dir, use)
    result = fuse_estimates(sonar, camera, cfg, sensors=use)
    write_trajectory(output, result.trajectory, cov_path)
    if tum_path:
        write_tum(tum_path, result.trajectory)
    return result
