"""Faults of a whole run (issue 24): bounded work on outlier stamps, a dead pool worker, the
output folder as one transaction (lock, swap, symlinks) and one line for every error."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from tests.test_faults_mcap import tiny_mission

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def dive(tmp_path_factory) -> Path:
    """A 4 s tiny dive in MCAP and folder form."""
    return tiny_mission(tmp_path_factory.mktemp("faults_run") / "dive", duration_s=4.0, seed=7)


def uwfuse(*args: str, timeout: float = 60, **kw) -> subprocess.CompletedProcess:
    """``python -m uwfuse ARGS`` in a subprocess, its output captured; fails past ``timeout``."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), **kw.pop("env", {}))
    return subprocess.run(
        [sys.executable, "-m", "uwfuse", *args], cwd=ROOT, env=env, capture_output=True,
        text=True, timeout=timeout, **kw,
    )  # fmt: skip


def start(*args: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(
        [sys.executable, "-m", "uwfuse", *args], cwd=ROOT, env=env, text=True,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip


def one_line_error(stderr: str) -> str:
    """The one ``uwfuse: …`` line of a failed command (no traceback)."""
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    assert lines[0].startswith("uwfuse: error: ") or lines[0] == "uwfuse: interrupted", stderr
    return lines[0]


def tree_hashes(folder: Path) -> dict[str, str]:
    """SHA-256 of every file under ``folder`` (relative path → hash; symlinks as their target)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        if p.is_symlink():
            out[rel] = "-> " + os.readlink(p)
        elif p.is_file():
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def folder_copy(dive: Path, dst: Path) -> Path:
    """The folder form of ``dive`` (no MCAP) at ``dst``."""
    import shutil

    dst.mkdir()
    for name in ("camera", "sonar"):
        shutil.copytree(dive / name, dst / name)
    for name in ("camera.yaml", "sonar.yaml", "ground_truth.csv"):
        shutil.copy(dive / name, dst / name)
    return dst


# -- bounded work ---------------------------------------------------------------------------


@pytest.mark.parametrize("stamp", ["3844400000.000000000", "-5.000000000"], ids=["68y", "neg"])
def test_one_outlier_stamp_plans_few_tasks(dive, tmp_path, stamp):
    """One camera time 68 years ahead (or negative) in times.csv: the planner cuts windows only
    where frames are, so the run has a handful of tasks (not one per 10 s of 68 years) and
    ends in seconds with the odd frame's pair counted."""
    src = folder_copy(dive, tmp_path / "in")
    times = src / "camera" / "times.csv"
    lines = times.read_text().splitlines()
    name, _ = lines[60].split(",")
    lines[60] = f"{name},{stamp}"
    times.write_text("\n".join(lines) + "\n")
    t = time.monotonic()
    r = uwfuse("estimate", str(src), "-o", str(tmp_path / "est"), "-q")
    assert time.monotonic() - t < 60
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "est" / "manifest.json").read_text())
    n_frames = m["counts"]["frames"]
    assert 2 <= m["counts"]["tasks"] <= 4, m["counts"]  # 1 camera + 1 sonar (+ the outlier's)
    assert n_frames >= 140  # 120 camera frames (some may be counted lost) + 21 sonar pings
    assert m["warnings"], "the outlier's loss is counted"
    # the whole run: exit 0 (the reader drops the stamp) or one line (no ROS stamp holds it)
    t = time.monotonic()
    r = uwfuse("run", str(src), "-o", str(tmp_path / "run"), "-qq")
    assert time.monotonic() - t < 60
    assert r.returncode == 0 or "ROS stamp" in one_line_error(r.stderr), r.stderr


def test_window_edges_are_bounded_by_the_frames():
    from uwfuse.estimate.tasks import window_edges

    p = 10**10  # 10 s windows
    t = __import__("numpy").arange(0, 100 * 10**9, 10**8)  # 100 s at 10 Hz
    assert window_edges(t, p) == [k * p for k in range(1, 10)]  # the period multiples
    outlier = __import__("numpy").append(t[:89], 68 * 365 * 86400 * 10**9)
    assert window_edges(outlier, p) == [68 * 365 * 86400 * 10**9 // p * p]
    sparse = __import__("numpy").arange(1000) * 3 * p  # a frame per 30 s: a window each
    assert len(window_edges(sparse, p)) + 1 == 500  # capped at half the frames


# -- a dead worker ----------------------------------------------------------------------------


def _kill_a_worker(proc: subprocess.Popen) -> bool:
    """SIGKILL the first pool worker (a spawn child) of ``proc`` as soon as one exists."""
    parent = psutil.Process(proc.pid)
    deadline = time.monotonic() + 50
    while proc.poll() is None and time.monotonic() < deadline:
        for c in parent.children(recursive=True):
            try:
                if any("spawn_main" in a for a in c.cmdline()):
                    c.send_signal(signal.SIGKILL)
                    return True
            except psutil.Error:
                continue
        time.sleep(0.01)
    return False


def test_killed_worker_is_an_error_and_resume_completes(dive, tmp_path):
    cfg = tmp_path / "cfg.toml"
    cfg.write_text("[estimate.camera]\nreset_period_s = 0.5\n")
    ref = tmp_path / "ref"
    r = uwfuse("estimate", str(dive / "mission.mcap"), "-o", str(ref), "--config", str(cfg), "-q")
    assert r.returncode == 0, r.stderr
    out = tmp_path / "est"
    args = ["estimate", str(dive / "mission.mcap"), "-o", str(out), "--config", str(cfg), "-q"]
    t = time.monotonic()
    proc = start(*args, "--workers", "2")
    assert _kill_a_worker(proc)
    _, err = proc.communicate(timeout=60)
    assert time.monotonic() - t < 60
    assert proc.returncode == 1, err
    line = one_line_error(err)
    assert "SIGKILL" in line and "--resume" in line, line
    assert not (out / "manifest.json").exists()
    r = uwfuse(*args, "--workers", "2", "--resume")
    assert r.returncode == 0, r.stderr
    for f in ("sonar_estimates.csv", "camera_estimates.csv"):
        assert (out / f).read_bytes() == (ref / f).read_bytes(), f


# -- one line for every error ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "hint"),
    [
        (["estimate", "IN", "-o", "OUT", "--max-gap", "inf"], "--max-gap"),
        (["estimate", "IN", "-o", "OUT", "--start", "nan"], "--start"),
        (["estimate", "IN", "-o", "OUT", "--end", "inf"], "--end"),
        (["estimate", "IN", "-o", "OUT", "--workers", "100000000"], "--workers"),
        (["simulate", "OUT", "--camera-size", "200000x200000"], "--camera-size"),
        (["simulate", "OUT", "--duration", "nan"], "--duration"),
        (["run", "IN", "-o", "OUT", "--workers", str(2**63)], "--workers"),
    ],
    ids=["max-gap-inf", "start-nan", "end-inf", "workers-huge", "camera-size", "duration-nan",
         "run-workers-huge"],
)  # fmt: skip
def test_cli_numbers_are_validated_where_parsed(dive, tmp_path, args, hint):
    from click.testing import CliRunner

    from uwfuse.cli.main import cli

    args = [str(dive / "mission.mcap") if a == "IN" else a for a in args]
    args = [str(tmp_path / "out") if a == "OUT" else a for a in args]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 2, r.output
    assert hint in r.output
    assert not (tmp_path / "out").exists()


def test_negative_lm_tolerance_is_refused_before_gtsam(tmp_path):
    import dataclasses

    from uwfuse.errors import ConfigError
    from uwfuse.fuse.config import FuseConfig
    from uwfuse.fuse.graph import check_optimizer

    opt = FuseConfig().optimizer
    check_optimizer(opt)  # the defaults pass
    for bad in ({"relative_error_tol": -1e-5}, {"absolute_error_tol": float("nan")},
                {"max_iterations": 2**63 - 1}, {"max_iterations": 0}):  # fmt: skip
        with pytest.raises(ConfigError, match=next(iter(bad))):
            check_optimizer(dataclasses.replace(opt, **bad))


def test_output_under_a_regular_file_is_one_line(dive, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = uwfuse("estimate", str(dive / "mission.mcap"), "-o", str(blocker / "out"), "-q")
    assert r.returncode == 1
    line = one_line_error(r.stderr)
    assert str(blocker) in line and "Not a directory" in line, line


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_output_folder_is_one_line(dive, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        r = uwfuse("run", str(dive / "mission.mcap"), "-o", str(ro / "run"), "-q")
    finally:
        ro.chmod(0o755)
    assert r.returncode == 1
    assert "Permission denied" in one_line_error(r.stderr)


def test_a_newline_in_a_path_does_not_split_the_error(tmp_path):
    bad = tmp_path / "no\nsuch\x1bdive.mcap"
    r = uwfuse("estimate", str(bad), "-o", str(tmp_path / "out"), "-q")
    assert r.returncode == 1
    line = one_line_error(r.stderr)
    assert "no\\nsuch\\x1bdive.mcap" in line, line


def test_escape_and_os_error_description():
    from uwfuse.errors import describe_os_error, escape

    assert escape("a\nb\tc\x00é") == "a\\nb\\tc\\x00é"
    e = OSError(28, "No space left on device", "/out/x\ny")
    assert describe_os_error(e) == "/out/x\\ny: No space left on device"


def test_too_long_output_name_is_one_line(dive, tmp_path):
    r = uwfuse("estimate", str(dive / "mission.mcap"), "-o", str(tmp_path / ("x" * 300)), "-q")
    assert r.returncode == 1
    assert "File name too long" in one_line_error(r.stderr)


# -- the output folder as one transaction ---------------------------------------------------


@pytest.fixture(scope="module")
def previous_run(dive, tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """A finished run of the MCAP form (its folder and file hashes), to be overwritten."""
    run = tmp_path_factory.mktemp("prev") / "run"
    r = uwfuse("run", str(dive / "mission.mcap"), "-o", str(run), "-q")
    assert r.returncode == 0, r.stderr
    return run, tree_hashes(run)


def _fresh_copy(previous_run, tmp_path) -> tuple[Path, dict[str, str]]:
    import shutil

    run, hashes = previous_run
    dst = tmp_path / "run"
    shutil.copytree(run, dst)
    assert tree_hashes(dst) == hashes
    return dst, hashes


def _siblings(run: Path) -> set[str]:
    """What ``run`` leaves beside itself: staging, set-aside folders, its lock file."""
    return {p.name for p in run.parent.iterdir() if p.name.startswith(f".{run.name}.")}


def test_failed_overwrite_leaves_the_previous_run(dive, previous_run, tmp_path):
    run, before = _fresh_copy(previous_run, tmp_path)
    cfg = tmp_path / "bad.toml"  # fails at the fusion, after the estimate
    cfg.write_text("[fuse.optimizer]\nrelative_error_tol = -1.0\n")
    src = folder_copy(dive, tmp_path / "in")
    r = uwfuse("run", str(src), "-o", str(run), "--overwrite", "--config", str(cfg), "-q")
    assert r.returncode == 1
    assert "relative_error_tol" in one_line_error(r.stderr)
    assert tree_hashes(run) == before
    # the fixed config resumes from the kept checkpoints and swaps the new run in whole
    cfg.write_text("")
    r = uwfuse("run", str(src), "-o", str(run), "--overwrite", "--resume", "--config", str(cfg))
    assert r.returncode == 0, r.stderr
    m = json.loads((run / "manifest.json").read_text())
    assert m["inputs"][0]["path"] == str(src.resolve())
    est = json.loads((run / "estimates" / "manifest.json").read_text())
    assert est["input"]["path"] == str(src.resolve())
    assert not _siblings(run), _siblings(run)  # the staging folder is gone
    assert not list(run.rglob("*.part")) and not (run / "estimates" / ".partial").exists()


def test_sigterm_during_overwrite_leaves_the_previous_run(dive, previous_run, tmp_path):
    run, before = _fresh_copy(previous_run, tmp_path)
    src = folder_copy(dive, tmp_path / "in")
    proc = start("run", str(src), "-o", str(run), "--overwrite", "-q")
    staging = run.parent / f".{run.name}.partial"
    deadline = time.monotonic() + 50
    while proc.poll() is None and time.monotonic() < deadline:
        if (staging / "trajectory.csv").exists() or (staging / "estimates" / ".partial").exists():
            proc.send_signal(signal.SIGTERM)
            break
        time.sleep(0.005)
    proc.communicate(timeout=60)
    assert proc.returncode != 0, "the run ended before the signal"
    assert tree_hashes(run) == before
    assert not list(run.rglob(".*.part"))


def test_two_concurrent_overwrites_one_is_locked(dive, previous_run, tmp_path):
    run, _ = _fresh_copy(previous_run, tmp_path)
    src = folder_copy(dive, tmp_path / "in")
    a = start("run", str(src), "-o", str(run), "--overwrite", "-q")
    time.sleep(0.5)
    b = start("run", str(dive / "mission.mcap"), "-o", str(run), "--overwrite", "-q")
    _, err_b = b.communicate(timeout=60)
    _, err_a = a.communicate(timeout=60)
    assert a.returncode == 0, err_a
    assert b.returncode == 1
    assert f"locked by pid {a.pid}" in one_line_error(err_b)
    m = json.loads((run / "manifest.json").read_text())  # the whole of run a
    est = json.loads((run / "estimates" / "manifest.json").read_text())
    assert m["inputs"][0]["path"] == est["input"]["path"] == str(src.resolve())


def test_symlinked_partial_is_never_followed(dive, tmp_path):
    outside = tmp_path / "precious"
    (outside / "sub").mkdir(parents=True)
    (outside / "sub" / "data.txt").write_text("keep me")
    before = tree_hashes(outside)
    est = tmp_path / "est"
    est.mkdir()
    (est / ".partial").symlink_to(outside, target_is_directory=True)
    r = uwfuse("estimate", str(dive / "mission.mcap"), "-o", str(est), "--resume", "-q")
    assert r.returncode == 0, r.stderr
    run = tmp_path / "run"
    (tmp_path / ".run.partial").symlink_to(outside, target_is_directory=True)
    r = uwfuse("run", str(dive / "mission.mcap"), "-o", str(run), "--resume", "-q")
    assert r.returncode == 0, r.stderr
    assert tree_hashes(outside) == before
    assert (run / "manifest.json").is_file() and not (tmp_path / ".run.partial").exists()


# -- an output folder inside the input folder -------------------------------------------------


def test_resume_with_the_output_inside_the_input_folder(dive, tmp_path):
    src = folder_copy(dive, tmp_path / "in")
    cfg = tmp_path / "cfg.toml"
    cfg.write_text("[estimate.camera]\nreset_period_s = 0.5\n")
    out = src / "est"
    args = ["estimate", str(src), "-o", str(out), "--config", str(cfg), "-q"]
    proc = start(*args)
    deadline = time.monotonic() + 50
    while proc.poll() is None and time.monotonic() < deadline:
        if len(list((out / ".partial").glob("*/*.json"))) >= 3:
            proc.send_signal(signal.SIGINT)
            break
        time.sleep(0.002)
    proc.communicate(timeout=60)
    assert proc.returncode == 130, "the run ended before the signal"
    r = uwfuse(*args, "--resume")
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "manifest.json").read_text())
    assert m["resumed_tasks"] >= 3  # the checkpoints inside the input are not input


def test_run_inside_the_input_folder_hashes_the_input_alone(dive, tmp_path):
    src = folder_copy(dive, tmp_path / "in")
    run = src / "run"
    hashes = []
    for extra in ([], ["--overwrite"]):
        r = uwfuse("run", str(src), "-o", str(run), "-q", *extra)
        assert r.returncode == 0, r.stderr
        hashes.append(json.loads((run / "manifest.json").read_text())["inputs"][0]["sha256"])
    assert hashes[0] == hashes[1]  # the first run's files are not part of the second's input


def test_sigterm_during_report_leaves_no_part_files(previous_run, tmp_path):
    run, before = _fresh_copy(previous_run, tmp_path)
    proc = start("report", str(run), "-q", "--overwrite")
    deadline, sent = time.monotonic() + 50, False
    while proc.poll() is None and time.monotonic() < deadline:
        if list((run / "figures").glob(".*.part")):
            proc.send_signal(signal.SIGTERM)
            sent = True
            break
        time.sleep(0.001)
    _, err = proc.communicate(timeout=60)
    assert not list(run.rglob(".*.part"))
    if sent:
        assert proc.returncode == 130, err
        assert one_line_error(err) == "uwfuse: interrupted"


def test_report_of_a_folder_a_run_holds_is_locked(previous_run, tmp_path):
    from uwfuse.io.atomic import output_lock

    run, _ = _fresh_copy(previous_run, tmp_path)
    with output_lock(run):  # as a `uwfuse run --overwrite` of the folder holds it
        r = uwfuse("report", str(run), "-q", "--overwrite")
    assert r.returncode == 1
    assert f"locked by pid {os.getpid()}" in one_line_error(r.stderr)


def test_full_disk_is_one_line_and_keeps_nothing_half_written(dive, tmp_path, monkeypatch):
    import errno

    from click.testing import CliRunner

    import uwfuse.io.atomic as atomic
    from uwfuse.cli.main import cli

    def full(src, dst):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))

    monkeypatch.setattr(atomic.os, "replace", full)
    out = tmp_path / "est"
    r = CliRunner().invoke(cli, ["estimate", str(dive / "mission.mcap"), "-o", str(out), "-q"])
    assert r.exit_code == 1
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"uwfuse: error: {out}/"), r.output
    assert lines[0].endswith(": No space left on device"), r.output
    assert not list(out.glob("*.csv")) and not list(out.glob(".*.part"))


def test_run_refuses_an_input_inside_its_folder(dive, tmp_path):
    src = folder_copy(dive, tmp_path / "in")
    before = tree_hashes(src)
    r = uwfuse("run", str(src), "-o", str(tmp_path), "--overwrite", "-q")
    assert r.returncode == 1
    assert "inside the run folder" in one_line_error(r.stderr)
    assert tree_hashes(src) == before
