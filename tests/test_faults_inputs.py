"""Defined behaviour of `uwfuse estimate` on bad input, one table row per case.

Each row: how to damage a copy of a tiny simulated dive, the options, the exit code, a pattern
the one-line error (exit 1) or the log (exit 0) must match, and a check of the outputs: exit 1
leaves no output at all; exit 0 leaves all three complete, with the faults counted in
manifest.json "warnings".
"""

from __future__ import annotations

import functools
import json
import re
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from tests.helpers.missions import NAV_OUTPUTS, OUTPUTS, tiny_mission
from uwfuse.cli.main import cli
from uwfuse.io.estimates import read_camera_estimates, read_sonar_estimates


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    return tiny_mission(tmp_path_factory.mktemp("faults_inputs") / "dive")


def _times(root: Path, sensor: str) -> pd.DataFrame:
    return pd.read_csv(root / sensor / "times.csv", dtype=str)


def _write_times(root: Path, sensor: str, df: pd.DataFrame) -> None:
    df.to_csv(root / sensor / "times.csv", index=False)


# ----------------------------------------------------------------------------- damage


def folder(root: Path) -> Path:
    (root / "mission.mcap").unlink()
    return root


def empty_file(root: Path) -> Path:
    p = root / "empty.mcap"
    p.write_bytes(b"")
    return p


def empty_folder(root: Path) -> Path:
    p = root / "nothing"
    p.mkdir()
    return p


def no_sonar(root: Path) -> Path:
    shutil.rmtree(root / "sonar")
    return folder(root)


def no_camera(root: Path) -> Path:
    shutil.rmtree(root / "camera")
    return folder(root)


def no_streams(root: Path) -> Path:
    shutil.rmtree(root / "camera")
    shutil.rmtree(root / "sonar")
    return folder(root)


def corrupt_image(root: Path) -> Path:
    (root / "camera" / "000010.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    return folder(root)


def all_sonar_unreadable(root: Path) -> Path:
    df = _times(root, "sonar")
    for i, name in enumerate(df["file"]):
        (root / "sonar" / name).unlink()
        np.save(root / "sonar" / f"{i:06d}.npy", np.zeros((128, 64), np.complex64))
    df["file"] = [f"{i:06d}.npy" for i in range(len(df))]
    _write_times(root, "sonar", df)
    return folder(root)


def size_change(root: Path) -> Path:
    cv2.imwrite(str(root / "camera" / "000015.png"), np.full((144, 192), 90, np.uint8))
    return folder(root)


def _camera_yaml_to_config(root: Path, extra: str = "") -> None:
    """Remove camera.yaml, keeping its mount as ``[input] camera_extrinsic`` in cfg.toml."""
    import yaml

    from uwfuse.geometry import matrix_to_rpy

    T = np.asarray(yaml.safe_load((root / "camera.yaml").read_text())["T_body_sensor"])
    six = [float(v) for v in (*T[:3, 3], *np.degrees(matrix_to_rpy(T[:3, :3])))]
    (root / "camera.yaml").unlink()
    (root / "cfg.toml").write_text(f"[input]\ncamera_extrinsic = {six}\n{extra}")


def no_intrinsics(root: Path) -> Path:
    _camera_yaml_to_config(root)
    return folder(root)


def intrinsics_from_config(root: Path) -> Path:
    _camera_yaml_to_config(root, "camera_intrinsics = [57.2, 57.2, 47.5, 35.5]\n")
    return folder(root)


def duplicate_time(root: Path) -> Path:
    df = _times(root, "camera")
    df.loc[12, "t"] = df.loc[11, "t"]
    _write_times(root, "camera", df)
    return folder(root)


def backwards_time(root: Path) -> Path:
    df = _times(root, "camera")
    df.loc[[12, 13], "t"] = df.loc[[13, 12], "t"].to_numpy()  # rows 12 and 13 swapped in time
    _write_times(root, "camera", df)
    return folder(root)


def gap(root: Path) -> Path:
    """Camera frames 15.. and sonar pings 3.. shifted 3 s later: one 3.03 s / ~3.2 s gap."""
    for sensor, k in (("camera", 15), ("sonar", 3)):
        df = _times(root, sensor)
        t = df["t"].astype(float).to_numpy().copy()
        t[k:] += 3.0
        df["t"] = [f"{x:.9f}" for x in t]
        _write_times(root, sensor, df)
    return folder(root)


def single_frame(root: Path) -> Path:
    for sensor in ("camera", "sonar"):
        _write_times(root, sensor, _times(root, sensor).iloc[:1])
    return folder(root)


def _mcap_with(
    root: Path,
    camera_msg: dict | None,
    sonar_dtype: int | None,
    info: bool,
    dup: bool = False,
    beam_count: int = 32,
) -> Path:
    """A 5-frame MCAP written with uwfuse's writer, with chosen damage."""
    from uwfuse.io.mcap_writer import McapMissionWriter

    p = root / "crafted.mcap"
    t0 = 1_700_000_000 * 10**9
    img = (np.random.default_rng(0).random((72, 96)) * 255).astype(np.uint8)
    K = np.array([[57.2, 0, 47.5], [0, 57.2, 35.5], [0, 0, 1.0]])
    with open(p, "wb") as fh, McapMissionWriter(fh, encoding="raw") as w:
        w.add_metadata("uwfuse.camera", {"T_body_sensor": [0, 0, 0, 90, 0, 90]})  # forward
        w.add_metadata("uwfuse.sonar", {"T_body_sensor": [0] * 6})  # level
        for i in range(5):
            t = t0 + i * 33_333_333
            if dup and i == 3:  # frame 3 stamped like frame 2 (log times still increase)
                ts = t - 33_333_333
                hdr = {"stamp": {"sec": ts // 10**9, "nanosec": ts % 10**9}, "frame_id": "c"}
                msg = {"header": hdr, "height": 72, "width": 96, "encoding": "mono8",
                       "is_bigendian": 0, "step": 96, "data": img.tobytes()}  # fmt: skip
                w._write("/camera/image_raw", "sensor_msgs/msg/Image", msg, t)
            elif camera_msg is None:
                w.write_camera(t, np.roll(img, 2 * i, axis=1))
            else:
                hdr = {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "c"}
                w._write(
                    "/camera/image_raw", "sensor_msgs/msg/Image", {"header": hdr, **camera_msg}, t
                )
            if info:
                w.write_camera_info(t, 96, 72, K, np.zeros(5))
            if sonar_dtype is not None:
                b = np.linspace(-0.4, 0.4, 32)
                sonar = {
                    "header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}},
                    "beam_directions": [{"x": np.cos(a), "y": np.sin(a), "z": 0.0} for a in b],
                    "ranges": [float(x) for x in np.linspace(1, 30, 64)],
                    "image": {
                        "dtype": sonar_dtype,
                        "beam_count": beam_count,
                        "data": img[:64, :32].tobytes(),
                    },
                }
                w._write("/sonar/image", "marine_acoustic_msgs/msg/ProjectedSonarImage", sonar, t)
    return p


def mcap_unknown_encoding(root: Path) -> Path:
    msg = {"height": 72, "width": 96, "encoding": "yuv422", "is_bigendian": 0, "step": 192,
           "data": bytes(72 * 192)}  # fmt: skip
    return _mcap_with(root, msg, None, True)


def mcap_no_camera_info(root: Path) -> Path:
    return _mcap_with(root, None, None, False)


def mcap_duplicate_stamp(root: Path) -> Path:
    return _mcap_with(root, None, None, True, dup=True)


def check_mcap_duplicate(out: Path, man: dict) -> None:
    cam = read_camera_estimates(out / "camera_estimates.csv")
    assert len(cam.t0) == 3  # 5 frames, the one with a repeated stamp dropped
    assert _warn(man, "duplicate_timestamps") == 1


def mcap_unknown_dtype(root: Path) -> Path:
    return _mcap_with(root, None, 42, True)


def mcap_bad_beam_count(root: Path) -> Path:
    return _mcap_with(root, None, 0, True, beam_count=16)


# ----------------------------------------------------------------------------- checks


def _warn(man: dict, kind: str) -> int:
    return man["warnings"].get(kind, {}).get("count", 0)


def check_no_sonar(out: Path, man: dict) -> None:
    assert len(read_sonar_estimates(out / "sonar_estimates.csv").t0) == 0
    assert len(read_camera_estimates(out / "camera_estimates.csv").t0) == 29
    assert _warn(man, "missing_streams") == 1


def check_no_camera(out: Path, man: dict) -> None:
    assert len(read_camera_estimates(out / "camera_estimates.csv").t0) == 0
    assert len(read_sonar_estimates(out / "sonar_estimates.csv").t0) == 5


def check_corrupt_image(out: Path, man: dict) -> None:
    cam = read_camera_estimates(out / "camera_estimates.csv")
    assert len(cam.t0) == 28  # 30 frames, one skipped: the pair 9 → 11 bridges it
    t0, t1 = np.asarray(cam.t0), np.asarray(cam.t1)
    j = int(np.argmax(t1 - t0))
    assert t0[j] == pytest.approx(1_700_000_000 + 9 / 30, abs=1e-6)
    assert t1[j] == pytest.approx(1_700_000_000 + 11 / 30, abs=1e-6)
    assert np.asarray(cam.inliers)[j] > 0
    assert _warn(man, "skipped_frames") == 1
    assert "000010.png" in man["warnings"]["skipped_frames"]["examples"][0]


def check_intrinsics_from_config(out: Path, man: dict) -> None:
    assert len(read_camera_estimates(out / "camera_estimates.csv").t0) == 29


def check_duplicate(out: Path, man: dict) -> None:
    cam = read_camera_estimates(out / "camera_estimates.csv")
    assert len(cam.t0) == 28 and np.all(np.diff(np.asarray(cam.t0)) > 0)
    assert _warn(man, "duplicate_timestamps") == 1


def check_backwards(out: Path, man: dict) -> None:
    cam = read_camera_estimates(out / "camera_estimates.csv")
    assert len(cam.t0) == 29 and np.all(np.diff(np.asarray(cam.t0)) > 0)
    assert _warn(man, "reordered_timestamps") == 1


def check_gap(out: Path, man: dict) -> None:
    cam = read_camera_estimates(out / "camera_estimates.csv")
    son = read_sonar_estimates(out / "sonar_estimates.csv")
    for e, n in ((cam, 29), (son, 5)):
        assert len(e.t0) == n
        dt = np.asarray(e.t1) - np.asarray(e.t0)
        inl = np.asarray(e.inliers)
        assert np.all(inl[dt > 2.0] == 0) and (dt > 2.0).sum() == 1
        assert np.all(inl[dt <= 2.0] > 0)
    assert _warn(man, "gaps") == 2
    assert man["max_gap_s"] == 2.0


def check_gap_allowed(out: Path, man: dict) -> None:
    assert _warn(man, "gaps") == 0
    cam = read_camera_estimates(out / "camera_estimates.csv")
    dt = np.asarray(cam.t1) - np.asarray(cam.t0)
    assert np.asarray(cam.inliers)[dt > 2.0][0] >= 0


def check_single(out: Path, man: dict) -> None:
    for f in ("sonar_estimates.csv", "camera_estimates.csv"):
        lines = (out / f).read_text().splitlines()
        assert len(lines) == 1 and lines[0].startswith("t0,t1,")
    assert _warn(man, "no_pairs") == 2


@dataclass(frozen=True)
class Case:
    name: str
    damage: Callable[[Path], Path]
    exit_code: int
    pattern: str
    check: Callable[[Path, dict], None] | None = None
    args: tuple[str, ...] = ()


CASES = [
    Case("missing input", lambda r: r / "nope", 1, r"nope: no such file or folder"),
    Case("empty file", empty_file, 1, r"empty\.mcap: empty file"),
    Case("empty folder", empty_folder, 1, r"nothing: empty folder"),
    Case("no sonar stream", no_sonar, 0, r"no sonar stream", check_no_sonar),
    Case("no camera stream", no_camera, 0, r"no camera stream", check_no_camera),
    Case("no stream at all", no_streams, 1, r"no camera/sonar stream found in .*dive"),
    Case("corrupt image", corrupt_image, 0, r"000010\.png: cannot decode", check_corrupt_image),
    Case(
        "unknown sonar dtype (folder)",
        all_sonar_unreadable,
        1,
        r"sonar: no readable sonar frame .*unsupported pixel array complex64",
    ),
    Case("size change", size_change, 1, r"is 192×144 px but the stream's first frame is 96×72"),
    Case(
        "no intrinsics",
        no_intrinsics,
        1,
        r"camera\.yaml: missing \(camera intrinsics\)",
        None,
        ("--config", "{root}/cfg.toml"),
    ),
    Case(
        "intrinsics from config",
        intrinsics_from_config,
        0,
        r"",
        check_intrinsics_from_config,
        ("--config", "{root}/cfg.toml"),
    ),  # fmt: skip
    Case("duplicate timestamp", duplicate_time, 0, r"repeats .*dropped", check_duplicate),
    Case("backwards timestamp", backwards_time, 0, r"before the previous row", check_backwards),
    Case("gap", gap, 0, r"gap from .*longer than --max-gap", check_gap),
    Case("gap allowed", gap, 0, r"", check_gap_allowed, ("--max-gap", "5")),
    Case("bad --max-gap", folder, 2, r"--max-gap", None, ("--max-gap", "0")),
    Case(
        "single frame", single_frame, 0, r"has 1 frame\(s\) in range: no camera pairs", check_single
    ),  # fmt: skip
    Case(
        "mcap unknown encoding",
        mcap_unknown_encoding,
        1,
        r"crafted\.mcap: /camera/image_raw at \d+ ns: unsupported image encoding 'yuv422'",
    ),
    Case(
        "mcap duplicate stamp",
        mcap_duplicate_stamp,
        0,
        r"camera frame at \S+ s is at the same time as the previous frame",
        check_mcap_duplicate,
    ),
    Case(
        "mcap unknown sonar dtype",
        mcap_unknown_dtype,
        1,
        r"crafted\.mcap: /sonar/image at \d+ ns: unknown SonarImageData dtype 42",
    ),
    Case(
        "mcap beam_count inconsistent with the data",
        mcap_bad_beam_count,
        1,
        r"/sonar/image: none of its 5 messages is readable; the first: .*beam_count 16 but 32",
    ),
    Case(
        "mcap no CameraInfo",
        mcap_no_camera_info,
        1,
        r"crafted\.mcap: camera /camera/image_raw: no intrinsics \(no sensor_msgs/msg/CameraInfo",
    ),
]


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input(case: Case, base: Path, tmp_path: Path) -> None:
    root = tmp_path / "dive"
    shutil.copytree(base, root)
    inp = case.damage(root)
    out = tmp_path / "est"
    args = [a.format(root=root) for a in case.args]
    r = CliRunner().invoke(cli, ["estimate", str(inp), "-o", str(out), *args])
    assert r.exit_code == case.exit_code, r.output
    if case.exit_code == 1:
        errs = [x for x in r.output.splitlines() if x.startswith("uwfuse: error: ")]
        assert len(errs) == 1, r.output
        assert re.search(case.pattern, errs[0]), errs[0]
        assert "Traceback" not in r.output
    else:
        assert re.search(case.pattern, r.output), r.output
    if case.exit_code != 0:
        assert not out.exists() or not any(out.iterdir()), list(out.iterdir())
        return
    names = sorted(p.name for p in out.iterdir() if p.name not in NAV_OUTPUTS)
    assert names == sorted(OUTPUTS)  # complete, no .partial
    man = json.loads((out / "manifest.json").read_text())
    counts = {k: v["count"] for k, v in man["warnings"].items()}
    line = [x for x in r.output.splitlines() if x.startswith("estimate: ")][-1]
    for k, n in counts.items():  # the summary line counts the warnings too
        assert f"{n} {k}" in line
    if case.check is not None:
        case.check(out, man)


def test_many_warnings_are_counted_but_not_all_logged(base: Path, tmp_path: Path) -> None:
    root = tmp_path / "dive"
    shutil.copytree(base, root)
    df = _times(root, "camera")
    for i in range(1, 25, 2):  # 12 frames repeat the time of the frame before
        df.loc[i, "t"] = df.loc[i - 1, "t"]
    _write_times(root, "camera", df)
    out = tmp_path / "est"
    r = CliRunner().invoke(cli, ["estimate", str(folder(root)), "-o", str(out)])
    assert r.exit_code == 0, r.output
    man = json.loads((out / "manifest.json").read_text())
    assert man["warnings"]["duplicate_timestamps"]["count"] == 12
    assert len(man["warnings"]["duplicate_timestamps"]["examples"]) == 3
    assert r.output.count("repeats") == 5
    assert "further duplicate_timestamps warnings at -v only" in r.output
    assert "12 duplicate_timestamps" in r.output
    assert len(read_camera_estimates(out / "camera_estimates.csv").t0) == 30 - 12 - 1


# ----------------------------------------------------------------------------- issue 24: readers


def _set_time(row: int, text: str) -> Callable[[Path], Path]:
    def damage(root: Path) -> Path:
        df = _times(root, "camera")
        df.loc[row, "t"] = text
        _write_times(root, "camera", df)
        return folder(root)

    return damage


def all_one_time(root: Path) -> Path:
    df = _times(root, "camera")
    df["t"] = df.loc[0, "t"]
    _write_times(root, "camera", df)
    return folder(root)


def bom_times(root: Path) -> Path:
    p = root / "camera" / "times.csv"
    p.write_bytes(b"\xef\xbb\xbf" + p.read_bytes())
    return folder(root)


def _yaml_value(key: str, text: str) -> Callable[[Path], Path]:
    def damage(root: Path) -> Path:
        p = root / "camera.yaml"
        lines = [ln for ln in p.read_text().splitlines() if not ln.startswith(f"{key}:")]
        p.write_text("\n".join([*lines, f"{key}: {text}"]) + "\n")
        return folder(root)

    return damage


def _crafted(
    root: Path, K: np.ndarray | None = None, empty_frame: int | None = None, n: int = 6
) -> Path:
    """An n-frame PNG-CompressedImage MCAP with CameraInfo ``K``; frame ``empty_frame``
    has no bytes at all."""
    from uwfuse.io.mcap_writer import McapMissionWriter

    p = root / "crafted.mcap"
    t0 = 1_700_000_000 * 10**9
    img = (np.random.default_rng(1).random((72, 96)) * 255).astype(np.uint8)
    K = np.array([[57.2, 0, 47.5], [0, 57.2, 35.5], [0, 0, 1.0]]) if K is None else K
    with open(p, "wb") as fh, McapMissionWriter(fh, encoding="png") as w:
        w.add_metadata("uwfuse.camera", {"T_body_sensor": [0, 0, 0, 90, 0, 90]})  # forward
        for i in range(n):
            t = t0 + i * 33_333_333
            shifted = np.roll(img, 2 * i, axis=1)
            w.write_camera(t, shifted, encoded=b"" if i == empty_frame else None)
            w.write_camera_info(t, 96, 72, K, np.zeros(5))
    return p


def check_outlier(out: Path, man: dict) -> None:
    assert _warn(man, "outlier_timestamp") == 1
    assert len(read_camera_estimates(out / "camera_estimates.csv").t0) == 28


def check_all_one_time(out: Path, man: dict) -> None:
    assert _warn(man, "duplicate_timestamps") == 29  # every dropped frame, not 1
    assert len(read_camera_estimates(out / "camera_estimates.csv").t0) == 0


def check_29_pairs(out: Path, man: dict) -> None:
    assert len(read_camera_estimates(out / "camera_estimates.csv").t0) == 29


def check_empty_compressed(out: Path, man: dict) -> None:
    assert _warn(man, "skipped_frames") == 1
    assert len(read_camera_estimates(out / "camera_estimates.csv").t0) == 4


BOUNDS_CASES = [
    Case("negative time", _set_time(5, "-1.0"), 0, r"far outside", check_outlier),
    Case("time 68 years ahead", _set_time(5, "3844432000.0"), 0, r"far outside", check_outlier),
    Case("time 1e30", _set_time(5, "1e30"), 1, r"times\.csv: line 7: bad time: .*out of range"),
    Case("time nan", _set_time(5, "nan"), 1, r"times\.csv: line 7: bad time: not a finite"),
    Case("time text", _set_time(5, "soon"), 1, r"times\.csv: line 7: bad time: not a number"),
    Case("one time for every frame", all_one_time, 0, r"repeats", check_all_one_time),
    Case("BOM in times.csv", bom_times, 0, r"", check_29_pairs),
    Case("yaml fx text", _yaml_value("fx", "abc"), 1, r"camera\.yaml: key 'fx': not a number"),
    Case("yaml fx nan", _yaml_value("fx", ".nan"), 1, r"camera\.yaml: key 'fx': not a finite"),
    Case("yaml fx 0", _yaml_value("fx", "0"), 1, r"camera\.yaml: focal lengths must be > 0"),
    Case("yaml fy < 0", _yaml_value("fy", "-57"), 1, r"camera\.yaml: focal lengths must be > 0"),
    Case("yaml width text", _yaml_value("width", "wide"), 1, r"key 'width': not a number"),
    Case(
        "yaml distortion text",
        _yaml_value("distortion", "[a, b]"),
        1,
        r"camera\.yaml: key 'distortion': not a list of numbers",
    ),
    Case(
        "mcap CameraInfo fx = fy = 0",
        lambda r: _crafted(r, K=np.zeros((3, 3))),
        1,
        r"crafted\.mcap: camera: focal lengths must be > 0",
    ),
    Case(
        "mcap CameraInfo NaN",
        lambda r: _crafted(r, K=np.full((3, 3), np.nan)),
        1,
        r"crafted\.mcap: camera: key 'fx': not a finite number",
    ),
    Case(
        "mcap empty CompressedImage",
        lambda r: _crafted(r, empty_frame=3),
        0,
        r"cannot decode png image",
        check_empty_compressed,
    ),
]


@pytest.mark.parametrize("case", BOUNDS_CASES, ids=[c.name for c in BOUNDS_CASES])
def test_bad_input_readers(case: Case, base: Path, tmp_path: Path) -> None:
    test_bad_input(case, base, tmp_path)


@functools.cache
def png_bomb(width: int, height: int) -> bytes:
    """A valid grey PNG of ``width × height`` zeros, compressed row block by row block (the
    test never holds the pixels)."""
    import struct
    import zlib

    def chunk(kind: bytes, body: bytes) -> bytes:
        crc = zlib.crc32(kind + body)
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", crc)

    # one deflate segment of 500 rows (filter byte 0 + zeros), repeated: after a full flush
    # the compressor starts afresh, so identical input gives identical bytes
    block = bytes(width + 1) * 500
    z = zlib.compressobj(9, zlib.DEFLATED, -15)
    z.compress(block)
    z.flush(zlib.Z_FULL_FLUSH)
    seg = z.compress(block) + z.flush(zlib.Z_FULL_FLUSH)
    adler = 1
    for _ in range(height // 500):
        adler = zlib.adler32(block, adler)
    idat = b"\x78\xda" + seg * (height // 500) + z.flush() + struct.pack(">I", adler)
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def test_png_of_20000x20000_as_first_frame_is_skipped(base: Path, tmp_path: Path) -> None:
    from tests.test_faults_mcap import run_measured

    root = tmp_path / "dive"
    shutil.copytree(base, root)
    first = root / "camera" / _times(root, "camera")["file"][0]
    first.write_bytes(png_bomb(20000, 20000))
    assert first.stat().st_size < 1_000_000
    out = tmp_path / "est"
    rc, text, wall, rss = run_measured(["estimate", str(folder(root)), "-o", str(out), "-q"])
    assert rc == 0, text
    assert wall < 60 and rss < 1024, (wall, rss)
    man = json.loads((out / "manifest.json").read_text())
    assert man["warnings"]["oversized_frames"]["count"] == 1
    assert "20000×20000" in man["warnings"]["oversized_frames"]["examples"][0]
    assert len(read_camera_estimates(out / "camera_estimates.csv").t0) == 28
    print(f"png bomb: {wall:.1f} s, {rss:.0f} MiB")


def test_compressed_image_header_is_checked_before_decoding() -> None:
    from types import SimpleNamespace

    from uwfuse.io.images import OversizedImage, declared_size
    from uwfuse.io.ros_messages import decode_compressed

    png = png_bomb(20000, 20000)
    assert declared_size(png) == (20000, 20000)
    ok, jpg = cv2.imencode(".jpg", np.zeros((48, 64), np.uint8))
    assert declared_size(jpg.tobytes()) == (64, 48)
    ok, tif = cv2.imencode(".tiff", np.zeros((48, 64), np.uint8))
    assert declared_size(tif.tobytes()) == (64, 48)
    with pytest.raises(OversizedImage, match="20000×20000"):
        decode_compressed(SimpleNamespace(format="png", data=png), "x", 50_000_000)
    assert decode_compressed(SimpleNamespace(format="jpeg", data=jpg.tobytes()), "x").shape == (
        48,
        64,
    )


CAM_HEADER = "t0,t1,ux,uy,uz,droll_deg,dpitch_deg,dyaw_deg,inliers\n"


@pytest.mark.parametrize(
    "row,pattern",
    [
        ("1,2,1,0,0,0,0,0,1e20", r"line 2: column inliers: '1e20' is not a count"),
        ("1,2,1e200,1e200,0,0,0,0,5", r"line 2: direction \(ux, uy, uz\) is too long"),
        ("1,2,0,0,0,0,0,0,5", r"line 2: direction \(ux, uy, uz\) has zero length"),
    ],
    ids=["inliers 1e20", "direction 1e200", "zero direction"],
)
def test_estimates_csv_numbers_past_validation(tmp_path: Path, row: str, pattern: str) -> None:
    from uwfuse.errors import InputError

    p = tmp_path / "camera_estimates.csv"
    p.write_text(CAM_HEADER + row + "\n")
    with pytest.raises(InputError, match=pattern):
        read_camera_estimates(p)


def test_estimates_csv_with_a_bom_is_read(tmp_path: Path) -> None:
    p = tmp_path / "camera_estimates.csv"
    p.write_bytes(("\ufeff" + CAM_HEADER + "1,2,3,0,4,0,0,1,7\n").encode("utf-8"))
    cam = read_camera_estimates(p)
    assert np.allclose(cam.u, [[0.6, 0, 0.8]]) and list(cam.inliers) == [7]
    assert cam.inliers.dtype == np.int64


def test_tum_with_a_nan_quaternion_names_the_line(tmp_path: Path) -> None:
    from uwfuse.errors import InputError
    from uwfuse.io.trajectory import read_tum

    p = tmp_path / "gt.tum"
    p.write_text("# t x y z qx qy qz qw\n0 0 0 0 0 0 0 1\n\n1 0 0 0 nan 0 0 1\n")
    with pytest.raises(InputError, match=r"gt\.tum: line 4: not finite"):
        read_tum(p)
    p.write_text("0 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 0\n")
    with pytest.raises(InputError, match=r"gt\.tum: line 2: quaternion .* zero length"):
        read_tum(p)


def test_binary_config_is_a_config_error(tmp_path: Path) -> None:
    from uwfuse.config import load_config
    from uwfuse.errors import ConfigError

    p = tmp_path / "cfg.toml"
    p.write_bytes(b"\xff\xfe\x00garbage\x80\x81")
    with pytest.raises(ConfigError, match="cfg.toml: not valid TOML"):
        load_config(p)


@pytest.mark.parametrize(
    "text,pattern",
    [
        ("[input]\nmax_chunk_mib = 0\n", r"max_chunk_mib. = 0.0 is out of range: must be in \(0, "),
        ("[input]\nmax_image_mpx = inf\n", r"input\.max_image_mpx' = inf must be a finite number"),
        ("[input]\noutlier_factor = nan\n", r"outlier_factor. = nan must be a finite number"),
        ("[input]\nstamp_slack_s = -1.0\n", r"input\.stamp_slack_s' = -1.0 is out of range"),
    ],
)
def test_reader_caps_are_validated(tmp_path: Path, text: str, pattern: str) -> None:
    from uwfuse.config import load_config
    from uwfuse.errors import ConfigError

    p = tmp_path / "cfg.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=pattern):
        load_config(p)


def test_video_frame_size_is_checked_against_the_cap(tmp_path: Path) -> None:
    from uwfuse.errors import InputError
    from uwfuse.io.config import InputConfig
    from uwfuse.io.sources import open_source

    (tmp_path / "camera").mkdir()
    w = cv2.VideoWriter(str(tmp_path / "camera" / "v.avi"), cv2.VideoWriter_fourcc(*"MJPG"),
                        10.0, (96, 72), isColor=False)  # fmt: skip
    for i in range(3):
        w.write(np.full((72, 96), 40 * i, np.uint8))
    w.release()
    (tmp_path / "camera.yaml").write_text("fps: 10\nfx: 50\nfy: 50\ncx: 47.5\ncy: 35.5\n")
    assert len(open_source(tmp_path, InputConfig()).camera_times()) == 3
    src = open_source(tmp_path, InputConfig(max_image_mpx=0.005))
    with pytest.raises(InputError, match=r"v\.avi: image declares 96×72 px .* cap of 0\.005 Mpx"):
        src.camera_times()
