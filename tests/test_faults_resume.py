"""`estimate --resume`: interrupt a running estimate (SIGINT, SIGTERM) at seeded random points,
resume, and get byte-for-byte the CSVs of an uninterrupted run; and the same CSVs for any
--workers. An interrupted run leaves no final output, only its checkpoints in .partial/."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from tests.helpers.missions import tiny_mission
from uwfuse.cli.main import cli

ROOT = Path(__file__).resolve().parents[1]
CSVS = ("sonar_estimates.csv", "camera_estimates.csv")


@pytest.fixture(scope="module")
def dive(tmp_path_factory) -> tuple[Path, Path, dict[str, bytes]]:
    """A 4 s tiny dive, a config with 0.5 s task windows, and its uninterrupted CSVs."""
    d = tmp_path_factory.mktemp("faults_resume")
    root = tiny_mission(d / "dive", duration_s=4.0, seed=7)
    cfg = d / "cfg.toml"
    cfg.write_text("[estimate.camera]\nreset_period_s = 0.5\n")
    out = d / "reference"
    r = CliRunner().invoke(
        cli, ["estimate", str(root / "mission.mcap"), "-o", str(out), "--config", str(cfg)]
    )
    assert r.exit_code == 0, r.output
    man = json.loads((out / "manifest.json").read_text())
    assert man["counts"]["tasks"] >= 12  # 8 camera + sonar windows
    return root, cfg, {f: (out / f).read_bytes() for f in CSVS}


def _run(args: list[str]) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(
        [sys.executable, "-m", "uwfuse", "estimate", *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


def _interrupt_after(proc: subprocess.Popen, partial: Path, n_tasks: int, sig: int) -> int:
    """Send ``sig`` once ``n_tasks`` checkpoints exist (or the run ends); return the exit code
    (0 when the run ended first: a tiny dive's tasks take milliseconds)."""
    deadline = time.monotonic() + 60
    while proc.poll() is None and time.monotonic() < deadline:
        done = len(list(partial.glob("*/*.json"))) if partial.exists() else 0
        if done >= n_tasks:
            proc.send_signal(sig)
            break
        time.sleep(0.001)
    proc.communicate(timeout=60)
    return proc.returncode


@pytest.mark.parametrize(
    ("seed", "sig", "workers"),
    [(1, signal.SIGINT, 1), (2, signal.SIGTERM, 1), (3, signal.SIGINT, 2)],
    ids=["sigint-w1", "sigterm-w1", "sigint-w2"],
)
def test_interrupt_then_resume_is_byte_identical(dive, tmp_path: Path, seed, sig, workers):
    root, cfg, ref = dive
    rng = random.Random(seed)
    out = tmp_path / "est"
    base = [str(root / "mission.mcap"), "-o", str(out), "--config", str(cfg), "-q"]
    base += ["--workers", str(workers)]
    interrupted, n = 0, rng.randint(1, 10)
    for _ in range(8):  # interrupt twice, at seeded random task counts, then finish
        proc = _run(base + (["--resume"] if interrupted else []))
        rc = _interrupt_after(proc, out / ".partial", n, sig)
        if rc == 0 and interrupted:
            break
        if rc == 0:  # the tiny tasks all ran before the signal landed: again, from scratch
            shutil.rmtree(out, ignore_errors=True)
            n = max(1, n // 2)
            continue
        assert rc == 130, rc
        interrupted += 1
        assert not any((out / f).exists() for f in (*CSVS, "manifest.json"))
        assert not list(out.glob("*.part"))  # no temporary left behind
        assert list((out / ".partial").glob("*/*.json"))
        if interrupted == 2:
            break
        n = rng.randint(1, 10)
    assert interrupted >= 1
    r = CliRunner().invoke(cli, ["estimate", *base, "--resume"])
    assert r.exit_code == 0, r.output
    for f in CSVS:
        assert (out / f).read_bytes() == ref[f], f
    man = json.loads((out / "manifest.json").read_text())
    assert man["resumed_tasks"] >= 1
    assert not (out / ".partial").exists()


def test_resume_ignores_checkpoints_of_another_config(dive, tmp_path: Path) -> None:
    root, cfg, ref = dive
    out = tmp_path / "est"
    proc = _run([str(root / "mission.mcap"), "-o", str(out), "--config", str(cfg), "-q"])
    assert _interrupt_after(proc, out / ".partial", 3, signal.SIGINT) == 130
    other = tmp_path / "other.toml"
    other.write_text("[estimate.camera]\nreset_period_s = 0.5\nmin_inliers = 6\n")
    args = ["estimate", str(root / "mission.mcap"), "-o", str(out), "--config", str(other)]
    r = CliRunner().invoke(cli, [*args, "--resume"])
    assert r.exit_code == 0, r.output
    assert json.loads((out / "manifest.json").read_text())["resumed_tasks"] == 0


def test_workers_give_identical_outputs(dive, tmp_path: Path) -> None:
    root, cfg, ref = dive
    out = tmp_path / "w2"
    args = ["estimate", str(root / "mission.mcap"), "-o", str(out), "--config", str(cfg)]
    r = CliRunner().invoke(cli, [*args, "--workers", "2"])
    assert r.exit_code == 0, r.output
    for f in CSVS:
        assert (out / f).read_bytes() == ref[f], f
    # and the folder form of the same dive gives the same number of pairs
    out2 = tmp_path / "folder"
    r = CliRunner().invoke(
        cli, ["estimate", str(root), "-o", str(out2), "--config", str(cfg), "--workers", "2"]
    )
    assert r.exit_code == 0, r.output
    r1 = CliRunner().invoke(
        cli, ["estimate", str(root), "-o", str(tmp_path / "f1"), "--config", str(cfg)]
    )
    assert r1.exit_code == 0, r1.output
    for f in CSVS:
        assert (out2 / f).read_bytes() == (tmp_path / "f1" / f).read_bytes(), f


def test_interrupted_overwrite_keeps_earlier_outputs(dive, tmp_path: Path) -> None:
    """An interrupted `--overwrite` run leaves the earlier complete outputs as they were."""
    root, cfg, ref = dive
    out = tmp_path / "est"
    out.mkdir()
    for f in CSVS:
        (out / f).write_bytes(b"earlier " + f.encode())
    (out / "manifest.json").write_text("{}\n")
    args = [str(root / "mission.mcap"), "-o", str(out), "--config", str(cfg), "-q"]
    proc = _run([*args, "--overwrite"])
    assert _interrupt_after(proc, out / ".partial", 2, signal.SIGINT) == 130
    for f in CSVS:
        assert (out / f).read_bytes() == b"earlier " + f.encode()
    # --resume alone refuses to replace a finished run's outputs
    r = CliRunner().invoke(cli, ["estimate", *args, "--resume"])
    assert r.exit_code == 1 and "output exists" in r.output
    r = CliRunner().invoke(cli, ["estimate", *args, "--resume", "--overwrite"])
    assert r.exit_code == 0, r.output
    for f in CSVS:
        assert (out / f).read_bytes() == ref[f], f


def test_resume_replaces_outputs_of_the_interrupted_run(dive, tmp_path: Path) -> None:
    """CSVs without a manifest (a run stopped while renaming its outputs) are the interrupted
    run's own: `--resume` replaces them without `--overwrite`."""
    root, cfg, ref = dive
    out = tmp_path / "est"
    args = [str(root / "mission.mcap"), "-o", str(out), "--config", str(cfg), "-q"]
    proc = _run(args)
    assert _interrupt_after(proc, out / ".partial", 2, signal.SIGINT) == 130
    (out / CSVS[0]).write_bytes(b"half-finished rename")
    r = CliRunner().invoke(cli, ["estimate", *args, "--resume"])
    assert r.exit_code == 0, r.output
    assert (out / CSVS[0]).read_bytes() == ref[CSVS[0]]


def test_resume_with_the_camera_aid_is_byte_identical(dive, tmp_path: Path) -> None:
    """The camera's aid reads the sonar tasks' tracks back from their checkpoint files: an
    interrupted aided run, resumed, writes the CSVs (aided and sonar-only) of an uninterrupted
    one, and a checkpoint whose tracks file is gone is rerun, not trusted."""
    root, _, _ = dive
    cfg = tmp_path / "aid.toml"
    cfg.write_text("[estimate.camera]\nreset_period_s = 0.5\n[estimate.sonar]\ncamera_aid = true\n")
    files = (*CSVS, "sonar_only_estimates.csv")
    ref_dir = tmp_path / "ref"
    args = [str(root / "mission.mcap"), "--config", str(cfg), "-q"]
    r = CliRunner().invoke(cli, ["estimate", *args, "-o", str(ref_dir)])
    assert r.exit_code == 0, r.output
    ref = {f: (ref_dir / f).read_bytes() for f in files}
    assert (
        json.loads((ref_dir / "manifest.json").read_text())["counts"]["sonar"]["camera_aided_pairs"]
        > 0
    )
    out = tmp_path / "est"
    # camera tasks run first (8 of 0.5 s): stop once a sonar task is saved too (the tiny
    # tasks may all finish before the signal lands)
    for n in (10, 9, 10, 9):
        shutil.rmtree(out, ignore_errors=True)
        if _interrupt_after(_run([*args, "-o", str(out)]), out / ".partial", n, signal.SIGINT):
            break
    else:
        pytest.skip("every run finished before the interrupt")
    tracks = sorted((out / ".partial").glob("*/sonar-*.tracks.npz"))
    if tracks:  # one tracks file lost: its task must be rerun
        tracks[0].unlink()
    print(f"interrupted after {n} tasks; {len(tracks)} tracks files, one removed")
    assert tracks
    r = CliRunner().invoke(cli, ["estimate", *args, "-o", str(out), "--resume"])
    assert r.exit_code == 0, r.output
    for f in files:
        assert (out / f).read_bytes() == ref[f], f
    assert json.loads((out / "manifest.json").read_text())["resumed_tasks"] >= 1


def test_camera_aided_counts_do_not_depend_on_workers(dive, tmp_path: Path) -> None:
    """The manifest's counts, the camera-aided sonar pairs among them, are the same for
    --workers 1 and 2: only the pairs the aid refitted count. A 0.8 s hole in the camera
    (longer than --max-gap: a failed camera pair) leaves the sonar pairs over it unaided."""
    root, _, _ = dive
    dive_dir = tmp_path / "holed"
    shutil.copytree(root, dive_dir, ignore=shutil.ignore_patterns("*.mcap"))
    times = dive_dir / "camera" / "times.csv"
    rows = times.read_text().splitlines()
    t0 = float(rows[1].split(",")[1])
    keep = [r for r in rows[1:] if not 1.5 < float(r.split(",")[1]) - t0 < 2.3]
    assert len(rows) - 1 - len(keep) >= 20
    times.write_text("\n".join([rows[0], *keep]) + "\n")
    cfg = tmp_path / "aid.toml"
    cfg.write_text("[estimate.camera]\nreset_period_s = 0.5\n[estimate.sonar]\ncamera_aid = true\n")
    counts = {}
    for w in (1, 2):
        out = tmp_path / f"w{w}"
        args = [str(dive_dir), "--config", str(cfg), "-q", "-o", str(out), "--max-gap", "0.5"]
        r = CliRunner().invoke(cli, ["estimate", *args, "--workers", str(w)])
        assert r.exit_code == 0, r.output
        counts[w] = json.loads((out / "manifest.json").read_text())["counts"]
    print(counts[1]["sonar"], counts[2]["sonar"])
    assert counts[1] == counts[2]
    # the count is that of the rows the aid changed (aided table against the sonar's own),
    # and the sonar pairs over the hole (pings every ~0.19 s) are among those left alone
    aided = (tmp_path / "w2" / "sonar_estimates.csv").read_text().splitlines()
    own = (tmp_path / "w2" / "sonar_only_estimates.csv").read_text().splitlines()
    changed = sum(a != b for a, b in zip(aided[1:], own[1:], strict=True))
    sonar = counts[1]["sonar"]
    assert sonar["failed_pairs"] == 0 and sonar["pairs"] == len(own) - 1
    assert sonar["camera_aided_pairs"] == changed <= sonar["pairs"] - 4
