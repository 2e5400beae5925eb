"""`uwfuse report` through the click group."""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner

from tests.helpers.run_folder import make_run_dir, parse_report
from uwfuse.cli.main import cli


def test_report_command_regenerates_report_and_figures(tmp_path):
    run = make_run_dir(tmp_path)
    assert not (run / "report.html").exists()
    res = CliRunner().invoke(cli, ["report", str(run)])
    assert res.exit_code == 0, res.output
    p = parse_report(run / "report.html")
    assert not p.errors and len(p.imgs) == 6
    assert len(list((run / "figures").glob("*.png"))) == 6
    # -o elsewhere; an old figure of a now-missing piece is removed
    (run / "ground_truth.csv").unlink()
    (run / "metrics.json").unlink()
    out = tmp_path / "out" / "r.html"
    res = CliRunner().invoke(cli, ["report", str(run), "-o", str(out), "-q"])
    assert res.exit_code == 0, res.output
    assert "No ground truth for this run" in out.read_text(encoding="utf-8")
    assert not (run / "figures" / "errors.png").exists()


def test_report_command_not_a_run_folder(tmp_path):
    res = CliRunner().invoke(cli, ["report", str(tmp_path)])
    assert res.exit_code == 1
    lines = [x for x in res.output.splitlines() if x.strip()]
    assert len(lines) == 1 and "not a run folder" in lines[0] and "trajectory.csv" in lines[0]
    res = CliRunner().invoke(cli, ["report", str(Path(tmp_path) / "missing")])
    assert res.exit_code == 1 and "not a run folder" in res.output


def test_report_help_is_fast_and_documented():
    res = CliRunner().invoke(cli, ["report", "--help"])
    assert res.exit_code == 0 and "RUN_DIR/report.html" in res.output
