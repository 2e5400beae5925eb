"""Bad estimate CSVs never crash, hang or leave partial output (issue: bad input, faults)."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uwfuse.cli.main import cli
from uwfuse.errors import InputError
from uwfuse.fuse import fuse_estimates
from uwfuse.fuse.synthetic import constant_motion, survey_mission
from uwfuse.io.estimates import (
    read_camera_estimates,
    read_sonar_estimates,
    write_camera_estimates,
    write_sonar_estimates,
)

SONAR, CAMERA = survey_mission(40, seed=5)


@pytest.fixture(scope="module")
def valid_bytes(tmp_path_factory):
    d = tmp_path_factory.mktemp("valid")
    write_sonar_estimates(d / "sonar_estimates.csv", SONAR)
    write_camera_estimates(d / "camera_estimates.csv", CAMERA)
    return (d / "sonar_estimates.csv").read_bytes(), (d / "camera_estimates.csv").read_bytes()


def _mutate(data: bytes, cut: int, flips: list[tuple[int, int]]) -> bytes:
    b = bytearray(data[: max(0, min(cut, len(data)))])
    for pos, val in flips:
        if b:
            b[pos % len(b)] = val
    return bytes(b)


mutations = st.tuples(
    st.integers(min_value=0, max_value=10_000),
    st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 255)), max_size=6),
)


@settings(
    max_examples=150, deadline=2000, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(m=mutations, which=st.sampled_from(["sonar", "camera"]))
def test_readers_raise_only_input_error(tmp_path, valid_bytes, m, which):
    data = valid_bytes[0] if which == "sonar" else valid_bytes[1]
    p = tmp_path / f"{which}.csv"
    p.write_bytes(_mutate(data, *m))
    reader = read_sonar_estimates if which == "sonar" else read_camera_estimates
    try:
        est = reader(p)
    except InputError:
        return
    # what was accepted is well-formed
    assert np.all(est.t1 > est.t0) and np.all(est.inliers >= 0)
    assert np.all(np.diff(est.t0) > 0)


@settings(
    max_examples=40, deadline=20_000, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(m=mutations, which=st.sampled_from(["sonar", "camera"]))
def test_fuse_on_corrupt_csv_exits_cleanly_without_partial_output(tmp_path, valid_bytes, m, which):
    d = tmp_path / "est"
    d.mkdir(exist_ok=True)
    (d / "sonar_estimates.csv").write_bytes(valid_bytes[0])
    (d / "camera_estimates.csv").write_bytes(valid_bytes[1])
    target = d / f"{which}_estimates.csv"
    target.write_bytes(_mutate(target.read_bytes(), *m))
    out = tmp_path / "out" / "trajectory.csv"
    r = CliRunner().invoke(cli, ["fuse", str(d), "-o", str(out), "--overwrite"])
    assert r.exit_code in (0, 1), r.output
    if r.exit_code == 1:
        assert r.stderr.startswith("uwfuse: error: ") and "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    leftovers = [p.name for p in (tmp_path / "out").glob(".*")] if out.parent.exists() else []
    assert leftovers == []  # no temporary files left behind
    if r.exit_code == 0:
        import pandas as pd

        df = pd.read_csv(out)
        assert len(df) >= 1 and np.isfinite(df[["x_m", "y_m", "z_m"]].to_numpy()).all()


def test_zero_inliers_everywhere_still_gives_a_trajectory_with_maximal_variances():
    k = 20
    sonar, camera = constant_motion(np.zeros(k, int), np.zeros(k, int))
    res = fuse_estimates(sonar, camera)
    P = res.trajectory.position_cov_world
    # no robust sonar ever: the camera has no scale (rotation only), the sonar factor carries
    # the motion at its maximum variance
    np.testing.assert_allclose(np.diff(P[:, 0, 0]), 0.01, rtol=0.02)
    np.testing.assert_allclose(res.trajectory.positions_xyz[-1, 0], k * 0.1, rtol=1e-6)
    assert res.counts["sonar_below_threshold"] == k and res.counts["camera_below_threshold"] == k


def test_all_pairs_failed_still_gives_a_trajectory(tmp_path):
    k = 5
    sonar, camera = constant_motion(np.zeros(k, int), np.zeros(k, int),
                                    sonar_failed=np.ones(k, bool))  # fmt: skip
    camera = type(camera)(camera.t0, camera.t1, np.full((k, 3), np.nan),
                          np.full((k, 3), np.nan), np.zeros(k, int))  # fmt: skip
    res = fuse_estimates(sonar, camera)
    np.testing.assert_allclose(res.trajectory.positions_xyz, 0.0, atol=1e-9)
    assert np.isfinite(res.trajectory.cov6).all()


def test_a_single_pair_gives_two_nodes_and_no_pairs_is_a_clean_error(tmp_path):
    sonar, camera = constant_motion(np.array([300]), np.array([300]))
    res = fuse_estimates(sonar, camera)
    assert len(res.trajectory) == 2
    d = tmp_path / "est"
    write_sonar_estimates(d / "sonar_estimates.csv", sonar)
    (d / "camera_estimates.csv").write_text(
        "t0,t1,ux,uy,uz,droll_deg,dpitch_deg,dyaw_deg,inliers\n"
    )
    (d / "sonar_estimates.csv").write_text("t0,t1,dx_m,dy_m,dyaw_deg,inliers\n")
    r = CliRunner().invoke(cli, ["fuse", str(d), "-o", str(tmp_path / "t.csv")])
    assert r.exit_code == 1 and "nothing to fuse" in r.stderr
    assert not (tmp_path / "t.csv").exists()
