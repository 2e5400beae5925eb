"""Keyframe sonar pairs: the CSV's keyframe column, the chain ``fuse`` keeps, and the fused
trajectory on an exactly known constant-twist motion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uwfuse.errors import InputError
from uwfuse.fuse import fuse_estimates
from uwfuse.fuse.config import FuseConfig
from uwfuse.fuse.keyframes import keyframe_chain, sonar_spans
from uwfuse.fuse.measurements import compute_measurements
from uwfuse.io.estimates import (
    CameraEstimates,
    SonarEstimates,
    read_sonar_estimates,
    write_sonar_estimates,
)

V, W = 0.5, 0.2  # forward speed m/s, yaw rate rad/s


def _arc(dt: np.ndarray) -> np.ndarray:
    """(M, 3) body motion (dx, dy m, dyaw rad) of the constant twist over ``dt`` s."""
    a = W * dt
    return np.column_stack([V / W * np.sin(a), V / W * (1 - np.cos(a)), a])


def _star(ping_t: np.ndarray, kf_every: int) -> SonarEstimates:
    """Keyframe rows: every ping against the keyframe (every ``kf_every``-th ping) before it."""
    i = np.arange(1, len(ping_t))
    k = ((i - 1) // kf_every) * kf_every
    t0, t1 = ping_t[k], ping_t[i]
    d = _arc(t1 - t0)
    n = len(i)
    return SonarEstimates(t0, t1, d[:, :2], d[:, 2], np.full(n, 500), keyframe=np.ones(n, bool))


def _camera(t: np.ndarray) -> CameraEstimates:
    d = _arc(np.diff(t))
    u = np.column_stack([d[:, :2], np.zeros(len(d))])
    u /= np.linalg.norm(u, axis=1)[:, None]
    rpy = np.column_stack([np.zeros((len(d), 2)), d[:, 2]])
    return CameraEstimates(t[:-1], t[1:], u, rpy, np.full(len(d), 500))


PINGS = 0.01 + 0.18 * np.arange(17)


def test_keyframe_column_round_trips_and_only_it_lets_t0_repeat(tmp_path) -> None:
    son = _star(PINGS, 3)
    p = tmp_path / "sonar_estimates.csv"
    write_sonar_estimates(p, son)
    assert p.read_text().splitlines()[0].endswith(",keyframe")
    back = read_sonar_estimates(p)
    assert back.keyframe is not None and back.keyframe.all()
    np.testing.assert_allclose(back.t0, son.t0, atol=1e-9)
    np.testing.assert_allclose(back.dxy_m, son.dxy_m, atol=1e-6)
    lines = p.read_text().splitlines()
    no_col = [ln.rsplit(",", 1)[0] for ln in lines]
    (tmp_path / "a.csv").write_text("\n".join(no_col) + "\n")
    with pytest.raises(InputError, match="line 3: t0 not increasing"):
        read_sonar_estimates(tmp_path / "a.csv")
    (tmp_path / "b.csv").write_text("\n".join([lines[0], lines[1], lines[2][:-1] + "2"]) + "\n")
    with pytest.raises(InputError, match="line 3: column keyframe: 2.0 is not 0 or 1"):
        read_sonar_estimates(tmp_path / "b.csv")


def test_chain_keeps_each_keyframes_last_pair_and_names_other_overlaps() -> None:
    son = _star(PINGS, 3)
    c = keyframe_chain(son)
    np.testing.assert_allclose(c.t0, PINGS[0:-1:3])
    np.testing.assert_allclose(c.t1, np.append(PINGS[3:-1:3], PINGS[-1]))
    assert (c.t0[1:] == c.t1[:-1]).all()
    bad = _star(PINGS, 3)
    t1 = bad.t1.copy()
    t1[2] = PINGS[4]  # keyframe 0's last row (row 3) ends after keyframe 3's (row 6) begins
    with pytest.raises(InputError, match=r"row 6: .* before row 3 ends .*keyframe = 1 that share"):
        keyframe_chain(SonarEstimates(bad.t0, t1, bad.dxy_m, bad.dyaw_rad, bad.inliers,
                                      keyframe=bad.keyframe))  # fmt: skip


def _final_error(res, t_end: float) -> float:
    p = res.trajectory.positions_xyz[-1]
    truth = _arc(np.array([t_end - res.trajectory.t[0]]))[0]
    return float(math.hypot(p[0] - truth[0], p[1] - truth[1]))


def test_keyframe_chain_fuses_to_the_truth_with_one_factor_per_kept_pair() -> None:
    cam_t = np.arange(0.0, 3.0 + 1e-9, 1 / 30)
    son, cam = _star(PINGS, 3), _camera(cam_t)
    cfg = FuseConfig()
    meas = compute_measurements(son, cam, cfg, in_graph=("camera", "sonar"))
    spans = meas.sonar_spans
    assert spans is not None and len(spans.nodes) == len(keyframe_chain(son))
    assert (spans.nodes[1:, 0] == spans.nodes[:-1, 1]).all()  # a chain on the camera nodes
    # each span's motion is its pair's, carried to the nodes' times at its own twist
    a, b = spans.nodes[0]
    # (at the node times the graph uses: the frames' stamps, whole ns)
    np.testing.assert_allclose(
        spans.delta[0], _arc(np.array([meas.t[b] - meas.t[a]]))[0], rtol=1e-9
    )
    for sensors in (("sonar", "camera"), ("sonar",), ("camera",)):
        res = fuse_estimates(son, cam, cfg, sensors=sensors)
        err = _final_error(res, cam_t[-1])
        print(sensors, f"final error {err * 1000:.2f} mm over {V * 3:.1f} m")
        assert err < 0.01, sensors
        assert np.isfinite(res.trajectory.cov6).all()
    # in the fused graph, one sonar factor per kept pair where they span (plus the ones
    # outside: before the first ping, after the last)
    res = fuse_estimates(son, cam, cfg)
    outside = (~spans.covered(len(cam_t) - 1)).sum()
    assert res.factors == 1 + (len(cam_t) - 1) + len(spans.nodes) + outside


def test_sonar_only_keyframe_run_is_the_chain_as_consecutive_pairs() -> None:
    son = _star(PINGS, 4)
    empty = CameraEstimates(*(np.zeros(0),) * 2, np.zeros((0, 3)), np.zeros((0, 3)),
                            np.zeros(0, np.int64))  # fmt: skip
    chain = keyframe_chain(son)
    plain = SonarEstimates(chain.t0, chain.t1, chain.dxy_m, chain.dyaw_rad, chain.inliers)
    a = fuse_estimates(son, empty, sensors=("sonar",)).trajectory
    b = fuse_estimates(plain, empty, sensors=("sonar",)).trajectory
    np.testing.assert_allclose(a.t, b.t)
    np.testing.assert_allclose(a.positions_xyz, b.positions_xyz, atol=1e-9)
    np.testing.assert_allclose(a.cov6, b.cov6, rtol=1e-6, atol=1e-6)


def test_spans_take_out_the_heave_over_their_span() -> None:
    son = _star(PINGS, 3)
    son = SonarEstimates(son.t0, son.t1, son.dxy_m, son.dyaw_rad, son.inliers,
                         np.tile([-0.3, 0.0, 0.0], (len(son), 1)), son.keyframe)  # fmt: skip
    chain = keyframe_chain(son)
    t = np.arange(0.0, 3.0 + 1e-9, 1 / 30)
    dz = np.full(len(t) - 1, 0.001)
    with_h = sonar_spans(chain, t, dz, FuseConfig().noise)
    without = sonar_spans(chain, t, np.zeros(len(t) - 1), FuseConfig().noise)
    n = with_h.nodes[:, 1] - with_h.nodes[:, 0]
    np.testing.assert_allclose(with_h.delta[:, 0] - without.delta[:, 0], 0.3 * 0.001 * n)
