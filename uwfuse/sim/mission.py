"""Run one simulated mission: build the world and path, render every frame in time order,
stream them to the writers (never holding the mission in memory), then commit the outputs.

Camera frames at ``i / fps`` from ``start_time_s``; sonar pings at a jittered period set by
the range (:meth:`SonarConfig.ping_period_s`), starting ``ping_offset_s`` after the first
frame, so pings and frames are not synchronised. Ground truth at the camera frame times.
Each frame and ping draws its noise from its own seeded generator
(``default_rng([seed, sensor, index])``): same seed, same frames.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from uwfuse.geometry import matrix_to_quat_wxyz_batch, rpy_to_matrix_batch
from uwfuse.io.trajectory import Trajectory, write_ground_truth
from uwfuse.sim.camera import CameraRenderer
from uwfuse.sim.config import SimConfig
from uwfuse.sim.scenarios import degraded, outage_windows, scenario_record
from uwfuse.sim.sonar import SonarRenderer
from uwfuse.sim.vehicle import VehiclePath
from uwfuse.sim.world import World
from uwfuse.sim.writers import (
    FOLDER_ENTRIES,
    MCAP_NAME,
    FolderMissionWriter,
    Staging,
    camera_yaml,
    check_out_dir,
    encode_image,
    sonar_yaml,
    write_scenario,
)

log = logging.getLogger("uwfuse")


@dataclass
class SimResult:
    """What a run produced, with timings (s) for the benchmark."""

    out: Path
    n_camera: int = 0
    n_sonar: int = 0
    camera_render_s: float = 0.0
    sonar_render_s: float = 0.0
    write_s: float = 0.0
    wall_s: float = 0.0
    files: list[str] = field(default_factory=list)


def camera_times_ns(cfg: SimConfig) -> np.ndarray:
    """Integer-ns timestamps of the camera frames."""
    n = int(np.floor(cfg.duration_s * cfg.camera.fps + 1e-9))
    start = int(round(cfg.start_time_s * 1e9))
    return start + np.round(np.arange(n) * (1e9 / cfg.camera.fps)).astype(np.int64)


def sonar_times_ns(cfg: SimConfig) -> np.ndarray:
    """Integer-ns timestamps of the sonar pings (jittered period, offset from the camera)."""
    s = cfg.sonar
    rng = np.random.default_rng([cfg.seed, 5])
    period = s.ping_period_s()
    n_max = int(cfg.duration_s / (period * (1 - s.ping_jitter)) + 2)
    steps = period * (1.0 + s.ping_jitter * rng.uniform(-1, 1, n_max))
    t = s.ping_offset_s + np.concatenate([[0.0], np.cumsum(steps[:-1])])
    t = t[t < cfg.duration_s]
    start = int(round(cfg.start_time_s * 1e9))
    return start + np.round(t * 1e9).astype(np.int64)


class Scene:
    """World, path and renderers of a configuration (tests render single frames with it)."""

    def __init__(self, cfg: SimConfig):
        self.cfg = cfg
        self.path = VehiclePath(cfg)
        self.world = World(cfg, *self.path.xy_bounds(), self.path.z_range())
        self.camera = CameraRenderer(cfg, self.world)
        self.sonar = SonarRenderer(cfg, self.world)
        self.windows = outage_windows(cfg)
        self.t0_ns = int(round(cfg.start_time_s * 1e9))

    def t_rel(self, t_ns: int) -> float:
        return (int(t_ns) - self.t0_ns) * 1e-9

    def render_camera(self, index: int, t_ns: int) -> np.ndarray:
        tr = self.t_rel(t_ns)
        c = self.cfg.camera
        rng = np.random.default_rng([self.cfg.seed, 1, index])
        kind = degraded(self.windows, "camera", tr)
        if c.motion_blur_samples <= 1:
            return self.camera.render(self.path.T_world_body(tr), rng, kind)
        acc = None
        ts = tr + np.linspace(-0.5, 0.5, c.motion_blur_samples) * c.exposure_s
        saved = self.camera.log_gain
        for k, ti in enumerate(ts):
            if k:
                self.camera.log_gain = saved
            img = self.camera.render(self.path.T_world_body(ti), rng, kind).astype(np.float32)
            acc = img if acc is None else acc + img
        return np.clip(acc / len(ts) + 0.5, 0, 255).astype(np.uint8)

    def render_sonar(self, index: int, t_ns: int) -> np.ndarray:
        tr = self.t_rel(t_ns)
        rng = np.random.default_rng([self.cfg.seed, 2, index])
        kind = degraded(self.windows, "sonar", tr)
        return self.sonar.render(self.path.T_world_body(tr), rng, dropout=kind is not None)

    def ground_truth(self, t_ns: np.ndarray) -> Trajectory:
        tr = (np.asarray(t_ns, np.int64) - self.t0_ns) * 1e-9
        pos, rpy = self.path.pose(tr)
        rpy = rpy.copy()
        rpy[:, 2] = np.arctan2(np.sin(rpy[:, 2]), np.cos(rpy[:, 2]))
        t_s = (
            np.asarray(t_ns, np.int64) // 1_000_000_000 + (np.asarray(t_ns) % 1_000_000_000) * 1e-9
        )
        return Trajectory(t_s.astype(float), pos, rpy)


def simulate(
    cfg: SimConfig,
    out: str | Path,
    formats: tuple[str, ...] = ("mcap", "folder"),
    overwrite: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> SimResult:
    """Render the mission of ``cfg`` into folder ``out`` (``mission.mcap`` and/or the folder
    layout, plus ``scenario.json``). Refuses a non-empty ``out`` unless ``overwrite``."""
    from uwfuse.io.mcap_writer import McapMissionWriter

    t_start = time.perf_counter()
    out = Path(out)
    check_out_dir(out, overwrite)
    scene = Scene(cfg)
    cam_t = camera_times_ns(cfg)
    son_t = sonar_times_ns(cfg)
    log.info(
        "simulate: %s, %.1f s, %d camera frames (%dx%d), %d sonar pings (%d×%d), seed %d",
        cfg.scenario, cfg.duration_s, len(cam_t), cfg.camera.width, cfg.camera.height,
        len(son_t), cfg.sonar.n_ranges, cfg.sonar.n_beams, cfg.seed,
    )  # fmt: skip
    result = SimResult(out=out)
    gt = scene.ground_truth(cam_t)
    quats = matrix_to_quat_wxyz_batch(rpy_to_matrix_batch(gt.orientations_rpy))
    record = scenario_record(cfg, scene.windows)
    cam_yaml, son_yaml = camera_yaml(cfg), sonar_yaml(cfg)
    staging = Staging(out)
    folder = mcap = mcap_fh = None
    enc = cfg.camera.encoding
    file_enc = "jpeg" if enc == "jpeg" else "png"
    try:
        if "folder" in formats:
            folder = FolderMissionWriter(
                staging.path, cam_yaml, son_yaml, "jpg" if enc == "jpeg" else "png",
                cfg.sonar.file_format,
            )  # fmt: skip
        if "mcap" in formats:
            mcap_fh = open(staging.path / MCAP_NAME, "wb")
            mcap = McapMissionWriter(mcap_fh, enc, cfg.camera.jpeg_quality)
            mcap.add_metadata("uwfuse.camera", cam_yaml)
            mcap.add_metadata("uwfuse.sonar", son_yaml)
            mcap.add_metadata("uwfuse.scenario", record)
        K = scene.camera.K
        D = scene.camera.D
        # events in time order: (t_ns, kind, index); camera before sonar on a tie
        events = sorted(
            [(int(t), 0, i) for i, t in enumerate(cam_t)]
            + [(int(t), 1, i) for i, t in enumerate(son_t)]
        )
        total = len(events)
        for k, (t_ns, kind, i) in enumerate(events):
            if kind == 0:
                a = time.perf_counter()
                img = scene.render_camera(i, t_ns)
                b = time.perf_counter()
                data = (
                    encode_image(img, file_enc, cfg.camera.jpeg_quality) if enc != "raw" else None
                )
                if folder is not None:
                    folder.write_camera(
                        t_ns, data if data is not None else encode_image(img, "png")
                    )
                if mcap is not None:
                    mcap.write_camera(t_ns, img, encoded=data)
                    mcap.write_camera_info(t_ns, cfg.camera.width, cfg.camera.height, K, D)
                    mcap.write_pose(t_ns, gt.positions_xyz[i], quats[i])
                result.camera_render_s += b - a
                result.write_s += time.perf_counter() - b
                result.n_camera += 1
            else:
                a = time.perf_counter()
                ping = scene.render_sonar(i, t_ns)
                b = time.perf_counter()
                if folder is not None:
                    folder.write_sonar(t_ns, ping)
                if mcap is not None:
                    mcap.write_sonar(
                        t_ns, ping, scene.sonar.ranges, scene.sonar.bearings,
                        np.radians(cfg.sonar.vertical_aperture_deg), cfg.sonar.frequency_hz,
                        cfg.sonar.sound_speed_mps,
                    )  # fmt: skip
                result.sonar_render_s += b - a
                result.write_s += time.perf_counter() - b
                result.n_sonar += 1
            if progress is not None:
                progress(k + 1, total)
        if folder is not None:
            folder.finish(gt, record)
        else:  # MCAP only: ground truth is small, keep it as CSV too
            write_scenario(staging.path, record)
            write_ground_truth(staging.path / "ground_truth.csv", gt)
        if mcap is not None:
            mcap.close()
            mcap_fh.close()
        if overwrite:  # replace everything a previous run may have left, not only our outputs
            for name in (*FOLDER_ENTRIES, MCAP_NAME):
                p = out / name
                if p.exists() and not (staging.path / name).exists():
                    if p.is_dir():
                        import shutil

                        shutil.rmtree(p)
                    else:
                        p.unlink()
        result.files = sorted(p.name for p in staging.path.iterdir())
        staging.commit()
    except BaseException:
        if folder is not None:
            folder.close()
        if mcap_fh is not None and not mcap_fh.closed:
            mcap_fh.close()
        staging.abort()
        raise
    result.wall_s = time.perf_counter() - t_start
    log.info(
        "simulate: wrote %s in %.1f s (camera %.1f s, sonar %.1f s, writing %.1f s)",
        ", ".join(result.files), result.wall_s, result.camera_render_s, result.sonar_render_s,
        result.write_s,
    )  # fmt: skip
    return result
