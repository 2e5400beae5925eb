"""Campaigns (issue 25): three short simulated dives on local processes and on a real
process-based Dask cluster — every data file byte-identical, a worker killed mid-campaign
rescheduled, an unreadable dive reported as failed while the others complete and a re-run
keeping the finished dives."""

from __future__ import annotations

import csv
import os
import shutil
import signal
import threading
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from uwfuse.campaign import dive_names, is_complete
from uwfuse.cli.main import cli

distributed = pytest.importorskip(
    "distributed", reason="Dask distributed not installed (pip install 'uwfuse[cluster]')"
)

#: what a run folder holds besides its data: timings, the report and its figures
NOT_DATA = {"manifest.json", "report.html"}


def data_files(run_dir: Path) -> dict[str, bytes]:
    """Every data file of a run folder (CSVs, trajectories, covariances, metrics, MCAP) by
    relative path; the manifests (timings) and the report left out."""
    return {
        str(p.relative_to(run_dir)): p.read_bytes()
        for p in sorted(run_dir.rglob("*"))
        if p.is_file() and p.name not in NOT_DATA and "figures" not in p.parts
    }


def invoke(*args: str) -> object:
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def rows(campaign_dir: Path) -> dict[str, dict]:
    with (campaign_dir / "campaign.csv").open(newline="") as fh:
        return {r["name"]: r for r in csv.DictReader(fh)}


@pytest.fixture(scope="module")
def dives(tmp_path_factory) -> list[Path]:
    root = tmp_path_factory.mktemp("dives")
    out = []
    for seed in range(3):
        d = root / f"dive{seed}"
        r = invoke("-q", "simulate", str(d), "--duration", "4", "--camera-size", "160x120",
                   "--format", "folder", "--seed", str(seed), "--workers", "1")  # fmt: skip
        assert r.exit_code == 0, r.output
        out.append(d)
    return out


@pytest.fixture(scope="module")
def local_campaign(dives, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("local") / "campaign"
    r = invoke("run", *map(str, dives), "-o", str(out))
    assert r.exit_code == 0, r.output
    return out


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address=":0", memory_limit="2GiB", silence_logs=40,
    ) as lc:  # fmt: skip
        yield lc


def assert_same_dives(a: Path, b: Path, names: list[str]) -> None:
    for name in names:
        fa, fb = data_files(a / name), data_files(b / name)
        assert fa.keys() == fb.keys(), name
        assert "trajectory_cov.npy" in fa and "estimates/camera_estimates.csv" in fa
        diff = [k for k in fa if fa[k] != fb[k]]
        assert not diff, f"{name}: differ from the local run: {diff}"


def test_dive_names_do_not_collide(tmp_path):
    for d in ("a", "b/c"):
        (tmp_path / d).mkdir(parents=True)
        (tmp_path / d / "mission.mcap").write_bytes(b"")
    (tmp_path / "folder.dive").mkdir()
    inputs = [tmp_path / "a/mission.mcap", tmp_path / "b/c/mission.mcap", tmp_path / "folder.dive"]
    assert dive_names(inputs) == ["a__mission", "b__c__mission", "folder.dive"]
    assert dive_names([tmp_path / "a/mission.mcap"] * 2) == ["mission", "mission-2"]


def test_local_campaign_rows_match_each_dive(local_campaign, dives):
    """campaign.csv: a row a dive, in input order, its numbers those of the dive's metrics."""
    import json

    r = rows(local_campaign)
    assert list(r) == ["dive0", "dive1", "dive2"]
    for name, d in zip(r, dives, strict=True):
        assert r[name]["status"] == "ok" and r[name]["input"] == str(d)
        m = json.loads((local_campaign / name / "metrics.json").read_text())["trajectories"]
        ev = m["fused"]["evaluation"]
        assert float(r[name]["ate_rmse_m"]) == pytest.approx(
            ev["ate"]["unaligned"]["translation_m"]["rmse"], rel=1e-5
        )
        assert float(r[name]["drift_pct"]) == pytest.approx(ev["drift"]["final_pct"], rel=1e-5)
        assert float(r[name]["duration_s"]) == pytest.approx(3.9667, abs=1e-3)
        # the simulator's depth, AHRS, DVL and INS are on by default: the fused run has them
        assert r[name]["sensors"] == "sonar+camera+depth+attitude+dvl+ins"
        assert r[name]["warnings"] == "0"
        assert is_complete(local_campaign / name)
    index = (local_campaign / "index.html").read_text()
    assert all(f'href="{n}/report.html"' in index for n in r)


def test_dask_campaign_is_byte_identical(local_campaign, dives, cluster, tmp_path):
    """The same campaign on a running scheduler (two worker processes) via the CLI."""
    out = tmp_path / "campaign"
    r = invoke("run", *map(str, dives), "-o", str(out), "--scheduler", cluster.scheduler_address)
    assert r.exit_code == 0, r.output
    assert_same_dives(local_campaign, out, ["dive0", "dive1", "dive2"])
    assert (out / "campaign.csv").read_bytes() == (local_campaign / "campaign.csv").read_bytes()


@pytest.mark.slow  # 1-3 min on the shared 2-core machine: a whole campaign on a fresh cluster
def test_killed_worker_is_rescheduled(local_campaign, dives, tmp_path):
    """SIGKILL a worker while it runs a task: Dask reruns the task elsewhere (the nanny restarts
    the worker) and the campaign's files are those of the local run."""
    from uwfuse.campaign import run_campaign, write_campaign
    from uwfuse.cluster import open_backend

    out = tmp_path / "campaign"
    killed: dict = {}
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address=":0", silence_logs=50,
    ) as lc, open_backend(scheduler=lc.scheduler_address) as be:  # fmt: skip
        pids = be.client.run(os.getpid)
        result: dict = {}
        t = threading.Thread(
            target=lambda: result.update(r=run_campaign(dives, out, be.executor, be.slots))
        )
        t.start()
        deadline = time.monotonic() + 60
        while not killed and time.monotonic() < deadline:
            busy = {w: ks for w, ks in be.client.processing().items() if ks}
            if busy:
                worker, keys = next(iter(busy.items()))
                time.sleep(0.5)  # well into the task
                os.kill(pids[worker], signal.SIGKILL)
                killed.update(worker=worker, keys=keys)
            time.sleep(0.05)
        t.join(timeout=300)
        assert killed, "no task ever started"
        assert not t.is_alive()
        assert killed["worker"] not in be.client.scheduler_info()["workers"]
    assert [d.status for d in result["r"].dives] == ["ok"] * 3
    write_campaign(out, result["r"])
    assert_same_dives(local_campaign, out, ["dive0", "dive1", "dive2"])
    assert (out / "campaign.csv").read_bytes() == (local_campaign / "campaign.csv").read_bytes()


def test_unreadable_dive_fails_alone_and_rerun_resumes(local_campaign, dives, cluster, tmp_path):
    """Of [dive0, an unreadable dive, dive2] on Dask: the bad one is a failed row (exit 1), the
    other two complete — dive0 kept from an earlier (complete) run folder, dive2 whose folder
    was left unfinished (no manifest) run again — identical to the local run."""
    bad = dives[1].parent / "unreadable"
    shutil.rmtree(bad, ignore_errors=True)
    shutil.copytree(dives[1], bad)
    (bad / "sonar.yaml").write_text("{{{ :: not yaml\n")
    out = tmp_path / "campaign"
    shutil.copytree(local_campaign / "dive0", out / "dive0")
    shutil.copytree(local_campaign / "dive2", out / "dive2")
    (out / "dive2" / "manifest.json").unlink()  # as if stopped before the end
    (out / "dive2" / "trajectory.csv").write_text("stale\n")
    r = CliRunner().invoke(
        cli, ["run", str(dives[0]), str(bad), str(dives[2]), "-o", str(out),
              "--scheduler", cluster.scheduler_address],
    )  # fmt: skip
    assert r.exit_code == 1, r.output
    assert "1 of 3 dives failed: unreadable" in r.stderr
    got = rows(out)
    assert [got[n]["status"] for n in ("dive0", "unreadable", "dive2")] == ["ok", "failed", "ok"]
    assert "sonar.yaml" in got["unreadable"]["error"] and "\n" not in got["unreadable"]["error"]
    assert got["dive0"]["kept"] == "True" and got["dive2"]["kept"] == "False"
    assert not (out / "unreadable" / "report.html").exists()
    assert_same_dives(local_campaign, out, ["dive0", "dive2"])
    index = (out / "index.html").read_text()
    assert 'href="dive2/report.html"' in index and 'href="unreadable/report.html"' not in index


def test_local_cluster_workers_keep_glibc_malloc_defaults():
    """``--cluster local:N``: Dask's nanny would start each worker with
    ``MALLOC_TRIM_THRESHOLD_=65536`` (sonar windows twice as slow); ours have it unset, their
    profiler off, OpenCV at one thread, and a campaign runs two dives per worker thread."""
    import os

    from uwfuse.cluster import DIVES_PER_THREAD, open_backend

    def worker_state():
        import cv2
        import dask

        env = os.environ.get
        profile = dask.config.get("distributed.worker.profile.enabled")
        return (env("MALLOC_TRIM_THRESHOLD_"), env("OMP_NUM_THREADS"), profile, cv2.getNumThreads())

    with open_backend(cluster="local:2", worker_memory="1GiB") as be:
        states = be.client.run(worker_state)
        assert be.slots == DIVES_PER_THREAD * 2 == 4
    assert sorted(states.values()) == [(None, "1", False, 1)] * 2
    with distributed.LocalCluster(n_workers=1, processes=True, dashboard_address=":0") as lc:
        with distributed.Client(lc) as c:  # Dask's own default, which the test would miss
            assert list(c.run(lambda: os.environ.get("MALLOC_TRIM_THRESHOLD_")).values()) == [
                "65536"
            ]
