"""The report's consistency paragraph: the noise table a run used and the pooled per-factor
check uwfuse ships for it (issue 22), and the χ²₃ band of the NEES figure."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from uwfuse.calibrate.shipped import CALIBRATED_320X240 as CAL
from uwfuse.calibrate.shipped import CALIBRATED_640X480, PAPER_TABLE_I, check_for
from uwfuse.config import stage_config, to_mapping
from uwfuse.fuse.config import NoiseConfig
from uwfuse.report import write_report
from uwfuse.report.consistency import consistency_section
from uwfuse.report.rundir import load_run

SAMPLE = Path(__file__).parents[1] / "sample_data"


def _with_noise(run: Path, noise: dict | None, table: str = "config") -> Path:
    m = json.loads((run / "manifest.json").read_text())
    m["config"] = {"fuse": {"noise": noise, "noise_table": table}} if noise is not None else {}
    (run / "manifest.json").write_text(json.dumps(m), encoding="utf-8")
    return run


@pytest.fixture
def run_dir(tmp_path):
    from tests.test_report import make_run_dir

    return make_run_dir(tmp_path)


def test_shipped_tables_are_recognised():
    """sample_data/calibrated_320x240.toml and _640x480.toml are the tables whose checks
    uwfuse quotes; the default [fuse.noise] and paper.toml carry Table I's variances
    (uncalibrated)."""
    cal = to_mapping(stage_config(SAMPLE / "calibrated_320x240.toml", "fuse").noise)
    assert check_for(cal) is CAL
    cal640 = to_mapping(stage_config(SAMPLE / "calibrated_640x480.toml", "fuse").noise)
    assert check_for(cal640) is CALIBRATED_640X480 and cal640 != cal
    assert set(CAL.after) == set(CAL.before) == set(CAL.pairs)
    assert check_for(to_mapping(NoiseConfig())) == "paper"
    paper = to_mapping(stage_config(SAMPLE / "paper.toml", "fuse").noise)
    assert check_for(paper) == "paper"
    other = to_mapping(dataclasses.replace(NoiseConfig(), sonar_rot_var_min=3e-6))
    assert check_for(other) is None and check_for(None) is None


def test_report_quotes_the_check_of_the_table_in_use(run_dir):
    """Default table: the per-factor check with its numbers; the paper's: uncalibrated; an
    unknown table: not shipped; never a per-dive verdict."""
    html = consistency_section(load_run(_with_noise(run_dir, dict(CAL.noise))))
    assert "calibrated on uwfuse&#x27;s own front ends" in html
    for f, share in CAL.after.items():
        assert f"<td>{100 * share:.1f}</td>" in html, f
        assert f"<td>{100 * CAL.before[f]:.1f}</td>" in html, f
    assert "one draw" in html and "honest" not in html and "chosen for" not in html
    html = consistency_section(load_run(_with_noise(run_dir, dict(CAL.noise), "auto")))
    assert "chosen for the estimates' 320×240 camera" in html
    html = consistency_section(load_run(_with_noise(run_dir, dict(PAPER_TABLE_I))))
    assert "uncalibrated" in html and "<table" not in html
    odd = to_mapping(dataclasses.replace(NoiseConfig(), sonar_trans_var_min=2e-3))
    html = consistency_section(load_run(_with_noise(run_dir, odd)))
    assert "not one uwfuse ships" in html and "<table" not in html
    html = consistency_section(load_run(_with_noise(run_dir, None)))
    assert "No [fuse.noise] table" in html
    # in the page, after the NEES figure
    text = write_report(_with_noise(run_dir, dict(CAL.noise))).read_text()
    assert text.index('id="fig-errors"') < text.index("Consistency of the noise model")
    assert "honest" not in text


def test_nees_panel_shades_the_chi2_95_band(run_dir):
    """The NEES panel carries χ²₃'s central 95 % (0.216–9.35) as a shaded band."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.patches import Polygon, Rectangle

    from uwfuse.report.figures import fig_errors

    fig = fig_errors(load_run(run_dir))
    ax = fig.axes[1]
    spans = [p for p in ax.patches if isinstance(p, Polygon | Rectangle)]
    assert len(spans) == 1
    span = spans[0]
    if isinstance(span, Rectangle):  # y in data units (x in axes units)
        y = np.array([span.get_y(), span.get_y() + span.get_height()])
    else:
        y = np.asarray(span.get_xy())[:, 1]
    assert y.min() == pytest.approx(0.2158, rel=1e-3)
    assert y.max() == pytest.approx(9.348, rel=1e-3)
    labels = ax.get_legend_handles_labels()[1]
    assert "χ²₃ 95 %: 0.22–9.35" in labels and "χ²₃ mean 3" in labels
