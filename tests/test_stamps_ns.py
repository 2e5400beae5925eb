"""Times are integer nanoseconds end to end: every file uwfuse writes carries the input
stamps to the ns, and reading them back gives the same integers (issue 23)."""

from __future__ import annotations

from decimal import Decimal

import numpy as np
import pytest

from uwfuse.errors import InputError
from uwfuse.io.estimates import (
    CameraEstimates,
    SonarEstimates,
    from_ns,
    read_camera_estimates,
    read_sonar_estimates,
    write_camera_estimates,
    write_sonar_estimates,
)
from uwfuse.io.stamps import ns_to_seconds_text, seconds_to_ns
from uwfuse.io.trajectory import (
    Trajectory,
    read_ground_truth,
    read_trajectory,
    read_tum,
    write_ground_truth,
    write_trajectory,
    write_tum,
)

#: camera frames at 30 fps from 1.7e9 s: ``…966666667`` is not a float's (0.24 µs grid)
T_NS = 1_700_000_000_000_000_000 + np.round(np.arange(8) * 1e9 / 30).astype(np.int64) + 1


def test_float_seconds_lose_these_stamps():
    """The premise: through float seconds these stamps move (what the ns path avoids)."""
    back = np.round(T_NS / 1e9 * 1e9).astype(np.int64)
    assert np.any(back != T_NS)
    assert np.max(np.abs(back - T_NS)) <= 256


@pytest.mark.parametrize(
    ("ns", "text"),
    [
        (1_700_000_000_966_666_667, "1700000000.966666667"),
        (0, "0.000000000"),
        (1, "0.000000001"),
        (-1, "-0.000000001"),
        (-1_500_000_000, "-1.500000000"),
        (9_200_000_000_000_000_000, "9200000000.000000000"),
    ],
)
def test_ns_text_is_exact_and_inverts(ns, text):
    assert ns_to_seconds_text(ns) == text
    assert seconds_to_ns(text) == ns
    assert Decimal(text) * 10**9 == ns


def _sonar() -> SonarEstimates:
    n = len(T_NS) - 1
    return SonarEstimates(
        dxy_m=np.full((n, 2), 0.1), dyaw_rad=np.zeros(n), inliers=np.full(n, 300),
        **from_ns(T_NS[:-1], T_NS[1:]),
    )  # fmt: skip


def _camera() -> CameraEstimates:
    n = len(T_NS) - 1
    u = np.tile([1.0, 0.0, 0.0], (n, 1))
    return CameraEstimates(
        u=u, drpy_rad=np.zeros((n, 3)), inliers=np.full(n, 300), **from_ns(T_NS[:-1], T_NS[1:])
    )


def test_estimates_csv_times_round_trip_to_the_ns(tmp_path):
    write_sonar_estimates(tmp_path / "s.csv", _sonar())
    write_camera_estimates(tmp_path / "c.csv", _camera())
    first = (tmp_path / "c.csv").read_text().splitlines()[1].split(",")[:2]
    assert first == [ns_to_seconds_text(T_NS[0]), ns_to_seconds_text(T_NS[1])]
    assert first[0] == "1700000000.000000001"
    for est in (
        read_sonar_estimates(tmp_path / "s.csv"),
        read_camera_estimates(tmp_path / "c.csv"),
    ):
        np.testing.assert_array_equal(est.t0_ns, T_NS[:-1])
        np.testing.assert_array_equal(est.t1_ns, T_NS[1:])
        np.testing.assert_array_equal(est.t0, T_NS[:-1] / 1e9)  # seconds for arithmetic


def test_estimates_reader_takes_old_and_long_decimals_exactly(tmp_path):
    """Files written before (``%.9f`` of a float) and by other front ends (more digits, an
    exponent) read as the decimals they hold, rounded half up to the ns."""
    p = tmp_path / "s.csv"
    p.write_text(
        "t0,t1,dx_m,dy_m,dyaw_deg,inliers\n"
        "1700000000.966666698,1700000001.0000000005,0.1,0,0,300\n"
        "1.7000000010e9,1700000001.1,0.1,0,0,300\n"
    )
    s = read_sonar_estimates(p)
    assert s.t0_ns.tolist() == [1_700_000_000_966_666_698, 1_700_000_001_000_000_000]
    assert s.t1_ns.tolist() == [1_700_000_001_000_000_001, 1_700_000_001_100_000_000]


def test_estimates_reader_orders_by_ns_not_by_float(tmp_path):
    """Two rows 100 ns apart are one float apart or none: the order check sees the ns."""
    p = tmp_path / "c.csv"
    rows = ["1700000000.000000100,1700000000.000000200", "1700000000.000000000,1700000000.1"]
    p.write_text(
        "t0,t1,ux,uy,uz,droll_deg,dpitch_deg,dyaw_deg,inliers\n"
        + "".join(f"{r},1,0,0,0,0,0,300\n" for r in rows)
    )
    with pytest.raises(InputError, match=r"line 3: t0 not increasing \(1700000000.000000000 after"):
        read_camera_estimates(p)


def _traj() -> Trajectory:
    n = len(T_NS)
    rpy = np.column_stack([np.zeros(n), np.zeros(n), np.linspace(0, 1, n)])
    cov = np.tile(np.diag([1e-4, 2e-4, 3e-4, 1.0, 2.0, 3.0]), (n, 1, 1))
    return Trajectory.from_ns(T_NS, np.cumsum(np.ones((n, 3)), axis=0), rpy, cov)


def test_trajectory_files_carry_the_stamps_to_the_ns(tmp_path):
    tr = _traj()
    write_trajectory(tmp_path / "trajectory.csv", tr, tmp_path / "trajectory_cov.npy")
    write_tum(tmp_path / "t.tum", tr)
    write_ground_truth(tmp_path / "gt.csv", tr)
    lines = (tmp_path / "trajectory.csv").read_text().splitlines()
    assert [ln.split(",")[0] for ln in lines[1:]] == [ns_to_seconds_text(t) for t in T_NS]
    for back in (
        read_trajectory(tmp_path / "trajectory.csv", tmp_path / "trajectory_cov.npy"),
        read_tum(tmp_path / "t.tum"),
        read_ground_truth(tmp_path / "gt.csv"),
    ):
        np.testing.assert_array_equal(back.t_ns, T_NS)
        np.testing.assert_allclose(back.positions_xyz, tr.positions_xyz, atol=1e-9)


def test_trajectory_mcap_round_trips_the_stamps(tmp_path):
    from uwfuse.io.trajectory_mcap import read_trajectory_mcap, write_trajectory_mcap

    tr = _traj()
    write_trajectory_mcap(tmp_path / "t.mcap", tr, ground_truth=tr)
    back = read_trajectory_mcap(tmp_path / "t.mcap")
    np.testing.assert_array_equal(back.t_ns, T_NS)
    gt = read_trajectory_mcap(tmp_path / "t.mcap", pose_topic="/uwfuse/ground_truth/pose")
    np.testing.assert_array_equal(gt.t_ns, T_NS)


def test_fused_nodes_are_the_camera_stamps():
    """``fuse`` puts one node per camera frame at that frame's stamp, to the ns."""
    from uwfuse.fuse import fuse_estimates

    res = fuse_estimates(_sonar(), _camera())
    np.testing.assert_array_equal(res.trajectory.t_ns, T_NS)
    # a sonar-only run without camera estimates: nodes at the sonar frames
    empty = CameraEstimates(
        u=np.zeros((0, 3)), drpy_rad=np.zeros((0, 3)), inliers=np.zeros(0, np.int64),
        **from_ns(np.zeros(0, np.int64), np.zeros(0, np.int64)),
    )  # fmt: skip
    res = fuse_estimates(_sonar(), empty, sensors=("sonar",))
    np.testing.assert_array_equal(res.trajectory.t_ns, T_NS)
