"""Blueprint Oculus ``.raw`` files (liboculus's recording) as a folder's sonar input.

Each test runs on three V1 pings the tests write (:mod:`tests.helpers.oculus_pings`: the header
of liboculus's recording, a made-up near-static image) and, where ../shared/data has it, on
liboculus's own test recording (BSD-3): three consecutive pings of a near-static M1200d-class
sonar at 2.1 MHz. The test reads the message layout itself (offsets from Blueprint's
``Oculus.h``, packed little-endian) where it needs the truth, so a decoder that misread a field
disagrees with it.
"""

from __future__ import annotations

import math
import re
import struct
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from tests.helpers.data import shared_data_exists, shared_data_path
from tests.helpers.oculus_pings import (
    PING_BYTES,
    SOURCES,
    V1_FIELDS,
    V1_SIZE,
    Recording,
    recording,
)
from uwfuse.cli.main import cli
from uwfuse.errors import InputError
from uwfuse.estimate.config import EstimateConfig, SonarConfig
from uwfuse.estimate.pipeline import run_estimate
from uwfuse.estimate.rigid2d import kabsch, ransac_rigid2d
from uwfuse.estimate.sonar import RANSAC_ITERATIONS, SonarEstimator, sensor_to_body_2d
from uwfuse.estimate.sonar_image import pixels_to_metres
from uwfuse.io.config import InputConfig
from uwfuse.io.estimates import read_sonar_estimates
from uwfuse.io.folder_reader import FolderSource
from uwfuse.io.oculus import scan_raw


@pytest.fixture(scope="module", params=SOURCES)
def rec(request) -> Recording:
    """The three-ping recording: written here, then liboculus's where ../shared has it."""
    return recording(request.param)


# OculusSimplePingResult (V1) field offsets from the message start (Oculus.h, packed): the
# writer's table, shared with the tests that read the bytes themselves
OFF = {name: off for name, _fmt, off in V1_FIELDS}
OFF_FLAGS = OFF["flags"]
OFF_SOUND_SPEED = OFF["speed_of_sound_used"]  # double, m/s
OFF_PING_START = OFF["ping_start_time"]  # uint32
OFF_DATA_SIZE = OFF["data_size"]  # uint8 DataSizeType
OFF_RANGE_RES = OFF["range_resolution_m"]  # double, m
OFF_N_RANGES = OFF["n_ranges"]  # uint16
OFF_N_BEAMS = OFF["n_beams"]  # uint16
OFF_IMAGE_OFFSET = OFF["image_offset"]  # uint32
OFF_IMAGE_SIZE = OFF["image_size"]  # uint32
OFF_MESSAGE_SIZE = OFF["message_size"]  # uint32


def _field(msg: bytes, fmt: str, off: int):
    return struct.unpack_from("<" + fmt, msg, off)[0]


def _image(msg: bytes) -> np.ndarray:
    nr, nb = _field(msg, "H", OFF_N_RANGES), _field(msg, "H", OFF_N_BEAMS)
    io = _field(msg, "I", OFF_IMAGE_OFFSET)
    return np.frombuffer(msg, np.uint8, nr * nb, io).reshape(nr, nb)


def _with_image(msg: bytes, img: np.ndarray) -> bytes:
    """``msg`` with its 8-bit image bytes rewritten."""
    io = _field(msg, "I", OFF_IMAGE_OFFSET)
    out = bytearray(msg)
    out[io : io + img.size] = np.ascontiguousarray(img, np.uint8).tobytes()
    return bytes(out)


def _shifted(img: np.ndarray, beams: int, bins: int) -> np.ndarray:
    """Content moved ``beams`` columns to starboard and ``bins`` rows out in range (zeros in)."""
    out = np.zeros_like(img)
    h, w = img.shape
    out[bins:, beams:] = img[: h - bins, : w - beams]
    return out


def _mission(
    root: Path, raw: bytes | list[bytes], sonar_yaml: str | None = "ping_rate_hz: 10\n"
) -> Path:
    (root / "sonar").mkdir(parents=True)
    raws = [raw] if isinstance(raw, bytes) else raw
    for i, r in enumerate(raws):
        (root / "sonar" / f"ping_{i:03d}.raw").write_bytes(r)
    text = sonar_yaml or ""
    if "T_body_sensor" not in text:  # the mount: level, at the body origin
        text += "T_body_sensor: [0, 0, 0, 0, 0, 0]\n"
    (root / "sonar.yaml").write_text(text)
    return root


def _estimates(mission: Path):
    run_estimate(mission, mission / "est", EstimateConfig(), workers=1)
    return read_sonar_estimates(mission / "est" / "sonar_estimates.csv")


# ------------------------------------------------------------------------ decoding
def _raw_file(rec: Recording, folder: Path) -> Path:
    """The recording as a ``.raw`` file in ``folder``."""
    path = folder / "three_pings_8bit.raw"
    path.write_bytes(rec.raw)
    return path


def test_fixture_decodes_to_the_reference_polar_image(rec, tmp_path):
    """3 × 703 ranges × 256 beams, byte-identical to the images written (liboculus's: to the
    data's own decode); bearings −30…+30° and 2.842 mm range bins as its README states."""
    ref = rec.images
    assert ref.shape == (3, 703, 256) and ref.dtype == np.uint8
    pings = scan_raw(_raw_file(rec, tmp_path))
    assert [p.offset for p in pings] == [0, PING_BYTES, 2 * PING_BYTES]
    data = rec.raw
    for k, p in enumerate(pings):
        img, gains = p.decode(data[p.offset : p.offset + p.packet_size])
        assert img.dtype == np.uint8 and gains is None
        np.testing.assert_array_equal(img, ref[k])
        assert p.version == 1 and p.data_size == 1 and not p.has_gain
        assert p.ping_id == 415323 + k
        assert p.range_resolution_m == pytest.approx(0.002842, abs=5e-7)
        assert p.bearings_cdeg[0] == -3000 and p.bearings_cdeg[-1] == 3000
        assert p.frequency_hz == pytest.approx(2.1e6, rel=1e-3)
        assert p.speed_of_sound_mps == pytest.approx(1490.66, abs=0.01)


#: a file of one ping: the recording's first message, and liboculus's own one-ping file where
#: ../shared/data has it (byte-identical to that message)
ONE_PING = ["first_of_three"] + (
    ["liboculus_one_ping"] if shared_data_exists("oculus_pings", "one_ping_8bit.raw") else []
)


@pytest.mark.parametrize("source", ONE_PING)
def test_a_one_ping_file_scans_to_that_ping(tmp_path, source, rec):
    first = scan_raw(_raw_file(rec, tmp_path))[0]
    if source == "first_of_three":
        path = tmp_path / "one.raw"
        path.write_bytes(rec.raw[:PING_BYTES])
    else:
        path = shared_data_path("oculus_pings", "one_ping_8bit.raw")
    one = scan_raw(path)
    assert len(one) == 1 and one[0].ping_id == first.ping_id == 415323
    assert one[0].offset == 0 and one[0].packet_size == PING_BYTES


def test_folder_geometry_is_the_pings_own(tmp_path, rec):
    """Bearings from the ping's int16 table (1/100°, positive to starboard), range bin i at
    (i + 0.5)·rangeResolution as liboculus's driver places it, mount from sonar.yaml."""
    msg = rec.messages()[0]
    m = _mission(
        tmp_path / "m",
        rec.raw,
        "ping_rate_hz: 10\nT_body_sensor: [0.5, 0, 0.2, 0, 0, 0]\n",
    )
    src = FolderSource(m, InputConfig())
    g = src.sonar_geometry()
    nb = _field(msg, "H", OFF_N_BEAMS)
    table = np.array(struct.unpack_from(f"<{nb}h", msg, V1_SIZE)) / 100.0
    np.testing.assert_allclose(np.degrees(g.bearings_rad), table, atol=1e-12)
    assert np.degrees(g.bearings_rad[[0, -1]]).tolist() == pytest.approx([-30.0, 30.0])
    res = _field(msg, "d", OFF_RANGE_RES)
    np.testing.assert_allclose(g.ranges_m, (np.arange(703) + 0.5) * res)
    np.testing.assert_allclose(g.T_body_sensor[:3, 3], [0.5, 0.0, 0.2])
    frames = list(src.iter_sonar())
    assert [f.t_ns for f in frames] == [0, 100_000_000, 200_000_000]
    assert all(f.geometry is g and f.image.shape == (703, 256) for f in frames)


def test_ranges_are_rescaled_to_the_configured_sound_speed(tmp_path, rec):
    """``[input] sound_speed_mps``: each ping's ranges, computed at its speedOfSoundUsed
    (1490.66 m/s in the fixture; 1450 in a copy written here), scaled by 1500 / that speed;
    a ping geometry per speed. Unset: the ranges as the pings give them, one geometry."""
    raw = rec.raw
    slow = bytearray(raw)
    for k in range(3):
        struct.pack_into("<d", slow, k * PING_BYTES + OFF_SOUND_SPEED, 1450.0)
    m = _mission(tmp_path / "m", [raw, bytes(slow)])
    msg = rec.messages()[0]
    c = _field(msg, "d", OFF_SOUND_SPEED)
    assert c == pytest.approx(1490.66, abs=0.01)
    r = (np.arange(703) + 0.5) * _field(msg, "d", OFF_RANGE_RES)
    src = FolderSource(m, InputConfig(sound_speed_mps=1500.0))
    frames = list(src.iter_sonar())
    assert len(frames) == 6
    for f in frames[:3]:
        np.testing.assert_allclose(f.geometry.ranges_m, r * 1500.0 / c, rtol=1e-12)
        assert f.geometry is frames[0].geometry
    for f in frames[3:]:
        np.testing.assert_allclose(f.geometry.ranges_m, r * 1500.0 / 1450.0, rtol=1e-12)
    # the last bin's centre: 702.5 × 2.8422 mm = 1.9966 m, × 1500 / 1490.66
    assert frames[0].geometry.ranges_m[-1] == pytest.approx(2.0091, abs=1e-4)
    w = src.warnings.summary()["sound_speed_rescaled"]
    assert w["count"] == 2 and "at 1450 m/s; rescaled to the configured 1500 m/s" in " ".join(
        w["examples"]
    )
    plain = FolderSource(m, InputConfig())
    frames = list(plain.iter_sonar())
    assert all(f.geometry is frames[0].geometry for f in frames)
    np.testing.assert_allclose(frames[5].geometry.ranges_m, r, rtol=1e-15)
    assert "sound_speed_rescaled" not in plain.warnings.counts()


def test_sixteen_bit_with_gains_follows_liboculus(tmp_path, rec):
    """Flags bit 2 (send gain): each range row starts with its float32 gain, then the beams
    (liboculus ImageData stride = nBeams·size + 4); 16-bit samples little-endian. The image
    comes out as sent, the gains beside it (not applied), as the liboculus driver does."""
    msg = rec.messages()[0]
    nr, nb = 703, 256
    rng = np.random.default_rng(3)
    img16 = rng.integers(0, 65535, (nr, nb), dtype=np.uint16)
    gains = np.linspace(1.0, 40.0, nr, dtype=np.float32)
    rows = b"".join(
        gains[i : i + 1].astype("<f4").tobytes() + img16[i].astype("<u2").tobytes()
        for i in range(nr)
    )
    head = bytearray(msg[: _field(msg, "I", OFF_IMAGE_OFFSET)])
    head[OFF_FLAGS] |= 0x04 | 0x02
    head[OFF_DATA_SIZE] = 1  # dataSize16Bit
    struct.pack_into("<I", head, OFF_IMAGE_SIZE, len(rows))
    struct.pack_into("<I", head, OFF_MESSAGE_SIZE, len(head) + len(rows))
    struct.pack_into("<I", head, 10, len(head) + len(rows) - 16)  # payloadSize
    raw = bytes(head) + rows
    p = scan_raw(_mission(tmp_path / "m", raw) / "sonar" / "ping_000.raw")[0]
    assert p.data_size == 2 and p.has_gain
    img, g = p.decode(raw)
    assert img.dtype == np.uint16
    np.testing.assert_array_equal(img, img16)
    np.testing.assert_array_equal(g, gains)
    frame = next(FolderSource(tmp_path / "m", InputConfig()).iter_sonar())
    np.testing.assert_array_equal(frame.image, img16)


def _as_v2(msg: bytes, t_s: float) -> bytes:
    """The V1 ping rebuilt as an OculusSimplePingResult2 (msgVersion 2) at pingStartTime t_s."""
    hdr = list(struct.unpack_from("<HHHHHIH", msg))
    fire = struct.unpack_from("<BBBBBdddd", msg, 16)
    pid, status, freq, temp, press, sos, _t, dsz, res, nr, nb, io, isz, _ms = struct.unpack_from(
        "<IIddddIBdHHIII", msg, 53
    )
    bearings = msg[V1_SIZE : V1_SIZE + 2 * nb]
    image = msg[io : io + isz]
    new_io = 202 + 2 * nb
    body = struct.pack("<BBBBBdddd", *fire) + struct.pack("<I8I", 0, *[0] * 8)
    body += struct.pack(
        "<IIddddddddBdHH4IIII", pid, status, freq, temp, press, 0.0, 0.0, 0.0, sos, t_s, dsz,
        res, nr, nb, 0, 0, 0, 0, new_io, isz, new_io + isz,
    )  # fmt: skip
    hdr[4], hdr[5] = 2, len(body) + len(bearings) + len(image)
    return struct.pack("<HHHHHIH", *hdr) + body + bearings + image


def test_v2_pings_are_timed_by_their_own_clock(tmp_path, rec):
    """V2's pingStartTime (s from power-up) → integer ns, plus sonar.yaml's start_time."""
    msgs = rec.messages()
    raw = b"".join(_as_v2(m, 12.5 + 0.0625 * k) for k, m in enumerate(msgs))
    src = FolderSource(_mission(tmp_path / "m", raw, "start_time: 100.0\n"), InputConfig())
    assert src.sonar_times().tolist() == [112_500_000_000, 112_562_500_000, 112_625_000_000]
    ref = rec.images
    for k, f in enumerate(src.iter_sonar()):
        np.testing.assert_array_equal(f.image, ref[k])
    assert src.streams()[0].message_type == "Oculus SimplePingResult V2, 8-bit"


def _log_message(text: bytes) -> bytes:
    """An Oculus ``messageLogs`` (0x80) message: not a ping, skipped."""
    return struct.pack("<HHHHHIH", 0x4F53, 7892, 0, 0x80, 0, len(text), 0) + text


def test_v1_times_from_times_csv_or_an_error(tmp_path, rec):
    """V1's uint32 pingStartTime has no documented unit: the folder times the pings. Pings
    are numbered across the files in name order; other messages are skipped."""
    msgs = rec.messages()
    raws = [_log_message(b"sonar booted") + msgs[0] + msgs[1], msgs[2] + _log_message(b"bye")]
    m = _mission(tmp_path / "a", raws, None)
    with pytest.raises(InputError, match=r"ping_000\.raw: V1 .*times\.csv \(ping, t\)"):
        FolderSource(m, InputConfig()).sonar_times()
    (m / "sonar" / "times.csv").write_text(
        "ping,t\n0,1700000000.000000001\n1,1700000000.06\n2,1700000000.125\n"
    )
    src = FolderSource(m, InputConfig())
    assert src.sonar_times().tolist() == [
        1_700_000_000_000_000_001,
        1_700_000_000_060_000_000,
        1_700_000_000_125_000_000,
    ]
    ref = rec.images
    frames = list(src.iter_sonar())
    assert [f.index for f in frames] == [0, 1, 2]
    for k, f in enumerate(frames):
        np.testing.assert_array_equal(f.image, ref[k])
    only_log = _mission(tmp_path / "b", _log_message(b"no pings here"))
    with pytest.raises(InputError, match=r"sonar: no SimplePingResult message in ping_000\.raw"):
        FolderSource(only_log, InputConfig()).has_sonar()


# ------------------------------------------------------------------------ faults
def test_truncated_foreign_and_trailing_garbage_files_name_file_and_byte(tmp_path, rec):
    data = rec.raw
    cases = {
        "cut": (
            data[: 2 * PING_BYTES + 5000],
            r"cut\.raw: truncated at byte 364032: message of 182016 B, 5000 B left",
        ),
        "head": (data[: PING_BYTES + 10], r"head\.raw: truncated at byte 182016: 10 B of a 16-B"),
        "png": (
            b"\x89PNG\r\n\x1a\n" + bytes(100),
            r"png\.raw: byte 0: not an Oculus \.raw file \(id 0x5089",
        ),
        "tail": (data + b"garbage-garbage!", r"tail\.raw: byte 546048: not an Oculus message"),
    }
    for name, (raw, pattern) in cases.items():
        d = tmp_path / name
        (d / "sonar").mkdir(parents=True)
        (d / "sonar" / f"{name}.raw").write_bytes(raw)
        r = CliRunner().invoke(cli, ["inspect", str(d)])
        assert r.exit_code == 1, (name, r.output)
        lines = [ln for ln in r.output.strip().splitlines() if ln]
        assert len(lines) == 1, (name, r.output)
        assert re.search(pattern, lines[0]), (name, lines[0])


def test_inconsistent_image_size_is_refused(tmp_path, rec):
    bad = bytearray(rec.messages()[0])
    struct.pack_into("<I", bad, OFF_IMAGE_SIZE, 1000)
    with pytest.raises(
        InputError,
        match=r"byte 0: SimplePingResult V1: image size 1000 B does not match 703 ranges × 256",
    ):
        scan_raw(_mission(tmp_path / "m", bytes(bad)) / "sonar" / "ping_000.raw")


# ------------------------------------------------------------------------ inspect
def test_inspect_describes_the_stream(tmp_path, rec):
    m = _mission(tmp_path / "m", rec.raw, "ping_rate_hz: 16\n")
    r = CliRunner().invoke(cli, ["inspect", str(m)])
    assert r.exit_code == 0, r.output
    row = next(ln for ln in r.output.splitlines() if ln.startswith("sonar/ "))
    assert "Oculus SimplePingResult V1, 8-bit" in row and " 3 " in row and "16.00" in row
    assert (
        "sonar/: 3 pings: 256 beams -30.00…+30.00°, 703 ranges × 2.842 mm (to 1.998 m), 8-bit, "
        "no gains, 2.10 MHz, sound speed 1490.66 m/s; times from sonar.yaml ping_rate_hz"
    ) in r.output
    assert "estimate would use: camera none, sonar sonar/" in r.output


def test_inspect_lists_untimed_v1_pings_and_estimate_says_what_to_give(tmp_path, rec):
    """V1 pings without times.csv or ping_rate_hz: inspect lists them (exit 0) with what is
    missing; estimate exits 1 naming it."""
    m = _mission(tmp_path / "m", rec.raw, None)
    r = CliRunner().invoke(cli, ["inspect", str(m)])
    assert r.exit_code == 0, r.output
    row = next(ln for ln in r.output.splitlines() if ln.startswith("sonar/ "))
    assert row.split()[-4:] == ["3", "-", "-", "-"], row
    assert "703 ranges × 2.842 mm (to 1.998 m), 8-bit, no gains" in r.output
    assert "sonar/: V1 SimplePingResult pings carry no time" in r.output
    assert "estimate would use: camera none, sonar none" in r.output
    r = CliRunner().invoke(cli, ["estimate", str(m), "-o", str(tmp_path / "est")])
    assert r.exit_code == 1, r.output
    assert "ping_000.raw: V1 SimplePingResult pings carry no time" in r.output


# ------------------------------------------------------------------------ estimate
def test_estimate_on_the_static_pings_is_near_zero(tmp_path, rec):
    """Sonar-only folder (no camera/): the near-static sonar's three pings."""
    est = _estimates(_mission(tmp_path / "m", rec.raw))
    assert len(est.t0) == 2
    print(
        "static pairs: dx, dy mm",
        est.dxy_m * 1000,
        "dyaw deg",
        np.degrees(est.dyaw_rad),
        est.inliers,
    )
    assert np.all(np.abs(est.dxy_m) <= 1e-3)
    assert np.all(np.abs(np.degrees(est.dyaw_rad)) <= 0.05)
    assert np.all(est.inliers >= 200)


BEAMS, BINS = 5, 10


@pytest.fixture(scope="module")
def shifted_mission(tmp_path_factory, rec) -> tuple[Path, object]:
    """Ping 0, then ping 0 moved 5 beams to starboard, then also 10 range bins out: pair 1 is
    the beam shift, pair 2 the range shift."""
    m0 = rec.messages()[0]
    img = _image(m0)
    raw = (
        m0 + _with_image(m0, _shifted(img, BEAMS, 0)) + _with_image(m0, _shifted(img, BEAMS, BINS))
    )
    m = _mission(tmp_path_factory.mktemp("shift") / "m", raw)
    return m, _estimates(m), m0


def test_shift_by_range_bins_is_recovered(shifted_mission):
    """Content 10 bins farther: the sonar moved back by 10 × 2.842 mm (within 1 %)."""
    _, est, msg = shifted_mission
    shift = BINS * _field(msg, "d", OFF_RANGE_RES)
    dx, dy = est.dxy_m[1]
    print(f"range shift: dx {dx * 1000:.3f} mm (truth {-shift * 1000:.3f}), dy {dy * 1000:.3f} mm")
    assert dx == pytest.approx(-shift, rel=0.01)
    # a range shift is radial, not rigid: what is left across the fan is a few per cent
    assert abs(dy) < 0.1 * shift
    assert est.inliers[1] >= 200


def _truth_at_inliers(
    mission: Path, msg: bytes, pair: int, beams: int, bins: int
) -> tuple[float, ...]:
    """Rigid fit (x, y, yaw) of the exact shift at the points the tracker keeps: each inlier
    of the pair moved by ``beams`` entries of the message ``msg``'s own bearing table and
    ``bins`` range bins (the table and bin size read from the bytes here, not by the
    decoder)."""
    nb = _field(msg, "H", OFF_N_BEAMS)
    table = np.radians(np.array(struct.unpack_from(f"<{nb}h", msg, V1_SIZE)) / 100.0)
    res = _field(msg, "d", OFF_RANGE_RES)
    frames = list(FolderSource(mission, InputConfig()).iter_sonar())
    est = SonarEstimator(SonarConfig())
    v0, v1 = est.view(frames[pair]), est.view(frames[pair + 1])
    q0, q1 = est.match(v0, v1)
    P, Q = pixels_to_metres(q0, v0), pixels_to_metres(q1, v1)
    c = est.cfg
    fit = ransac_rigid2d(P, Q, c.ransac_threshold_px * v0.m_per_px, RANSAC_ITERATIONS, seed=0)
    P = P[fit.inliers]
    r, b = np.hypot(P[:, 0], P[:, 1]), np.arctan2(P[:, 1], P[:, 0])
    col = np.interp(b, table, np.arange(nb)) + beams
    ok = col <= nb - 1
    b1 = np.interp(col[ok], np.arange(nb), table)
    r1 = r[ok] + bins * res
    Q_true = np.column_stack([r1 * np.cos(b1), r1 * np.sin(b1)])
    return sensor_to_body_2d(*kabsch(P[ok], Q_true), np.eye(4))


def test_shift_by_beams_is_recovered(shifted_mission):
    """Content 5 beams to starboard: the sonar yawed to port by what the bearing table says
    at the tracked points (within 1 %)."""
    m, est, msg = shifted_mission
    _, _, yaw_true = _truth_at_inliers(m, msg, 0, BEAMS, 0)
    dyaw = float(est.dyaw_rad[0])
    print(f"beam shift: dyaw {math.degrees(dyaw):.4f}°, at inliers {math.degrees(yaw_true):.4f}°")
    assert yaw_true < 0
    assert dyaw == pytest.approx(yaw_true, rel=0.01)
    assert np.all(np.abs(est.dxy_m[0]) < 1e-3)
    assert est.inliers[0] >= 200


if "liboculus" in SOURCES:  # a property of liboculus's recording, tested where it is present

    @pytest.mark.xfail(
        strict=True,
        reason="a 5-beam shift is no rigid rotation: the Oculus bearing table is uniform in "
        "sin(bearing) (0.22° apart at the centre, 0.26° at ±30°), so the yaw read at "
        "liboculus's tracked points, near the middle of the fan, measured −1.148°, is 2.4 % "
        "under 5 × the mean spacing (60°/255: −1.176°); the written floor's points fill the "
        "fan and average it out",
    )
    @pytest.mark.parametrize("rec", ["liboculus"], indirect=True)
    def test_shift_by_beams_matches_the_mean_beam_spacing(shifted_mission):
        _, est, _ = shifted_mission
        nominal = -BEAMS * math.radians(60.0 / 255)
        assert float(est.dyaw_rad[0]) == pytest.approx(nominal, rel=0.01)
