"""Which ``[fuse.noise]`` table a fusion uses (issue 22): the table calibrated for uwfuse's own
front ends at the estimates' camera image size by default, the config's where it gives one."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from uwfuse.calibrate.shipped import CALIBRATED_320X240, CALIBRATED_640X480, check_for, table_for
from uwfuse.config import load_config, stage_config, to_mapping
from uwfuse.fuse.config import FuseConfig, NoiseConfig
from uwfuse.fuse.pipeline import config_for_estimates, with_front_end_noise

SAMPLE = Path(__file__).parents[1] / "sample_data"


def _estimates(tmp_path: Path, **manifest) -> Path:
    d = tmp_path / "estimates"
    d.mkdir()
    (d / "manifest.json").write_text(json.dumps(manifest), encoding="utf-8")
    return d


@pytest.mark.parametrize(
    ("size", "table"), [((320, 240), CALIBRATED_320X240), ((640, 480), CALIBRATED_640X480)]
)
def test_own_estimates_get_the_table_of_their_image_size(tmp_path, size, table):
    est = _estimates(tmp_path, tool="uwfuse estimate", camera_image_px=list(size))
    cfg = with_front_end_noise(FuseConfig(), est)
    assert check_for(to_mapping(cfg.noise)) is table
    assert cfg.noise.camera_rot_bias_deg_per_s == table.noise["camera_rot_bias_deg_per_s"]
    # the same numbers as the shipped file
    shipped = stage_config(SAMPLE / f"calibrated_{size[0]}x{size[1]}.toml", "fuse").noise
    assert to_mapping(cfg.noise) == to_mapping(shipped)


@pytest.mark.parametrize(
    "manifest",
    [
        {"tool": "uwfuse estimate", "camera_image_px": [800, 600]},  # no table at that size
        {"tool": "uwfuse estimate"},  # written before the size was recorded
        {"tool": "someone else", "camera_image_px": [320, 240]},  # another front end
    ],
)
def test_other_estimates_keep_the_config_values(tmp_path, manifest):
    cfg = with_front_end_noise(FuseConfig(), _estimates(tmp_path, **manifest))
    assert cfg.noise == NoiseConfig() and check_for(to_mapping(cfg.noise)) == "paper"


def test_a_config_table_is_the_table_used(tmp_path):
    """``noise_table = "config"``, or a config file with a ``[fuse.noise]`` table, keeps it."""
    est = _estimates(tmp_path, tool="uwfuse estimate", camera_image_px=[320, 240])
    assert with_front_end_noise(FuseConfig(noise_table="config"), est).noise == NoiseConfig()
    paper = load_config(SAMPLE / "paper.toml")["fuse"]
    assert paper.noise_table == "config"
    assert config_for_estimates(paper, est).noise == paper.noise
    (tmp_path / "lever.toml").write_text('[fuse]\ncamera_factor = "paper"\n')
    assert load_config(tmp_path / "lever.toml")["fuse"].noise_table == "auto"
    assert load_config(None)["fuse"].noise_table == "auto"


def test_table_for_matches_sizes_only():
    assert (
        table_for((320, 240)) is CALIBRATED_320X240 and table_for([640, 480]) is CALIBRATED_640X480
    )
    assert table_for((240, 320)) is None and table_for(None) is None and table_for("x") is None
