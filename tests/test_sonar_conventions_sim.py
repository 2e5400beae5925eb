"""Both ProjectedSonarImage beam conventions against the simulator's truth.

A short simulated dive with a turn and sideslip is rewritten here by a writer of this test's
own (mcap_ros2's writer, the schema text the simulator registered, no uwfuse writer code): its
sonar pings (1) as written, (2) with its 12° tilt moved from the mount into the beam
directions' elevation (current convention: X forward, Z down) and a level mount, (3) in the
older Z-forward convention (0, −sin b, cos b), as sonar_image_proc reads it. ``estimate`` on
each must give sonar dy and dyaw of the true sign; the Z-forward directions with +Y to
starboard (what the reader before this fix assumed) come out mirrored.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.helpers.sim_eval import relative_truth
from uwfuse.geometry import matrix_to_rpy_batch
from uwfuse.io.estimates import read_sonar_estimates
from uwfuse.io.trajectory import read_ground_truth

REPO = Path(__file__).resolve().parents[1]
SONAR_TOPIC = "/sonar/image"


def _rewrite(src: Path, dst: Path, variant: str) -> Path:
    """``src`` without its camera, the sonar pings' beam directions rewritten as ``variant``."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from mcap_ros2.writer import Writer

    with open(src, "rb") as fh, open(dst, "wb") as out:
        r = make_reader(fh, decoder_factories=[DecoderFactory()])
        w = Writer(out)
        schemas: dict[str, object] = {}
        for m in r.iter_metadata():
            d = dict(m.metadata)
            if m.name == "uwfuse.sonar" and variant == "tilt_in_beams":
                T = np.asarray(yaml.safe_load(d["T_body_sensor"]), dtype=float)
                T[:3, :3] = np.eye(3)  # a level mount: the tilt is in the beams
                d["T_body_sensor"] = str(T.tolist())
            w.add_metadata(m.name, d)
        for schema, channel, message, msg in r.iter_decoded_messages():
            if channel.topic.startswith("/camera"):
                continue
            if schema.name not in schemas:
                schemas[schema.name] = w.register_msgdef(schema.name, schema.data.decode())
            if channel.topic == SONAR_TOPIC:
                b = np.arctan2(
                    [d.y for d in msg.beam_directions], [d.x for d in msg.beam_directions]
                )
                if variant == "tilt_in_beams":  # the simulated fan looks 12° up at the ice
                    ce, se = math.cos(math.radians(12.0)), math.sin(math.radians(12.0))
                    dirs = [(ce * math.cos(a), math.sin(a), -se * math.cos(a)) for a in b]
                elif variant == "z_forward":
                    dirs = [(0.0, -math.sin(a), math.cos(a)) for a in b]
                elif variant == "z_forward_y_starboard":  # what the reader used to assume
                    dirs = [(0.0, math.sin(a), math.cos(a)) for a in b]
                else:
                    dirs = [(math.cos(a), math.sin(a), 0.0) for a in b]
                msg = {
                    "header": msg.header,
                    "ping_info": msg.ping_info,
                    "beam_directions": [dict(zip("xyz", v, strict=True)) for v in dirs],
                    "ranges": list(msg.ranges),
                    "image": msg.image,
                }
            w.write_message(
                channel.topic,
                schemas[schema.name],
                msg,
                log_time=message.log_time,
                publish_time=message.publish_time,
            )
        w.finish()
    return dst


def _estimate(mcap: Path, out: Path, *config: str) -> Path:
    cmd = [sys.executable, "-m", "uwfuse.cli.main", "estimate", str(mcap), "-o", str(out), "-q"]
    if config:
        cfg = out.with_suffix(".toml")
        cfg.write_text("[input]\n" + "\n".join(config) + "\n")
        cmd += ["--config", str(cfg)]
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return out / "sonar_estimates.csv"


#: a short leg, a 60° turn to starboard over 5 s and a sway of up to 0.4 m/s both ways
SIM = """[sim.vehicle]
leg_duration_s = 1.5
turn_angle_deg = 60.0
turn_duration_s = 5.0
sway_amplitude_mps = 0.4
"""


@pytest.fixture(scope="module")
def dive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("turn")
    (d / "sim.toml").write_text(SIM)
    cmd = [
        sys.executable, "-m", "uwfuse.cli.main", "simulate", str(d / "sim"), "--duration", "8",
        "--format", "mcap", "--camera-size", "160x120", "--config", str(d / "sim.toml"), "-q",
    ]  # fmt: skip
    subprocess.run(cmd, cwd=REPO, check=True, timeout=600)
    return d / "sim"


def _signed(est_csv: Path, gt_csv: Path) -> tuple[np.ndarray, np.ndarray]:
    """(estimated, true) (dy m, dyaw rad) of each estimated pair."""
    son = read_sonar_estimates(est_csv)
    ok = son.inliers > 0
    T = relative_truth(read_ground_truth(gt_csv), son.t0[ok], son.t1[ok])
    est = np.column_stack([son.dxy_m[ok, 1], son.dyaw_rad[ok]])
    true = np.column_stack([T[:, 1, 3], matrix_to_rpy_batch(T[:, :3, :3])[:, 2]])
    return est, true


@pytest.mark.slow
def test_dy_and_dyaw_signs_against_the_truth_in_both_conventions(dive: Path) -> None:
    gt = dive / "ground_truth.csv"
    runs = {}
    for variant in ("as_written", "tilt_in_beams", "z_forward", "z_forward_y_starboard"):
        mcap = _rewrite(dive / "mission.mcap", dive / f"{variant}.mcap", variant)
        runs[variant] = _signed(_estimate(mcap, dive / variant), gt)
    est, true = runs["as_written"]
    assert len(est) >= 40
    turning = np.abs(true[:, 1]) > math.radians(0.5)
    sway = np.abs(true[:, 0]) > 0.02
    # to starboard (dyaw > 0), and sideways both ways
    assert turning.sum() >= 15 and np.all(true[turning, 1] > 0), turning.sum()
    assert (true[sway, 0] > 0).sum() >= 10 and (true[sway, 0] < 0).sum() >= 5
    for variant, (e, t) in runs.items():
        np.testing.assert_allclose(t, true)  # the same pairs
        yaw_ok = np.mean(np.sign(e[turning, 1]) == np.sign(t[turning, 1]))
        dy_ok = np.mean(np.sign(e[sway, 0]) == np.sign(t[sway, 0]))
        err = np.degrees(np.median(np.abs(e[:, 1] - t[:, 1])))
        print(f"{variant}: dyaw sign right {yaw_ok:.0%}, dy sign right {dy_ok:.0%}, "
              f"median |dyaw error| {err:.3f}°")  # fmt: skip
        if variant == "z_forward_y_starboard":  # port and starboard swapped: mirrored
            assert yaw_ok <= 0.1 and dy_ok <= 0.2
            np.testing.assert_allclose(e[:, 1], -est[:, 1], atol=5e-3)  # not bit-symmetric
            continue
        assert yaw_ok >= 0.95 and dy_ok >= 0.9, variant
        assert err < 0.2, variant
        # the same motions as the pings as written (bearings equal to ~1e-15 rad)
        np.testing.assert_allclose(e, est, atol=1e-3, err_msg=variant)
