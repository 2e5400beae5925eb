"""Benchmark of ``uwfuse simulate``: frames per second of camera and sonar rendering, and
the wall time of a whole mission (target: 60 s at 640×480, 30 fps, in < 60 s).

    PYTHONPATH=. python benchmarks/bench_simulate.py [--duration 60] [--camera-size 640x480]
"""

from __future__ import annotations

import argparse
import dataclasses
import resource
import tempfile
import time

from uwfuse.sim.config import SimConfig
from uwfuse.sim.mission import Scene, camera_times_ns, simulate, sonar_times_ns


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--camera-size", default="640x480")
    ap.add_argument("--format", default="mcap", choices=["mcap", "folder", "both"])
    a = ap.parse_args()
    w, h = (int(v) for v in a.camera_size.split("x"))
    cfg = SimConfig(duration_s=a.duration)
    cfg = dataclasses.replace(cfg, camera=dataclasses.replace(cfg.camera, width=w, height=h))

    t0 = time.perf_counter()
    sc = Scene(cfg)
    print(f"scene setup: {time.perf_counter() - t0:.2f} s, world grid {sc.world.Z.shape}")
    ct, st = camera_times_ns(cfg), sonar_times_ns(cfg)
    n = min(60, len(ct))
    t0 = time.perf_counter()
    for i in range(n):
        sc.render_camera(i, ct[i])
    dt = time.perf_counter() - t0
    print(f"camera render {w}x{h}: {n / dt:.1f} frames/s ({1000 * dt / n:.1f} ms/frame)")
    m = min(30, len(st))
    t0 = time.perf_counter()
    for i in range(m):
        sc.render_sonar(i, st[i])
    dt = time.perf_counter() - t0
    print(
        f"sonar render {cfg.sonar.n_ranges}x{cfg.sonar.n_beams}: {m / dt:.1f} pings/s "
        f"({1000 * dt / m:.1f} ms/ping)"
    )
    formats = ("mcap", "folder") if a.format == "both" else (a.format,)
    with tempfile.TemporaryDirectory() as tmp:
        r = simulate(cfg, f"{tmp}/out", formats=formats)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        f"mission {a.duration:.0f} s ({r.n_camera} frames, {r.n_sonar} pings, {a.format}): "
        f"wall {r.wall_s:.1f} s (camera {r.camera_render_s:.1f} s, sonar "
        f"{r.sonar_render_s:.1f} s, encode+write {r.write_s:.1f} s), peak RSS {rss:.0f} MiB"
    )


if __name__ == "__main__":
    main()
