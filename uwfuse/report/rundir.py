"""Loading a run folder (what ``uwfuse run`` writes) for the report, piece by piece.

Layout::

    RUN_DIR/
      trajectory.csv, trajectory_cov.npy, trajectory.tum     fused trajectory (required: .csv)
      baselines/sonar/trajectory.csv (+ trajectory_cov.npy)  single-sensor runs (optional)
      baselines/camera/trajectory.csv (+ trajectory_cov.npy)
      baselines/<a>+<b>/trajectory.csv   runs with navigation sensors (optional)
      estimates/sonar_estimates.csv, camera_estimates.csv, manifest.json   (optional)
      ground_truth.csv                                        (optional)
      metrics.json, manifest.json                             (optional)
      report.html, figures/*.png                              (written by the report)

Everything but ``trajectory.csv`` may be missing; each missing or unreadable piece becomes a
note in the report instead of an error.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

from uwfuse.errors import InputError, UwfuseError
from uwfuse.io.trajectory import Trajectory

log = logging.getLogger("uwfuse")

BASELINES = ("sonar", "camera")
DEFAULT_THRESHOLD = 200


@dataclass
class RunData:
    """The contents of a run folder; ``None`` for what is absent (see ``notes``)."""

    run_dir: Path
    fused: Trajectory
    baselines: dict[str, Trajectory] = field(default_factory=dict)
    ground_truth: Trajectory | None = None
    sonar: object | None = None  # uwfuse.io.estimates.SonarEstimates
    camera: object | None = None  # uwfuse.io.estimates.CameraEstimates
    metrics: dict | None = None
    manifest: dict | None = None
    estimates_manifest: dict | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def inlier_threshold(self) -> int:
        """``fuse.noise.inlier_threshold`` from the manifest's config, else 200 (Sec. V)."""
        cfg = config_of(self.manifest)
        try:
            return int(cfg["fuse"]["noise"]["inlier_threshold"])
        except (KeyError, TypeError, ValueError):
            return DEFAULT_THRESHOLD

    @property
    def camera_lever_arm_m(self) -> tuple[float, float, float] | None:
        """The camera lens position in the body frame (m) the fusion used: the run config's
        ``fuse.camera_lever_arm_m``, else the camera mount of ``estimates/manifest.json``
        (``T_body_sensor.camera``, as ``fuse`` takes it), else None (no lever arm)."""
        arm = _get_path(config_of(self.manifest), "fuse", "camera_lever_arm_m")
        T = _get_path(self.estimates_manifest, "T_body_sensor", "camera")
        try:
            if arm is None:
                arm = None if T is None else [row[3] for row in T[:3]]
            out = tuple(float(v) for v in arm)
        except (TypeError, ValueError, IndexError, KeyError):
            return None
        return out if len(out) == 3 and all(math.isfinite(v) for v in out) else None


def _get_path(d, *keys):
    for k in keys:
        if not isinstance(d, dict):
            return None
        d = d.get(k)
    return d


def config_of(manifest: dict | None) -> dict:
    """The effective config in a manifest (``config`` or ``effective_config``), or {}."""
    if not isinstance(manifest, dict):
        return {}
    for k in ("config", "effective_config"):
        if isinstance(manifest.get(k), dict):
            return manifest[k]
    return {}


def _read_json(path: Path, notes: list[str]) -> dict | None:
    if not path.exists():
        return None
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        notes.append(f"{path.name}: unreadable ({e}); ignored")
        return None
    if not isinstance(d, dict):
        notes.append(f"{path.name}: not a JSON object; ignored")
        return None
    return d


def load_run(run_dir: str | Path) -> RunData:
    """Load a run folder. Raises :class:`InputError` if it is not one (no ``trajectory.csv``)."""
    from uwfuse.io.estimates import MANIFEST_FILE
    from uwfuse.io.trajectory import cov_path_for, read_trajectory

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"{run_dir}: not a run folder (no such directory)")
    traj_csv = run_dir / "trajectory.csv"
    if not traj_csv.exists():
        raise InputError(f"{run_dir}: not a run folder (no trajectory.csv)")
    fused = read_trajectory(traj_csv, cov_path_for(traj_csv))
    data = RunData(run_dir=run_dir, fused=fused)
    notes = data.notes
    if fused.cov6 is None:
        notes.append("trajectory_cov.npy missing: no uncertainty figures or NEES for the fused run")

    _load_baselines(data)
    _load_ground_truth(data)
    _load_estimates(data)
    data.metrics = _read_json(run_dir / "metrics.json", notes)
    data.manifest = _read_json(run_dir / "manifest.json", notes)
    data.estimates_manifest = _read_json(run_dir / "estimates" / MANIFEST_FILE, notes)
    if data.manifest is None:
        notes.append("manifest.json missing: no run summary or config")
    return data


def _load_baselines(data: RunData) -> None:
    """The single-sensor baselines' trajectories into ``data``; a note for each one missing."""
    from uwfuse.io.trajectory import cov_path_for, read_trajectory

    root = data.run_dir / "baselines"
    # the runs with navigation sensors (sonar+camera, sonar+depth+attitude, ...) where present
    extra = sorted(p.name for p in root.glob("*+*") if (p / "trajectory.csv").is_file())
    for name in (*BASELINES, *extra):
        p = root / name / "trajectory.csv"
        if not p.exists():
            data.notes.append(f"no {name}-only baseline (baselines/{name}/trajectory.csv missing)")
            continue
        try:
            data.baselines[name] = read_trajectory(p, cov_path_for(p))
        except UwfuseError as e:
            data.notes.append(f"{name}-only baseline unreadable, skipped: {e}")


def _load_ground_truth(data: RunData) -> None:
    """``ground_truth.csv`` into ``data``, or a note saying why there is none."""
    from uwfuse.io.trajectory import read_ground_truth

    gt = data.run_dir / "ground_truth.csv"
    if gt.exists():
        try:
            data.ground_truth = read_ground_truth(gt)
        except UwfuseError as e:
            data.notes.append(f"ground truth unreadable, no error metrics: {e}")
    else:
        data.notes.append(
            "no ground truth (ground_truth.csv): error metrics and error figures omitted"
        )


def _load_estimates(data: RunData) -> None:
    """The estimate CSVs of ``estimates/`` into ``data``; a note for each one missing."""
    from uwfuse.io.estimates import (
        CAMERA_FILE,
        SONAR_FILE,
        read_camera_estimates,
        read_sonar_estimates,
    )

    est_dir = data.run_dir / "estimates"
    for attr, fname, reader in (
        ("sonar", SONAR_FILE, read_sonar_estimates),
        ("camera", CAMERA_FILE, read_camera_estimates),
    ):
        p = est_dir / fname
        if not p.exists():
            data.notes.append(f"estimates/{fname} missing: no {attr} inlier/disagreement figures")
            continue
        try:
            setattr(data, attr, reader(p))
        except UwfuseError as e:
            data.notes.append(f"estimates/{fname} unreadable, skipped: {e}")
