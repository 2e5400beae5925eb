"""Benchmark of ``uwfuse simulate``: frames per second of camera and sonar rendering, serial
and with worker processes, and the wall time and peak memory of whole missions (target: 60 s
at 640×480, 30 fps, in < 60 s on 2 cores, memory flat in the duration).

    PYTHONPATH=. python benchmarks/bench_simulate.py [--duration 60] [--camera-size 640x480]
        [--workers N] [--short 15]

Each mission runs in a fresh process (so its peak RSS is its own): the wall time is the
``simulate`` call's, the peak RSS that of the writing process and of the largest worker.
A second, shorter mission (``--short`` s) shows whether memory grows with the duration.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

from uwfuse.sim.config import SimConfig
from uwfuse.sim.mission import Scene, camera_times_ns, render_stream, simulate, sonar_times_ns


def _cfg(duration: float, size: str) -> SimConfig:
    w, h = (int(v) for v in size.split("x"))
    return SimConfig(duration_s=duration).replace(camera={"width": w, "height": h})


def _rate(scene: Scene, events, first_ping, workers: int) -> float:
    """Events per second through :func:`render_stream` (camera frames finished too), after
    the workers have started (their start-up is not a rendering cost)."""
    stream = render_stream(scene, events, first_ping, workers)
    gain = None
    t0 = None
    n = 0
    for (_, kind, i), payload, _ in stream:
        if kind == 0:
            _, gain = scene.camera_finish(i, payload, gain)
        if t0 is None:  # first result: pool is up
            t0 = time.perf_counter()
            continue
        n += 1
    return n / (time.perf_counter() - t0)


def _mission(duration: float, size: str, workers: int, fmt: str) -> dict:
    """Run one mission in this process; its wall time and peak RSS (MiB)."""
    cfg = _cfg(duration, size)
    formats = ("mcap", "folder") if fmt == "both" else (fmt,)
    with tempfile.TemporaryDirectory() as tmp:
        r = simulate(cfg, f"{tmp}/out", formats=formats, workers=workers)
        size_mb = sum(p.stat().st_size for p in r.out.rglob("*") if p.is_file()) / 1e6
    return {
        "wall_s": r.wall_s, "n_camera": r.n_camera, "n_sonar": r.n_sonar, "out_mb": size_mb,
        "rss_self_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "rss_worker_mib": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024,
        "cpu_s": sum(getattr(os.times(), k) for k in ("user", "system", "children_user",
                                                      "children_system")),
    }  # fmt: skip


def _mission_subprocess(duration: float, size: str, workers: int, fmt: str) -> dict:
    args = [sys.executable, __file__, "--mission-json", "--duration", str(duration)]
    args += ["--camera-size", size, "--workers", str(workers), "--format", fmt]
    out = subprocess.run(args, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--short", type=float, default=15.0, help="second mission, s (0: none)")
    ap.add_argument("--camera-size", default="640x480")
    ap.add_argument("--format", default="mcap", choices=["mcap", "folder", "both"])
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--frames", type=int, default=90, help="camera frames per rate test")
    ap.add_argument("--mission-json", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.mission_json:
        print(json.dumps(_mission(a.duration, a.camera_size, a.workers, a.format)))
        return

    cfg = _cfg(a.duration, a.camera_size)
    t0 = time.perf_counter()
    sc = Scene(cfg)
    print(f"scene setup: {time.perf_counter() - t0:.2f} s, world grid {sc.world.Z.shape}")
    ct, st = camera_times_ns(cfg), sonar_times_ns(cfg)
    cam_ev = [(int(t), 0, i) for i, t in enumerate(ct[: a.frames + 1])]
    son_ev = [(int(t), 1, i) for i, t in enumerate(st[: a.frames // 3 + 1])]
    son = f"{cfg.sonar.n_beams} beams x {cfg.sonar.n_ranges} range bins"
    for w in sorted({1, a.workers}):
        fc = _rate(sc, cam_ev, int(st[0]), w)
        fs = _rate(sc, son_ev, int(st[0]), w)
        print(
            f"workers {w}: camera {a.camera_size} {fc:.1f} frames/s ({1000 / fc:.1f} ms/frame), "
            f"sonar {son} {fs:.1f} pings/s ({1000 / fs:.1f} ms/ping)"
        )
    durations = [a.duration] + ([a.short] if a.short > 0 else [])
    for d in durations:
        r = _mission_subprocess(d, a.camera_size, a.workers, a.format)
        print(
            f"mission {d:.0f} s {a.camera_size} ({r['n_camera']} frames, {r['n_sonar']} pings, "
            f"{a.format}, {r['out_mb']:.0f} MB) with {a.workers} worker(s): wall "
            f"{r['wall_s']:.1f} s, CPU {r['cpu_s']:.1f} s, peak RSS {r['rss_self_mib']:.0f} MiB"
            f" (largest worker {r['rss_worker_mib']:.0f} MiB)"
        )
    print(f"load average at the end: {os.getloadavg()[0]:.1f} (other processes share the cores)")


if __name__ == "__main__":
    main()
