"""Benchmark of campaigns on Dask (not a test).

In one run, on simulated folder dives (``uwfuse simulate --format folder``):

1. four ``--dive-s`` dives as one campaign on ``LocalCluster(2 workers)`` against the same
   campaign serially (this process alone): the ratio of wall times;
2. one ``--long-s`` dive on ``LocalCluster(2)`` against ``LocalCluster(1)``: the ratio, and the
   serial share of the 1-worker run (fusion, evaluation, export, report: the stages that do
   not split over windows) with the bound it puts on the ratio (Amdahl, 2 workers);
3. one camera window and one sonar window of the long dive, each alone on a fresh
   1-worker cluster: its wall time and the worker's RSS before and at peak (psutil /
   ``ru_maxrss`` inside the task), for sizing workers;
4. the peak RSS of every worker of the runs above.

    PYTHONPATH=. python benchmarks/bench_campaign.py [--size 320x240] [--dive-s 20]
        [--long-s 120] [--out /tmp/bench_campaign]

Simulated dives are kept in ``--out`` and reused by the next run. Cluster start-up time is
printed apart and not in the ratios.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

from uwfuse.campaign import run_campaign
from uwfuse.cluster import open_backend, peak_rss_bytes, worker_memory
from uwfuse.pipeline import run_mission

MB = 1024 * 1024
SERIAL_STAGES = ("fuse_fused", "fuse_sonar", "fuse_camera", "evaluate", "export", "report")


def simulate(out: Path, duration: float, size: str, seed: int) -> Path:
    if (out / "scenario.json").exists():
        return out
    subprocess.run(
        [sys.executable, "-m", "uwfuse.cli.main", "-q", "simulate", str(out), "--duration",
         str(duration), "--camera-size", size, "--format", "folder", "--seed", str(seed),
         "--overwrite"],
        check=True,
    )  # fmt: skip
    return out


def probe_window(path: str, kind: str) -> dict:
    """Run the first full window of ``kind`` of the dive in this (worker) process: seconds,
    RSS before, after and at peak (MiB)."""
    import psutil

    from uwfuse.estimate.config import EstimateConfig
    from uwfuse.estimate.pool import limit_threads
    from uwfuse.estimate.tasks import open_plan, run_task
    from uwfuse.io.warnings import Warnings

    limit_threads()
    proc = psutil.Process()
    cfg = EstimateConfig()
    plan = open_plan(path, cfg, (None, None), None, None, Warnings())
    task = next(t for t in plan.tasks if t.kind == kind)
    rss0 = proc.memory_info().rss
    with contextlib.suppress(OSError):  # reset the peak (VmHWM) to now
        Path("/proc/self/clear_refs").write_text("5")
    t = time.perf_counter()
    r = run_task(path, cfg, plan.topics, task, int(2e9))
    dt = time.perf_counter() - t
    return {
        "kind": kind,
        "seconds": dt,
        "frames": r.frames,
        "window_s": (task.w1_ns - task.w0_ns) * 1e-9 if task.w1_ns and task.w0_ns else None,
        "rss_before_mib": rss0 / MB,
        "rss_after_mib": proc.memory_info().rss / MB,
        "peak_rss_mib": peak_rss_bytes() / MB,
    }


def peaks(client) -> list[float]:
    return sorted(round(m["peak_rss"] / MB) for m in worker_memory(client).values())


def timed_campaign(dives: list[Path], out: Path, **backend) -> tuple[float, float, list]:
    """(start-up s, campaign wall s, worker peak RSS MiB) of a campaign on a backend."""
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    with open_backend(**backend) as be:
        t1 = time.perf_counter()
        res = run_campaign(dives, out, be.executor, be.slots)
        t2 = time.perf_counter()
        mem = peaks(be.client) if be.client is not None else []
    assert not res.failed, res.failed
    return t1 - t0, t2 - t1, mem


def timed_dive(dive: Path, out: Path, n: int) -> tuple[float, dict, list]:
    """(wall s, stage timings, worker peak RSS MiB) of one dive on LocalCluster(n)."""
    shutil.rmtree(out, ignore_errors=True)
    with open_backend(cluster=f"local:{n}") as be:
        t = time.perf_counter()
        m = run_mission(dive, out, pool=be.executor, overwrite=True)
        dt = time.perf_counter() - t
        mem = peaks(be.client)
    return dt, m["stage_timings"], mem


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", default="320x240", help="camera WIDTHxHEIGHT of the dives")
    ap.add_argument("--dive-s", type=float, default=20.0)
    ap.add_argument("--dives", type=int, default=4)
    ap.add_argument("--long-s", type=float, default=120.0)
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench_campaign"))
    ap.add_argument("--skip-campaign", action="store_true", help="only the long dive")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    dives = [simulate(a.out / "dives" / f"dive{i}", a.dive_s, a.size, i) for i in range(a.dives)]
    long = simulate(a.out / "long" / "dive", a.long_s, a.size, 100)
    print(f"simulated in {time.perf_counter() - t:.0f} s (camera {a.size})", flush=True)

    serial = dask2 = su2 = float("nan")
    mem_c: list = []
    if not a.skip_campaign:
        serial = timed_campaign(dives, a.out / "serial", workers=1)[1]
        su2, dask2, mem_c = timed_campaign(dives, a.out / "cluster", cluster="local:2")
    print(f"campaign of {a.dives} × {a.dive_s:.0f} s dives: serial {serial:.1f} s, "
          f"LocalCluster(2) {dask2:.1f} s (+{su2:.1f} s start-up) → {serial / dask2:.2f}×; "
          f"worker peak RSS {mem_c} MiB", flush=True)  # fmt: skip

    t1, st1, mem1 = timed_dive(long, a.out / "long1", 1)
    t2, st2, mem2 = timed_dive(long, a.out / "long2", 2)
    ser = sum(st1[k] for k in SERIAL_STAGES if k in st1)
    bound = t1 / (ser + (t1 - ser) / 2)
    print(f"one {a.long_s:.0f} s dive: 1 worker {t1:.1f} s, 2 workers {t2:.1f} s → "
          f"{t1 / t2:.2f}×; serial share {ser:.1f} s = {ser / t1:.0%} "
          f"({', '.join(f'{k} {st1[k]:.1f}' for k in SERIAL_STAGES if k in st1)}) bounds it "
          f"at {bound:.2f}×; estimate {st1['estimate']:.1f} s → {st2['estimate']:.1f} s; "
          f"worker peak RSS {mem1} / {mem2} MiB", flush=True)  # fmt: skip
    est = json.loads((a.out / "long1" / "estimates" / "manifest.json").read_text())
    n_tasks = est.get("counts", {}).get("tasks")
    print(f"  long dive: {n_tasks} estimate tasks, {st1['estimate'] / max(n_tasks, 1):.1f} s "
          "per task on 1 worker (camera aid included)", flush=True)  # fmt: skip

    probes = []
    for kind in ("camera", "sonar"):
        with open_backend(cluster="local:1") as be:
            probes.append(be.client.submit(probe_window, str(long), kind, pure=False).result())
    for p in probes:
        print(f"  {p['kind']} window ({p['frames']} frames): {p['seconds']:.1f} s, RSS "
              f"{p['rss_before_mib']:.0f} → {p['rss_after_mib']:.0f} MiB, peak "
              f"{p['peak_rss_mib']:.0f} MiB", flush=True)  # fmt: skip
    summary = {
        "size": a.size, "campaign": {"dives": a.dives, "dive_s": a.dive_s, "serial_s": serial,
        "cluster2_s": dask2, "ratio": serial / dask2, "startup_s": su2, "peak_rss_mib": mem_c},
        "long": {"dive_s": a.long_s, "w1_s": t1, "w2_s": t2, "ratio": t1 / t2,
                 "serial_s": ser, "bound": bound, "stages_w1": st1, "stages_w2": st2,
                 "tasks": n_tasks, "peak_rss_mib": [mem1, mem2]},
        "windows": probes,
    }  # fmt: skip
    (a.out / "bench_campaign.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"→ {a.out / 'bench_campaign.json'}")


if __name__ == "__main__":
    main()
