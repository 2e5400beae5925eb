"""Run one simulated mission: build the world and path, render every frame in time order,
stream them to the writers (never holding the mission in memory), then commit the outputs.

Camera frames at ``i / fps`` from ``start_time_s``; sonar pings at a jittered period set by
the range (:meth:`SonarConfig.ping_period_s`), starting ``ping_offset_s`` after the first
frame, so pings and frames are not synchronised. Ground truth at the camera frame times.
Each frame and ping draws its noise from its own seeded generator
(``default_rng([seed, sensor, index])``): same seed, same frames. The navigation sensors
(:mod:`uwfuse.sim.navsensors`) draw from streams of their own and are written beside them.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uwfuse.io.nav_inputs import write_nav_dir
from uwfuse.io.trajectory import Trajectory, write_ground_truth
from uwfuse.sim.camera import CameraRenderer
from uwfuse.sim.config import SimConfig
from uwfuse.sim.navsensors import NavMcapStream, nav_samples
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

    def camera_signal(self, index: int, t_ns: int) -> list[tuple[np.ndarray, float]]:
        """Noise-free irradiance and exposure target of frame ``index`` at ``t_ns``: one
        (S, log gain target) per motion-blur sample. Independent of every other frame."""
        tr = self.t_rel(t_ns)
        c = self.cfg.camera
        kind = degraded(self.windows, "camera", tr)
        if c.motion_blur_samples <= 1:
            ts = [tr]
        else:
            ts = tr + np.linspace(-0.5, 0.5, c.motion_blur_samples) * c.exposure_s
        return [self.camera.signal(self.path.T_world_body(ti), kind) for ti in ts]

    def camera_finish(
        self, index: int, signals: list[tuple[np.ndarray, float]], log_gain: float | None
    ) -> tuple[np.ndarray, float]:
        """Expose frame ``index`` (signals from :meth:`camera_signal`) after a frame that
        left the auto-exposure at ``log_gain`` (None: first frame); adds the frame's own
        seeded noise (``default_rng([seed, 1, index])``). Returns (uint8 image, new state)."""
        rng = np.random.default_rng([self.cfg.seed, 1, index])
        cam = self.camera
        if len(signals) == 1:
            S, lg = signals[0]
            g = cam.next_gain(log_gain, lg)
            return cam.finish(S, g, rng), g
        acc = None
        for S, lg in signals:  # every blur sample starts from the previous frame's state
            g = cam.next_gain(log_gain, lg)
            img = cam.finish(S, g, rng).astype(np.float32)
            acc = img if acc is None else acc + img
        return np.clip(acc / len(signals) + 0.5, 0, 255).astype(np.uint8), g

    def render_camera(self, index: int, t_ns: int) -> np.ndarray:
        """Frame ``index`` at ``t_ns``, following the previous frame rendered by this scene
        (auto-exposure state in ``self.camera.log_gain``)."""
        img, self.camera.log_gain = self.camera_finish(
            index, self.camera_signal(index, t_ns), self.camera.log_gain
        )
        return img

    def calibrate_sonar(self, t_ns: int) -> None:
        """Fix the sonar intensity normalisation on the ping at ``t_ns`` (the first ping)."""
        self.sonar.calibrate(self.path.T_world_body(self.t_rel(t_ns)))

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


# ----- rendering, in this process or in a pool of worker processes -----
# Every frame and ping depends only on the configuration and its index: noise from its own
# generator, the sonar normalisation fixed on the first ping, and the camera's auto-exposure
# (the one state carried from frame to frame) applied by the writing process in
# Scene.camera_finish. So any number of workers renders the same bytes.

_WORKER_SCENE: Scene | None = None


def _init_worker(cfg: SimConfig, first_ping_ns: int | None) -> None:
    global _WORKER_SCENE
    import cv2

    cv2.setNumThreads(1)  # the processes are the parallelism
    _WORKER_SCENE = Scene(cfg)
    if first_ping_ns is not None:
        _WORKER_SCENE.calibrate_sonar(first_ping_ns)


def _render_event(scene: Scene, event: tuple[int, int, int]):
    t_ns, kind, i = event
    a = time.perf_counter()
    if kind == 0:
        payload = scene.camera_signal(i, t_ns)
    else:
        payload = scene.render_sonar(i, t_ns)
    return payload, time.perf_counter() - a


def _work(event: tuple[int, int, int]):
    assert _WORKER_SCENE is not None
    return _render_event(_WORKER_SCENE, event)


def render_stream(
    scene: Scene, events: list[tuple[int, int, int]], first_ping_ns: int | None, workers: int = 1
) -> Iterator[tuple[tuple[int, int, int], Any, float]]:
    """Yield ``(event, payload, render_s)`` for events ``(t_ns, kind, index)`` in the given
    order; kind 0: camera, payload from :meth:`Scene.camera_signal`; kind 1: sonar, payload
    the ping image. ``workers`` > 1: rendered by a process pool, at most ``4 × workers``
    events in flight (memory stays flat with the mission's length)."""
    if first_ping_ns is not None:
        scene.calibrate_sonar(first_ping_ns)
    if workers <= 1 or len(events) < 2:
        for ev in events:
            yield (ev, *_render_event(scene, ev))
        return
    import multiprocessing as mp
    from collections import deque

    ctx = mp.get_context("spawn")  # no fork of a process with OpenCV's threads running
    with ctx.Pool(workers, initializer=_init_worker, initargs=(scene.cfg, first_ping_ns)) as pool:
        pending: deque = deque()
        it = iter(events)

        def submit() -> None:
            ev = next(it, None)
            if ev is not None:
                pending.append((ev, pool.apply_async(_work, (ev,))))

        for _ in range(4 * workers):
            submit()
        while pending:
            ev, res = pending.popleft()
            payload, dt = res.get()
            submit()
            yield ev, payload, dt


@dataclass
class _Sink:
    """The open writers of one run: each rendered frame or ping goes to every one of them, and
    its timings (s) and count into ``result``."""

    cfg: SimConfig
    scene: Scene
    gt: Trajectory
    quats: np.ndarray  # the ground truth's orientations, (N, 4) w, x, y, z
    folder: FolderMissionWriter | None
    mcap: Any
    result: SimResult
    log_gain: Any = None  # camera auto-exposure state, carried from frame to frame
    nav: NavMcapStream | None = None  # the navigation messages, between frames in time order

    def event(self, t_ns: int, kind: int, i: int, payload: Any, render_s: float) -> None:
        """One rendered event (kind 0: camera frame, 1: sonar ping), after the navigation
        messages stamped before it."""
        if self.nav is not None:
            self.nav.flush(t_ns)
        if kind == 0:
            self.camera(t_ns, i, payload, render_s)
        else:
            self.sonar(t_ns, payload, render_s)

    def camera(self, t_ns: int, i: int, payload: Any, render_s: float) -> None:
        """Finish camera frame ``i`` (exposure, noise), encode it and write it with its
        CameraInfo and the ground-truth pose."""
        cfg, result = self.cfg, self.result
        enc = cfg.camera.encoding
        file_enc = "jpeg" if enc == "jpeg" else "png"
        a = time.perf_counter()
        img, self.log_gain = self.scene.camera_finish(i, payload, self.log_gain)
        b = time.perf_counter()
        data = encode_image(img, file_enc, cfg.camera.jpeg_quality) if enc != "raw" else None
        if self.folder is not None:
            self.folder.write_camera(t_ns, data if data is not None else encode_image(img, "png"))
        if self.mcap is not None:
            cam = self.scene.camera
            self.mcap.write_camera(t_ns, img, encoded=data)
            self.mcap.write_camera_info(t_ns, cfg.camera.width, cfg.camera.height, cam.K, cam.D)
            self.mcap.write_pose(t_ns, self.gt.positions_xyz[i], self.quats[i])
        result.camera_render_s += render_s + b - a
        result.write_s += time.perf_counter() - b
        result.n_camera += 1

    def sonar(self, t_ns: int, ping: np.ndarray, render_s: float) -> None:
        """Write one rendered sonar ping."""
        cfg, son = self.cfg, self.scene.sonar
        b = time.perf_counter()
        if self.folder is not None:
            self.folder.write_sonar(t_ns, ping)
        if self.mcap is not None:
            self.mcap.write_sonar(
                t_ns, ping, son.ranges, son.bearings, np.radians(cfg.sonar.vertical_aperture_deg),
                cfg.sonar.frequency_hz, cfg.sonar.sound_speed_mps,
            )  # fmt: skip
        self.result.sonar_render_s += render_s
        self.result.write_s += time.perf_counter() - b
        self.result.n_sonar += 1


def _remove_stale(out: Path, staged: Path) -> None:
    """Remove what a previous run left in ``out`` that this run (staged in ``staged``) does not
    write, so the committed folder holds only this run's outputs."""
    import shutil

    for name in (*FOLDER_ENTRIES, MCAP_NAME):
        p = out / name
        if p.exists() and not (staged / name).exists():
            if p.is_dir():
                shutil.rmtree(p)
            else:
                p.unlink()


def simulate(
    cfg: SimConfig,
    out: str | Path,
    formats: tuple[str, ...] = ("mcap", "folder"),
    overwrite: bool = False,
    progress: Callable[[int, int], None] | None = None,
    workers: int = 1,
) -> SimResult:
    """Render the mission of ``cfg`` into folder ``out`` (``mission.mcap`` and/or the folder
    layout, plus ``scenario.json``). Refuses a non-empty ``out`` unless ``overwrite``.

    ``workers`` > 1 renders frames and pings in that many processes (the output is
    byte-identical to ``workers=1``); the frames are written in time order by this process.
    ``render_s`` timings then add up the workers' time (CPU-seconds, not wall).
    """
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
    quats = gt.orientations_quat_wxyz
    record = scenario_record(cfg, scene.windows)
    cam_yaml, son_yaml = camera_yaml(cfg), sonar_yaml(cfg)
    staging = Staging(out)
    folder = mcap = mcap_fh = None
    enc = cfg.camera.encoding
    nav = nav_samples(cfg, scene.path)
    nav_mcap = None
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
            nav_mcap = NavMcapStream(cfg, nav, mcap)
        # events in time order: (t_ns, kind, index); camera before sonar on a tie
        events = sorted(
            [(int(t), 0, i) for i, t in enumerate(cam_t)]
            + [(int(t), 1, i) for i, t in enumerate(son_t)]
        )
        total = len(events)
        sink = _Sink(cfg, scene, gt, quats, folder, mcap, result, nav=nav_mcap)
        stream = render_stream(scene, events, son_t[0] if len(son_t) else None, workers)
        for k, ((t_ns, kind, i), payload, render_s) in enumerate(stream):
            sink.event(t_ns, kind, i, payload, render_s)
            if progress is not None:
                progress(k + 1, total)
        if nav_mcap is not None:
            nav_mcap.flush()
        if folder is not None:
            write_nav_dir(staging.path, nav)
            folder.finish(gt, record)
        else:  # MCAP only: ground truth is small, keep it as CSV too
            write_scenario(staging.path, record)
            write_ground_truth(staging.path / "ground_truth.csv", gt)
        if mcap is not None:
            mcap.close()
            mcap_fh.close()
        if overwrite:  # replace everything a previous run may have left, not only our outputs
            _remove_stale(out, staging.path)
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
        "simulate: wrote %s in %.1f s with %d worker(s) (camera %.1f s, sonar %.1f s, "
        "writing %.1f s)", ", ".join(result.files), result.wall_s, workers,
        result.camera_render_s, result.sonar_render_s, result.write_s,
    )  # fmt: skip
    return result
