"""The ``[input]`` table: loading, the keys that moved from ``[estimate]``, and its use by the
readers where the input lacks a sensor description."""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np
import pytest

from uwfuse.config import load_config
from uwfuse.errors import ConfigError, InputError
from uwfuse.io.config import InputConfig
from uwfuse.io.sources import open_source


def _toml(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "cfg.toml"
    p.write_text(text)
    return p


def test_input_table_reaches_the_estimate_config(tmp_path: Path) -> None:
    p = _toml(tmp_path, "[input]\nstamp_slack_s = 2.5\n[input.fan]\nfov_deg = 130.0\n")
    cfgs = load_config(p)
    assert cfgs["input"].stamp_slack_s == 2.5 and cfgs["input"].fan.fov_deg == 130.0
    assert cfgs["estimate"].input is cfgs["input"]
    assert load_config(None)["input"] == InputConfig()


def test_old_estimate_keys_are_read_as_renamed(tmp_path: Path, caplog) -> None:
    p = _toml(
        tmp_path,
        "[estimate]\ncamera_intrinsics = [57.2, 57.2, 47.5, 35.5]\n"
        "sonar_extrinsic = [0.1, 0, 0.2, 0, 30, 0]\n[estimate.fan]\nrange_max_m = 12.0\n"
        "[estimate.camera]\nmin_inliers = 20\n",
    )
    with caplog.at_level(logging.WARNING, logger="uwfuse"):
        cfgs = load_config(p)
    inp = cfgs["input"]
    assert inp.camera_intrinsics == (57.2, 57.2, 47.5, 35.5)
    assert inp.sonar_extrinsic == (0.1, 0.0, 0.2, 0.0, 30.0, 0.0)
    assert inp.fan.range_max_m == 12.0 and inp.fan.fov_deg == 45.0
    assert cfgs["estimate"].camera.min_inliers == 20  # the keys that stay, stay
    renamed = sorted(r.getMessage() for r in caplog.records if "renamed" in r.getMessage())
    assert len(renamed) == 3
    assert "'estimate.camera_intrinsics' is renamed 'input.camera_intrinsics'" in renamed[0]
    assert "'estimate.fan' is renamed 'input.fan'" in renamed[1]


def test_a_key_in_both_places_or_nested_input_is_an_error(tmp_path: Path) -> None:
    p = _toml(tmp_path, "[estimate]\nstamp_slack_s = 1.0\n[input]\nstamp_slack_s = 2.0\n")
    with pytest.raises(ConfigError, match="'estimate.stamp_slack_s' is renamed"):
        load_config(p)
    p = _toml(tmp_path, "[estimate.input]\nstamp_slack_s = 1.0\n")
    with pytest.raises(ConfigError, match="estimate.input"):
        load_config(p)
    p = _toml(tmp_path, "[input]\ncamera_intrinsics = [1, 2, 3]\n")
    with pytest.raises(ConfigError, match="input.camera_intrinsics"):
        load_config(p)


def _mission_without_camera_yaml(root: Path, w: int = 64, h: int = 48) -> Path:
    cam = root / "camera"
    cam.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(3):
        cv2.imwrite(str(cam / f"{i}.png"), rng.integers(0, 255, (h, w), dtype=np.uint8))
    (cam / "times.csv").write_text("file,t\n0.png,0.0\n1.png,0.1\n2.png,0.2\n")
    return root


def test_explicit_intrinsics_equal_to_the_old_default_are_used(tmp_path: Path) -> None:
    root = _mission_without_camera_yaml(tmp_path / "m")
    with pytest.raises(InputError, match="camera_intrinsics"):
        open_source(root, InputConfig()).camera_info()
    cfg = InputConfig(
        camera_intrinsics=(500.0, 500.0, -1.0, -1.0),
        accept_intrinsics=True,
        camera_extrinsic=(0, 0, 0, 90, 0, 90),
    )
    info = open_source(root, cfg)  # a 7° field of view: accepted on request
    K = info.camera_info().K
    np.testing.assert_array_equal(K, [[500.0, 0.0, 31.5], [0.0, 500.0, 23.5], [0.0, 0.0, 1.0]])


def test_first_camera_shape_needs_no_camera_info(tmp_path: Path) -> None:
    src = open_source(_mission_without_camera_yaml(tmp_path / "m", 40, 30), InputConfig())
    assert src.first_camera_shape == (30, 40)  # no intrinsics: camera_info() would raise
    with pytest.raises(InputError):
        src.camera_info()
    assert src.camera_topic is None and src.sonar_topic is None
