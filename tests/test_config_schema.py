"""Every config number is validated where the TOML is parsed: finite and in its documented
range, else exit 1 with one line naming the key, the value and the valid range."""

from __future__ import annotations

import dataclasses
import tomllib
import typing
from pathlib import Path

import pytest
from click.testing import CliRunner

from uwfuse.cli.main import cli
from uwfuse.config import _stage_configs, load_config
from uwfuse.config_schema import Interval, check_tree, ranges

# (TOML text, the key the one-line error must name, the valid range it must state)
BAD = [
    ("[fuse.optimizer]\nrelative_error_tol = -1e-5", "fuse.optimizer.relative_error_tol", "[0, 1]"),
    ("[fuse.optimizer]\nabsolute_error_tol = -1.0", "fuse.optimizer.absolute_error_tol", "[0, "),
    ("[fuse.optimizer]\nmax_iterations = 9223372036854775807", "max_iterations", "100000]"),
    ("[fuse.optimizer]\nstack_mib = 9223372036854775807", "fuse.optimizer.stack_mib", "65536]"),
    ("[fuse.prior]\nrot_var = inf", "fuse.prior.rot_var", "finite"),
    ("[fuse.prior]\ntrans_var = nan", "fuse.prior.trans_var", "finite"),
    ("[fuse.prior]\nyaw_deg = inf", "fuse.prior.yaw_deg", "finite"),
    ("[fuse.noise]\nunobserved_var = inf", "fuse.noise.unobserved_var", "finite"),
    ("[fuse.noise]\nunobserved_var = 1e300", "fuse.noise.unobserved_var", "1e12]"),
    ("[fuse.noise]\nsonar_rot_var_min = 0.0", "fuse.noise.sonar_rot_var_min", "[1e-20, 1e6]"),
    ("[fuse]\nscale_guard = nan", "fuse.scale_guard", "finite"),
    ("[input]\ncamera_intrinsics = [nan, 500, 320, 240]", "input.camera_intrinsics[0]", "finite"),
    ("[input]\ncamera_intrinsics = [-500, 500, 320, 240]", "input.camera_intrinsics[0]", "(0, "),
    ("[input]\ncamera_intrinsics = [500, -500, 320, 240]", "input.camera_intrinsics[1]", "(0, "),
    ("[input]\ncamera_extrinsic = [0, 0, 0, 90, inf, 90]", "input.camera_extrinsic[4]", "finite"),
    ("[input]\nstamp_slack_s = nan", "input.stamp_slack_s", "finite"),
    ("[input]\nstamp_slack_s = inf", "input.stamp_slack_s", "finite"),
    ("[input]\nstamp_slack_s = -1.0", "input.stamp_slack_s", "[0, 86400]"),
    ("[input.fan]\nfov_deg = 0.0", "input.fan.fov_deg", "(0, 360]"),
    ("[input.fan]\nrange_max_m = -inf", "input.fan.range_max_m", "finite"),
    ("[input.fan]\nrange_min_m = 40.0", "input.fan.range_", "range_max_m"),
    ("[estimate.camera]\nreset_period_s = 1e-6", "estimate.camera.reset_period_s", "[0.5, "),
    ("[estimate.camera]\nreset_period_s = 0.0", "estimate.camera.reset_period_s", "[0.5, "),
    ("[estimate.camera]\npresmooth_sigma_px = 1e9", "presmooth_sigma_px", "100]"),
    ("[estimate.camera]\nflatfield_sigma_px = nan", "estimate.camera.flatfield_sigma_px", "fin"),
    ("[estimate.camera]\ndownscale = 0", "estimate.camera.downscale", "[1, 64]"),
    ("[estimate.camera]\ncold_start_direction = [nan, 0, 0]", "cold_start_direction[0]", "fin"),
    ("[estimate.camera]\nrefine_iterations = 9223372036854775807", "refine_iterations", "1000]"),
    ("[estimate.camera]\nransac_threshold_px = 0.0", "estimate.camera.ransac_threshold_px", "(0,"),
    ("[estimate.camera]\nmin_inliers = 4", "estimate.camera.min_inliers", "[5, 100000]"),
    ("[estimate.sonar]\nransac_threshold_px = inf", "estimate.sonar.ransac_threshold_px", "fin"),
    ("[estimate.sonar]\nspeckle_beam_fwhm_deg = nan", "estimate.sonar.speckle_beam_fwhm_deg", "f"),
    ("[estimate.sonar]\nsurface_distance_m = -1.0", "estimate.sonar.surface_distance_m", "[0, "),
    ("[estimate.sonar]\nmin_inliers = 2", "estimate.sonar.min_inliers", "[3, 100000]"),
    ("[estimate.sonar]\nmedian_kernel = 9223372036854775807", "sonar.median_kernel", "255]"),
    ("[sim.camera]\nfps = 0", "sim.camera.fps", "(0, 1000]"),
    ("[sim.camera]\nwidth = 200000", "sim.camera.width", "[16, 8192]"),
    ("[sim.camera]\nfx = nan", "sim.camera.fx", "finite"),
    ("[sim]\nduration_s = inf", "sim.duration_s", "finite"),
    ("[sim.sonar]\nn_beams = 9223372036854775807", "sim.sonar.n_beams", "[2, 4096]"),
    ("[sim.sonar]\nscene_speckle_cell_m = 0.01", "sim.sonar.scene_speckle_cell_m", "[0.08, "),
    ("[sim.vehicle]\nspeed_max_mps = nan", "sim.vehicle.speed_max_mps", "finite"),
]


@pytest.mark.parametrize(("text", "key", "valid"), BAD, ids=[b[1] for b in BAD])
def test_bad_number_is_one_line_naming_key_value_and_range(
    tmp_path: Path, text: str, key: str, valid: str
) -> None:
    f = tmp_path / "c.toml"
    f.write_text(text + "\n")
    r = CliRunner().invoke(cli, ["fuse", "--show-config", "--config", str(f)])
    assert r.exit_code == 1, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith("uwfuse: error: ") and key in lines[0] and valid in lines[0]
    value = _value_at(tomllib.loads(text), key)
    if value is not None:  # the bad value, as Python prints it
        assert f"= {value!r}" in lines[0]


def _value_at(data: dict, key: str):
    """The value of the dotted ``key`` (``a.b[2]``) in ``data``; None where ``key`` is not
    a full path (a fragment of the key) or names a pair of keys."""
    name, _, index = key.partition("[")
    node = data
    for part in name.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node[int(index.rstrip("]"))] if index else node


def test_simulate_checks_command_line_overrides(tmp_path: Path) -> None:
    r = CliRunner().invoke(
        cli, ["simulate", str(tmp_path / "o"), "--camera-size", "9000x100", "--show-config"]
    )
    assert r.exit_code == 1 and "sim.camera.width" in r.stderr and "[16, 8192]" in r.stderr


@pytest.mark.parametrize("data", [b"\xff\xfe\x00\x01bin\x80", b'[fuse]\nsensors = ["\xc3\x28"]\n'])
def test_binary_toml_is_a_config_error(tmp_path: Path, data: bytes) -> None:
    f = tmp_path / "c.toml"
    f.write_bytes(data)
    r = CliRunner().invoke(cli, ["fuse", "--show-config", "--config", str(f)])
    assert r.exit_code == 1 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "not UTF-8" in r.stderr


def test_a_directory_as_config_is_a_config_error(tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["fuse", "--show-config", "--config", str(tmp_path)])
    assert r.exit_code != 0 and "Traceback" not in r.stderr


def _numeric_fields(cls: type, prefix: str):
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            if f.name != "input" or prefix != "estimate":  # [input] is its own table
                yield from _numeric_fields(tp, f"{prefix}.{f.name}")
        elif {int, float} & _leaf_types(tp):
            yield cls, f.name, f"{prefix}.{f.name}"


def _leaf_types(tp) -> set:
    args = typing.get_args(tp)
    if typing.get_origin(tp) is typing.Literal:
        return set()
    if not args:
        return {tp}
    return set().union(*(_leaf_types(a) for a in args if a is not Ellipsis))


def test_every_number_has_a_range_and_the_defaults_are_in_it() -> None:
    missing = [
        key
        for name, cls in _stage_configs().items()
        for owner, field, key in _numeric_fields(cls, name)
        if field not in ranges(owner)
    ]
    assert missing == []
    for name, cfg in load_config(None).items():
        check_tree(cfg, name)  # raises on a default out of its own range


def test_interval_bounds_open_and_closed() -> None:
    i = Interval.parse("(0, 1]")
    assert 0.0 not in i and 1e-300 in i and 1.0 in i and 1.0000001 not in i
    j = Interval.parse("[-inf, 0)")
    assert -1e308 in j and 0.0 not in j and -0.0 not in j
    with pytest.raises(ValueError):
        Interval.parse("0..1")


def test_docs_config_md_is_the_generated_reference() -> None:
    """docs/config.md lists every key; regenerate it with
    ``python -m uwfuse.config_doc > docs/config.md``."""
    from uwfuse.config_doc import markdown

    assert (Path(__file__).parents[1] / "docs" / "config.md").read_text() == markdown()


def test_config_command_prints_every_key_commented_and_reads_back(tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["config"])
    assert r.exit_code == 0, r.output
    data = tomllib.loads(r.stdout)
    assert set(data) == {"input", "estimate", "fuse", "sim"}
    assert "# Inliers at or above which an estimate is" in r.stdout
    assert "reset_period_s = 10.0  # s; valid [0.5, 1e6]" in r.stdout
    f = tmp_path / "c.toml"
    f.write_text(r.stdout)
    assert load_config(f) == load_config(None)  # the printout is the effective config
    # only real keys: every printed key is one the loader accepts (it rejects unknown ones)
    mine = tmp_path / "m.toml"
    mine.write_text("[estimate.camera]\nreset_period_s = 2.5\n")
    r2 = CliRunner().invoke(cli, ["config", "estimate", "--config", str(mine)])
    assert "reset_period_s = 2.5" in r2.stdout and "[fuse]" not in r2.stdout


@pytest.mark.parametrize(
    ("text", "key", "where"),
    [
        ("[estimate.camera]\nmethod = 'ransac'", "estimate.camera.method", "USAC_ACCURATE"),
        ("[estimate.camera.flow]\nwindow_px = 31", "estimate.camera.flow", "camera.FLOW"),
        ("[sim.camera]\nraycast_step = 2", "sim.camera.raycast_step", "RAYCAST_STEP"),
    ],
)
def test_a_key_that_is_no_longer_a_setting_says_what_holds_it(
    tmp_path: Path, text: str, key: str, where: str
) -> None:
    f = tmp_path / "c.toml"
    f.write_text(text + "\n")
    r = CliRunner().invoke(cli, ["config", "--config", str(f)])
    assert r.exit_code == 1 and f"'{key}' is no longer a setting" in r.stderr and where in r.stderr


def test_removed_keys_are_not_keys() -> None:
    from uwfuse.config import REMOVED
    from uwfuse.config_doc import keys

    real = {
        f"{k.table}.{k.name}" for name, cfg in load_config(None).items() for k in keys(cfg, name)
    }
    tables = {k.rsplit(".", 1)[0] for k in real}
    assert not set(REMOVED) & (real | tables)
