"""CLI wording and consistency (issue 23): one ``--workers`` rule, summaries that say what
their numbers are, usage lines that match the arguments, ``report`` under the overwrite rule,
``inspect`` marking the ground truth ``run`` uses."""

from __future__ import annotations

import json
import logging
import re
from pathlib import Path

import pytest
from click.testing import CliRunner

from uwfuse.cli.main import cli

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "nominal_20s" / "mission.mcap"


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


@pytest.mark.parametrize("name", ["simulate", "estimate", "run"])
def test_workers_default_is_one_process_everywhere(name):
    (opt,) = [p for p in cli.commands[name].params if p.name == "workers"]
    assert opt.default == 1
    assert "[default: 1;" in " ".join(invoke(name, "--help").output.split())


def test_simulate_without_workers_renders_in_this_process(monkeypatch, tmp_path):
    import uwfuse.sim.mission

    seen = {}

    def fake(cfg, out, **kw):
        seen.update(kw)

    monkeypatch.setattr(uwfuse.sim.mission, "simulate", fake)
    assert invoke("simulate", tmp_path / "m", "--duration", "1").exit_code == 0
    assert seen["workers"] == 1


def test_estimate_summary_says_how_much_dive_in_how_long(caplog):
    from uwfuse.estimate.results import log_summary

    pairs = {"pairs": 10, "failed_pairs": 0, "median_inliers": 300.0}
    summary = {
        "counts": {"camera": pairs, "sonar": pairs},
        "mission_duration_s": 20.0,
        "wall_time_s": 29.9,
        "realtime_factor": 20.0 / 29.9,
    }
    with caplog.at_level(logging.INFO, logger="uwfuse"):
        log_summary(summary, {}, Path("est"))
    msg = caplog.records[-1].getMessage()
    assert "processed 20.0 s of dive in 29.9 s" in msg
    assert "real time" not in msg and "×" not in msg


def test_simulate_summary_names_sonar_axes_and_wall_time(tmp_path):
    """The sonar's size reads as beams × range bins (n_beams, n_ranges), and the per-stage
    seconds are said to be summed over the workers, beside the wall time; then ``inspect``
    marks the folder's ground truth as used (``run`` reads it)."""
    cfg = tmp_path / "c.toml"
    cfg.write_text("[sim.sonar]\nn_beams = 8\nn_ranges = 16\n")
    out = tmp_path / "m"
    r = invoke("simulate", out, "--duration", "0.5", "--camera-size", "32x24",
               "--format", "folder", "--config", cfg)  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "(8 beams × 16 range bins)" in r.stderr
    assert re.search(r"in \d+\.\d s \(wall\) with 1 worker\(s\); rendering time summed over "
                     r"the workers: camera", r.stderr), r.stderr  # fmt: skip
    doc = json.loads(invoke("inspect", out, "--json").output)
    (gt,) = [s for s in doc["streams"] if s["kind"] == "ground_truth"]
    assert gt["stream"] == "ground_truth.csv" and gt["used"] is True
    assert doc["ground_truth"] == "ground_truth.csv"


def test_inspect_marks_the_mcap_ground_truth_run_uses():
    r = invoke("inspect", SAMPLE)
    (line,) = [x for x in r.output.splitlines() if x.startswith("/ground_truth/pose ")]
    assert line.rstrip().endswith("yes")
    assert "run would use ground truth: /ground_truth/pose" in r.output
    doc = json.loads(invoke("inspect", SAMPLE, "--json").output)
    assert doc["ground_truth"] == "/ground_truth/pose"


def test_docs_give_sonar_sizes_as_beams_and_range_bins():
    """Not "512×256 sonar", which reads either way round against n_beams, n_ranges."""
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        text = doc.read_text(encoding="utf-8")
        assert not re.search(r"\d+\s*[×x]\s*\d+ sonar", text), doc.name


def test_fuse_usage_shows_its_argument_required():
    r = invoke("fuse", "--help")
    (usage,) = [x for x in r.output.splitlines() if x.startswith("Usage:")]
    assert usage.endswith("fuse [OPTIONS] ESTIMATES_DIR")
    r = CliRunner().invoke(cli, ["fuse"])
    assert r.exit_code == 2 and "ESTIMATES_DIR" in r.output
    assert invoke("fuse", "--show-config").exit_code == 0  # needs no folder


def test_report_overwrites_only_with_overwrite(tmp_path):
    from tests.helpers.run_folder import make_run_dir

    run = make_run_dir(tmp_path)
    assert invoke("report", run, "-q").exit_code == 0
    before = (run / "report.html").stat().st_mtime_ns
    r = CliRunner().invoke(cli, ["report", str(run), "-q"])
    assert r.exit_code == 1 and "output exists" in r.output and "--overwrite" in r.output
    assert (run / "report.html").stat().st_mtime_ns == before
    assert invoke("report", run, "-q", "--overwrite").exit_code == 0
    other = tmp_path / "r.html"
    other.write_text("mine")
    r = CliRunner().invoke(cli, ["report", str(run), "-o", str(other), "-q"])
    assert r.exit_code == 1 and other.read_text() == "mine"
