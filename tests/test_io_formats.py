"""Public file formats: round trips, degree/radian boundary, row validation."""

from __future__ import annotations

import numpy as np
import pytest

from uwfuse.errors import InputError
from uwfuse.io.estimates import (
    SonarEstimates,
    read_camera_estimates,
    read_sonar_estimates,
    write_camera_estimates,
    write_sonar_estimates,
)
from uwfuse.io.trajectory import (
    TRAJECTORY_COLUMNS,
    Trajectory,
    read_trajectory,
    read_tum,
    write_trajectory,
    write_tum,
)

SONAR_HEADER = "t0,t1,dx_m,dy_m,dyaw_deg,inliers\n"
CAMERA_HEADER = "t0,t1,ux,uy,uz,droll_deg,dpitch_deg,dyaw_deg,inliers\n"


def test_sonar_degrees_in_file_radians_in_memory(tmp_path):
    p = tmp_path / "s.csv"
    p.write_text(SONAR_HEADER + "0.0,0.5,0.1,0.2,90,250\n0.5,1.0,,,,0\n")
    s = read_sonar_estimates(p)
    assert s.dyaw_rad[0] == pytest.approx(np.pi / 2)
    assert np.isnan(s.dxy_m[1]).all() and s.inliers[1] == 0
    write_sonar_estimates(tmp_path / "s2.csv", s)
    text = (tmp_path / "s2.csv").read_text().splitlines()
    assert text[1] == "0.000000000,0.500000000,0.100000,0.200000,90.000000,250"
    assert text[2] == "0.500000000,1.000000000,,,,0"


def test_camera_round_trip_and_renormalised_direction(tmp_path):
    p = tmp_path / "c.csv"
    p.write_text(CAMERA_HEADER + "1.0,1.0333,2,0,0,1.0,-2.0,180,300\n")
    c = read_camera_estimates(p)
    np.testing.assert_allclose(c.u[0], [1, 0, 0])
    np.testing.assert_allclose(c.drpy_rad[0], np.radians([1.0, -2.0, 180.0]))
    write_camera_estimates(tmp_path / "c2.csv", c)
    c2 = read_camera_estimates(tmp_path / "c2.csv")
    np.testing.assert_allclose(c2.drpy_rad, c.drpy_rad, atol=1e-8)
    np.testing.assert_allclose(c2.t1, c.t1)


def test_zero_inlier_rows_may_carry_motion(tmp_path):
    s = SonarEstimates(
        np.array([0.0]), np.array([1.0]), np.array([[0.3, 0.0]]), np.array([0.1]), np.array([0])
    )
    write_sonar_estimates(tmp_path / "s.csv", s)
    back = read_sonar_estimates(tmp_path / "s.csv")
    np.testing.assert_allclose(back.dxy_m, [[0.3, 0.0]])


@pytest.mark.parametrize(
    "body, message",
    [
        ("0,1,0.1,0,0,nan\n", "line 2: column inliers: nan is not finite"),
        ("0,1,0.1,0,inf,200\n", "line 2: column dyaw_deg: inf is not finite"),
        ("0,1,0.1,0,0,-3\n", "line 2: column inliers"),
        ("0,1,0.1,0,0,2.5\n", "line 2: column inliers"),
        ("1,1,0.1,0,0,200\n", "line 2: t1 ≤ t0"),
        ("0,1,0.1,0,0,200\n2,1.5,0.1,0,0,200\n", "line 3: t1 ≤ t0"),
        ("0,1,0.1,0,0,200\n0,1,0.1,0,0,200\n", "line 3: t0 not increasing"),
        ("0,1,,0,0,200\n", "line 2: column dx_m is empty but inliers = 200"),
        ("0,1,x,0,0,200\n", "line 2: column dx_m: not a number"),
        ("0,1,0.1\n", "line 2: 3 fields"),
    ],
)  # fmt: skip
def test_sonar_reader_names_the_bad_row(tmp_path, body, message):
    p = tmp_path / "sonar_estimates.csv"
    p.write_text(SONAR_HEADER + body)
    with pytest.raises(InputError) as e:
        read_sonar_estimates(p)
    assert message in str(e.value) and str(p) in str(e.value)


def _named_line(err: InputError) -> int:
    import re

    m = re.search(r": line (\d+): ", str(err))
    assert m, str(err)
    return int(m.group(1))


@pytest.mark.parametrize(
    "body, bad",
    [
        # a row check (t1 ≤ t0) and the check across rows (t0 not increasing), blank lines
        # before the bad row: both name its line in the file
        ("\n0,1,0.1,0,0,200\n\n\n2,1.5,0.1,0,0,200\n", "2,1.5,0.1,0,0,200"),
        ("\n0,1,0.1,0,0,200\n\n\n0,2,0.1,0,0,200\n", "0,2,0.1,0,0,200"),
        ("0,1,0.1,0,0,200\n  \n1,2,x,0,0,200\n", "1,2,x,0,0,200"),
    ],
)
def test_csv_errors_name_the_file_line_across_blank_lines(tmp_path, body, bad):
    p = tmp_path / "sonar_estimates.csv"
    p.write_text(SONAR_HEADER + body)
    with pytest.raises(InputError) as e:
        read_sonar_estimates(p)
    lines = p.read_text().split("\n")
    assert lines[_named_line(e.value) - 1] == bad


def test_camera_zero_direction_names_the_file_line(tmp_path):
    p = tmp_path / "camera_estimates.csv"
    p.write_text(CAMERA_HEADER + "0,1,1,0,0,0,0,0,50\n\n\n1,2,0,0,0,0,0,0,50\n")
    with pytest.raises(InputError, match="zero length") as e:
        read_camera_estimates(p)
    assert _named_line(e.value) == 5


def test_ground_truth_and_times_csv_name_the_file_line(tmp_path):
    import cv2

    from uwfuse.io.config import InputConfig
    from uwfuse.io.sources import open_source
    from uwfuse.io.trajectory import read_ground_truth

    gt = tmp_path / "ground_truth.csv"
    gt.write_text("t,x_m,y_m,z_m,roll_deg,pitch_deg,yaw_deg\n0,0,0,0,0,0,0\n\n\n1,0,nan,0,0,0,0\n")
    with pytest.raises(InputError, match="column y_m") as e:
        read_ground_truth(gt)
    assert _named_line(e.value) == 5
    cam = tmp_path / "mission" / "camera"
    cam.mkdir(parents=True)
    for name in ("a.png", "b.png", "c.png"):
        cv2.imwrite(str(cam / name), np.zeros((4, 4), np.uint8))
    (cam / "times.csv").write_text("file,t\na.png,1.0\n\nb.png,3.0\n\n\nc.png,2.0\n")
    src = open_source(tmp_path / "mission", InputConfig())
    np.testing.assert_array_equal(src.camera_times(), [10**9, 2 * 10**9, 3 * 10**9])
    (msg,) = src.warnings.items["reordered_timestamps"].values()
    assert ": line 7: time 2.000000000 s" in msg


def test_missing_column_and_missing_file(tmp_path):
    p = tmp_path / "c.csv"
    p.write_text("t0,t1,ux,uy,uz,droll_deg,dyaw_deg,inliers\n")
    with pytest.raises(InputError, match="missing column.*dpitch_deg"):
        read_camera_estimates(p)
    with pytest.raises(InputError, match="file not found"):
        read_camera_estimates(tmp_path / "nope.csv")
    (tmp_path / "e.csv").write_text("")
    with pytest.raises(InputError, match="empty file"):
        read_sonar_estimates(tmp_path / "e.csv")


def test_empty_table_reads_as_zero_rows(tmp_path):
    p = tmp_path / "c.csv"
    p.write_text(CAMERA_HEADER)
    assert len(read_camera_estimates(p)) == 0


def _traj(n=5):
    t = np.arange(n) * 0.5 + 100.0
    rpy = np.column_stack([np.linspace(0, 0.1, n), np.zeros(n), np.linspace(-3, 3, n)])
    cov = np.tile(np.diag([1e-4, 2e-4, 3e-4, 1.0, 2.0, 3.0]), (n, 1, 1))
    return Trajectory(t, np.cumsum(np.ones((n, 3)), axis=0), rpy, cov)


def test_trajectory_csv_columns_units_and_cov(tmp_path):
    tr = _traj()
    write_trajectory(tmp_path / "trajectory.csv", tr, tmp_path / "trajectory_cov.npy")
    lines = (tmp_path / "trajectory.csv").read_text().splitlines()
    assert lines[0] == ",".join(TRAJECTORY_COLUMNS)
    import pandas as pd

    df = pd.read_csv(tmp_path / "trajectory.csv")
    np.testing.assert_allclose(df["yaw_deg"], np.degrees(tr.orientations_rpy[:, 2]), atol=1e-6)
    np.testing.assert_allclose(df["sd_roll_deg"], np.degrees(np.sqrt(1e-4)), rtol=1e-6)
    # world position covariance: yaw = -3 rad rotates body x/y variances (1, 2)
    P = tr.position_cov_world[0]
    assert df["cov_xx"][0] == pytest.approx(P[0, 0], rel=1e-6)
    assert df["cov_zz"][0] == pytest.approx(3.0, rel=1e-6)
    back = read_trajectory(tmp_path / "trajectory.csv", tmp_path / "trajectory_cov.npy")
    np.testing.assert_allclose(back.orientations_rpy, tr.orientations_rpy, atol=1e-8)
    np.testing.assert_allclose(back.cov6, tr.cov6)
    assert lines[1].startswith("100.000000000,")


def test_tum_round_trip_and_evo_reads_it(tmp_path):
    tr = _traj()
    write_tum(tmp_path / "t.tum", tr)
    back = read_tum(tmp_path / "t.tum")
    np.testing.assert_allclose(back.orientations_rpy, tr.orientations_rpy, atol=1e-8)
    from evo.tools import file_interface

    evo_traj = file_interface.read_tum_trajectory_file(str(tmp_path / "t.tum"))
    np.testing.assert_allclose(evo_traj.positions_xyz, tr.positions_xyz, atol=1e-9)
    np.testing.assert_allclose(
        evo_traj.orientations_quat_wxyz, tr.orientations_quat_wxyz, atol=1e-8
    )


def test_atomic_outputs_get_ordinary_permissions_and_leave_no_temp(tmp_path):
    import os
    import stat

    from uwfuse.io.atomic import atomic_open

    p = tmp_path / "x.txt"
    with pytest.raises(RuntimeError):
        with atomic_open(p) as fh:
            fh.write("partial")
            raise RuntimeError("interrupted")
    assert not p.exists() and list(tmp_path.iterdir()) == []
    with atomic_open(p) as fh:
        fh.write("done")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask


def test_sonar_heave_columns_round_trip_and_are_optional(tmp_path):
    """The optional heave columns (m/m, m/m, deg/m in the file; rad/m in memory) survive a
    round trip; a failed pair writes them empty; a file without them reads as None."""
    s = SonarEstimates(
        np.array([0.0, 1.0]), np.array([1.0, 2.0]), np.array([[0.3, 0.01], [np.nan, np.nan]]),
        np.array([0.1, np.nan]), np.array([250, 0]),
        np.array([[-0.25, 0.01, np.radians(0.5)], [0.0, 0.0, 0.0]]),
    )  # fmt: skip
    write_sonar_estimates(tmp_path / "s.csv", s)
    lines = (tmp_path / "s.csv").read_text().splitlines()
    assert lines[0].endswith("inliers,heave_dx,heave_dy,heave_dyaw_deg")
    assert lines[1].endswith(",-0.250000,0.010000,0.500000") and lines[2].endswith(",0,,,")
    back = read_sonar_estimates(tmp_path / "s.csv")
    np.testing.assert_allclose(back.heave, [[-0.25, 0.01, np.radians(0.5)], [0, 0, 0]], atol=1e-9)
    plain = SonarEstimates(s.t0, s.t1, s.dxy_m, s.dyaw_rad, s.inliers)
    write_sonar_estimates(tmp_path / "p.csv", plain)
    assert read_sonar_estimates(tmp_path / "p.csv").heave is None
    assert "heave" not in (tmp_path / "p.csv").read_text()
