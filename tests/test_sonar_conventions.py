"""ProjectedSonarImage beam conventions, tilt, sound speed and per-sensor clock offsets.

The messages are built here from the message definition (marine_acoustic_msgs 2.x, written
with mcap_ros2's writer; data bytes laid out by hand, range-major: byte (r · beam_count + b)
is range bin r of beam b), in the current convention (X forward, +Y starboard, Z down) and in
the older Z-forward one as sonar_image_proc reads it (bearing = atan2(−y, z), +Y to port).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from tests.helpers.mcap_messages import McapFixture, header, sonar_msg
from uwfuse.geometry import make_T, matrix_to_rpy, rot_y
from uwfuse.io.config import InputConfig
from uwfuse.io.sonar_beams import beam_bearings, beam_convention, tilted_mount
from uwfuse.io.sources import open_source

SONAR = "marine_acoustic_msgs/msg/ProjectedSonarImage"
N_R, N_B = 20, 9
RANGES = np.linspace(1.0, 10.5, N_R)
#: listed port → starboard (bearing increasing)
BEARINGS = np.radians(np.linspace(-30.0, 30.0, N_B))
#: the one bright sample: range bin 14 of the beam at +22.5° (starboard)
HOT_R, HOT_B = 14, 7


def _ping_msg(t_ns: int, dirs: list[tuple[float, float, float]], beam_of_column: list[int]):
    """A ping whose data has one bright sample, HOT_R of the beam at bearing BEARINGS[HOT_B];
    column j of the message is the beam ``beam_of_column[j]``; bytes written range-major."""
    data = bytearray(N_R * N_B)
    for r in range(N_R):
        for j, b in enumerate(beam_of_column):
            data[r * N_B + j] = 255 if (r, b) == (HOT_R, HOT_B) else 10 + r
    return {
        "header": header(t_ns, "sonar"),
        "ping_info": {
            "frequency": 9e5,
            "sound_speed": 1500.0,
            "tx_beamwidths": [0.35] * N_B,
            "rx_beamwidths": [0.01] * N_B,
        },
        "beam_directions": [dict(zip("xyz", d, strict=True)) for d in dirs],
        "ranges": [float(r) for r in RANGES],
        "image": {"is_bigendian": False, "dtype": 0, "beam_count": N_B, "data": bytes(data)},
    }


def _current(b: float) -> tuple[float, float, float]:
    return (math.cos(b), math.sin(b), 0.0)  # X forward, +Y starboard, Z down


def _older(b: float) -> tuple[float, float, float]:
    return (0.0, -math.sin(b), math.cos(b))  # Z forward, +Y port (sonar_image_proc)


@pytest.mark.parametrize("convention", ["x_forward", "z_forward"])
@pytest.mark.parametrize("order", ["port_first", "starboard_first"])
def test_beam_order_handedness_and_range_major_layout(
    tmp_path: Path, convention: str, order: str
) -> None:
    cols = list(range(N_B)) if order == "port_first" else list(range(N_B))[::-1]
    make = _current if convention == "x_forward" else _older
    p = tmp_path / "s.mcap"
    f = McapFixture(p)
    f.write("/sonar", SONAR, _ping_msg(10**9, [make(BEARINGS[b]) for b in cols], cols), 10**9)
    f.close()
    src = open_source(p, InputConfig(sonar_extrinsic=(0.0,) * 6))  # the message has no mount
    fr = next(src.iter_sonar())
    g = fr.geometry
    assert g.beam_convention == convention
    np.testing.assert_allclose(g.bearings_rad, BEARINGS, atol=1e-12)  # increasing, starboard +
    np.testing.assert_allclose(g.ranges_m, RANGES.astype(np.float32))
    # the bright sample lands at the starboard beam +22.5° and range bin 14, nowhere else
    assert fr.image.shape == (N_R, N_B)
    assert np.argwhere(fr.image == 255).tolist() == [[HOT_R, HOT_B]]
    assert math.degrees(g.bearings_rad[HOT_B]) == pytest.approx(22.5)
    np.testing.assert_array_equal(fr.image[:, 0], 10 + np.arange(N_R))  # rows are ranges
    noted = src.warnings.items.get("sonar_beam_convention", {})
    assert bool(noted) == (convention == "z_forward")


def test_forced_convention_and_detection() -> None:
    dirs = np.array([_older(b) for b in BEARINGS])
    assert beam_convention(dirs) == "z_forward"
    assert beam_convention(dirs, "x_forward") == "x_forward"
    # the older convention's y is port: read with the current one's sign, bearings mirror
    np.testing.assert_allclose(np.arctan2(dirs[:, 1], dirs[:, 2]), -BEARINGS, atol=1e-12)
    np.testing.assert_allclose(beam_bearings(dirs, "z_forward"), BEARINGS, atol=1e-12)
    np.testing.assert_allclose(beam_bearings(np.array([_current(b) for b in BEARINGS])), BEARINGS)


def _pitch_deg(T: np.ndarray) -> float:
    return math.degrees(matrix_to_rpy(T[:3, :3])[1])


def _tilt_mcap(p: Path, tilt_deg: float, mount: str | None) -> Path:
    f = McapFixture(p)
    img = np.arange(N_R * N_B, dtype=np.uint8).reshape(N_R, N_B)
    msg = sonar_msg(10**9, img, RANGES, BEARINGS, 0, tilt_rad=math.radians(tilt_deg))
    f.write("/sonar", SONAR, msg, 10**9)
    if mount is not None:
        f.metadata("uwfuse.sonar", {"T_body_sensor": mount})
    f.close()
    return p


def test_tilt_from_the_beams_elevation_feeds_an_untilted_mount(tmp_path: Path) -> None:
    level = "[0, 0, 0, 0, 0, 0]"  # the log's mount: of the frame the beams are given in
    src = open_source(_tilt_mcap(tmp_path / "a.mcap", -12.0, level), InputConfig())
    g = next(src.iter_sonar()).geometry
    assert _pitch_deg(g.T_body_sensor) == pytest.approx(-12.0, abs=1e-6)  # tilted down
    np.testing.assert_allclose(g.bearings_rad, BEARINGS, atol=1e-9)  # in the fan's own frame
    # the centre beam of the fan, in the body frame, points 12° below the horizontal
    centre = g.T_body_sensor[:3, :3] @ [1.0, 0.0, 0.0]
    assert math.degrees(math.asin(centre[2])) == pytest.approx(12.0, abs=1e-6)  # +z = down
    assert "sonar_tilt_mismatch" not in src.warnings.items


def test_tilt_agreeing_with_the_mount_is_kept_and_a_mismatch_warns(tmp_path: Path) -> None:
    mount = "[0.5, 0.0, 0.2, 0.0, 12.0, 0.0]"  # the log's mount: tilted 12° up
    src = open_source(_tilt_mcap(tmp_path / "a.mcap", 12.0, mount), InputConfig())
    g = next(src.iter_sonar()).geometry
    assert _pitch_deg(g.T_body_sensor) == pytest.approx(12.0, abs=1e-6)  # not 24°
    assert "sonar_tilt_mismatch" not in src.warnings.items
    src = open_source(_tilt_mcap(tmp_path / "b.mcap", 20.0, mount), InputConfig())
    g = next(src.iter_sonar()).geometry
    assert _pitch_deg(g.T_body_sensor) == pytest.approx(12.0, abs=1e-6)  # the mount wins
    (msg,) = src.warnings.items["sonar_tilt_mismatch"].values()
    assert "20.00°" in msg and "12.00°" in msg
    # untilted beams say nothing: the mount's tilt stands, no warning
    src = open_source(_tilt_mcap(tmp_path / "c.mcap", 0.0, mount), InputConfig())
    assert _pitch_deg(next(src.iter_sonar()).geometry.T_body_sensor) == pytest.approx(12.0)
    assert "sonar_tilt_mismatch" not in src.warnings.items


def test_tilted_mount_rules() -> None:
    level = make_T(np.eye(3), [1.0, 0.0, 0.0])
    T, why = tilted_mount(level, math.radians(-10.0))
    assert why is None and _pitch_deg(T) == pytest.approx(-10.0)
    np.testing.assert_allclose(T[:3, 3], [1.0, 0.0, 0.0])
    T, why = tilted_mount(level, math.radians(-10.0), explicit=True)  # a level mount, said so
    assert _pitch_deg(T) == pytest.approx(0.0) and why is not None and "-10.00°" in why
    tilted = make_T(rot_y(math.radians(-10.2)), [0.0, 0.0, 0.0])
    T, why = tilted_mount(tilted, math.radians(-10.0))  # within 0.5°: agrees
    assert why is None and np.array_equal(T, tilted)


@pytest.mark.parametrize(
    ("ping", "water", "scale"),
    [(1450.0, 1500.0, 1500.0 / 1450.0), (1500.0, 1500.0, 1.0), (0.0, 1500.0, 1.0), (1450.0, 0, 1)],
)
def test_ranges_rescaled_to_the_waters_sound_speed(
    tmp_path: Path, ping: float, water: float, scale: float
) -> None:
    p = tmp_path / "s.mcap"
    f = McapFixture(p)
    img = np.zeros((N_R, N_B), np.uint8)
    f.write("/sonar", SONAR, sonar_msg(10**9, img, RANGES, BEARINGS, 0, sound_speed=ping), 10**9)
    f.close()
    src = open_source(p, InputConfig(sound_speed_mps=water, sonar_extrinsic=(0.0,) * 6))
    g = next(src.iter_sonar()).geometry
    np.testing.assert_allclose(g.ranges_m, RANGES.astype(np.float32).astype(float) * scale)
    assert bool(src.warnings.items.get("sound_speed_rescaled")) == (scale != 1.0)


def test_per_sensor_time_offsets_mcap_and_folder(tmp_path: Path) -> None:
    from tests.helpers.missions import tiny_mission

    m = tiny_mission(tmp_path / "m", duration_s=0.6)
    cfg0 = InputConfig()
    cfg = InputConfig(camera_time_offset_s=0.25, sonar_time_offset_s=-0.125)
    for path in (m / "mission.mcap", m):
        a, b = open_source(path, cfg0), open_source(path, cfg)
        np.testing.assert_array_equal(b.camera_times(), a.camera_times() + 250_000_000)
        np.testing.assert_array_equal(b.sonar_times(), a.sonar_times() - 125_000_000)
        ca = [f.t_ns for f in a.iter_camera()]
        cb = [f.t_ns for f in b.iter_camera()]
        assert len(ca) > 2 and cb == [t + 250_000_000 for t in ca]
        sa = [f.t_ns for f in a.iter_sonar()]
        sb = [f.t_ns for f in b.iter_sonar()]
        assert len(sa) > 2 and sb == [t - 125_000_000 for t in sa]
        # a window in the shifted clock selects the frames shifted into it
        lo, hi = sb[1], sb[-1]
        assert [f.t_ns for f in b.iter_sonar(lo, hi)] == sb[1:-1]
        assert [f.t_ns for f in b.iter_camera(cb[1], cb[-1])] == cb[1:-1]


def test_inspect_prints_the_beam_convention_seen(tmp_path: Path) -> None:
    """``inspect`` names each ProjectedSonarImage topic's beam convention and fan tilt, as
    text and JSON: the older Z-forward one on /old, the current one tilted 12° down on /new;
    a forced convention is what it shows."""
    import json

    from click.testing import CliRunner

    from uwfuse.cli.main import cli

    p = tmp_path / "two.mcap"
    f = McapFixture(p)
    cols = list(range(N_B))
    f.write("/old", SONAR, _ping_msg(10**9, [_older(BEARINGS[b]) for b in cols], cols), 10**9)
    img = np.arange(N_R * N_B, dtype=np.uint8).reshape(N_R, N_B)
    tilted = sonar_msg(10**9, img, RANGES, BEARINGS, 0, tilt_rad=math.radians(-12.0))
    f.write("/new", SONAR, tilted, 10**9 + 1)
    f.close()
    r = CliRunner().invoke(cli, ["inspect", str(p)])
    assert r.exit_code == 0, r.output
    assert "sonar beams: /old z_forward (older: Z forward, +Y port), tilt +0.00°" in r.output
    assert "sonar beams: /new x_forward (X forward, +Y starboard, Z down), tilt -12.00°" in (
        r.output
    )
    r = CliRunner().invoke(cli, ["inspect", str(p), "--json"])
    doc = json.loads(r.stdout)["sonar_beams"]
    assert doc["/old"] == {"convention": "z_forward", "tilt_deg": 0.0}
    assert doc["/new"]["convention"] == "x_forward"
    assert doc["/new"]["tilt_deg"] == pytest.approx(-12.0, abs=1e-9)
    cfg = tmp_path / "c.toml"
    cfg.write_text('[input]\nsonar_beam_convention = "x_forward"\n')
    r = CliRunner().invoke(cli, ["inspect", str(p), "--config", str(cfg), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["sonar_beams"]["/old"]["convention"] == "x_forward"
