"""Ground-truth accuracy of `uwfuse estimate` on a simulated nominal mission (slow).

Prints the per-pair error medians. Targets (issue 4): camera rotation ≤ 0.1°, direction
≤ 3°, sonar translation ≤ 3 % of the step, sonar yaw ≤ 0.2°.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.sim_eval import sim_errors, summary
from uwfuse.estimate.config import EstimateConfig
from uwfuse.estimate.pipeline import run_estimate


@pytest.fixture(scope="module")
def nominal(tmp_path_factory) -> Path:
    from uwfuse.sim.config import SimConfig
    from uwfuse.sim.mission import simulate

    out = tmp_path_factory.mktemp("nominal")
    simulate(SimConfig(duration_s=20.0), out, formats=("folder",))
    return out


def _errors(mission: Path, tmp: Path) -> dict[str, np.ndarray]:
    """Estimate the mission and return its per-pair errors (printed)."""
    run_estimate(mission, tmp / "est", EstimateConfig(), workers=2)
    errs = sim_errors(mission, tmp / "est")
    print("\n" + summary(errs))
    return errs


@pytest.fixture(scope="module")
def nominal_errors(nominal: Path, tmp_path_factory) -> dict[str, np.ndarray]:
    return _errors(nominal, tmp_path_factory.mktemp("est"))


@pytest.mark.slow
def test_nominal_camera_and_sonar_yaw(nominal_errors: dict[str, np.ndarray]) -> None:
    e = nominal_errors
    assert np.median(e["camera_rot_err_deg"]) <= 0.1
    assert np.median(e["camera_dir_err_deg"]) <= 3.0
    # no rotation bias: forward-translation flow must not leak into pitch (measured −0.009°)
    assert np.abs(e["camera_rpy_signed_err_deg"].mean(axis=0)).max() <= 0.03
    assert np.median(e["sonar_yaw_err_deg"]) <= 0.2
    assert e["camera_ok_frac"][0] > 0.95 and e["sonar_ok_frac"][0] > 0.9


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="sonar translation: median 10.4 % of the step on the 640×480 nominal mission "
    "(12.9 % on the bundled 256-bin sample), surge underestimated by ≈8 % on average: "
    "a tilted forward-looking sonar sees the vehicle's pitch changes (≈0.3° per ping) "
    "at clearance h as a surge of h·δθ, and the level-surface projection's height comes "
    "from each ping's leading edge (the nearest keel)",
)
def test_nominal_sonar_translation(nominal_errors: dict[str, np.ndarray]) -> None:
    assert np.median(nominal_errors["sonar_trans_err_frac"]) <= 0.03


def test_sim_mcap_and_folder_readers_agree(tmp_path: Path) -> None:
    """Both readers yield the same frames, times and sensor descriptions for one mission."""
    from uwfuse.io.sources import open_source
    from uwfuse.sim.config import SimConfig
    from uwfuse.sim.mission import simulate

    cfg = SimConfig(duration_s=0.5)
    cfg = cfg.replace(camera={"width": 160, "height": 120})
    simulate(cfg, tmp_path, formats=("mcap", "folder"))
    a = open_source(tmp_path, EstimateConfig())
    b = open_source(tmp_path / "mission.mcap", EstimateConfig())
    ca, cb = list(a.iter_camera()), list(b.iter_camera())
    assert len(ca) == len(cb) == 15
    for fa, fb in zip(ca, cb, strict=True):
        assert fa.t_ns == fb.t_ns
        np.testing.assert_array_equal(fa.image, fb.image)
    sa, sb = list(a.iter_sonar()), list(b.iter_sonar())
    assert len(sa) == len(sb) > 0
    for fa, fb in zip(sa, sb, strict=True):
        assert fa.t_ns == fb.t_ns
        np.testing.assert_array_equal(fa.image, fb.image)
        np.testing.assert_allclose(fa.geometry.ranges_m, fb.geometry.ranges_m, rtol=1e-6)
        np.testing.assert_allclose(fa.geometry.bearings_rad, fb.geometry.bearings_rad, atol=1e-6)
        np.testing.assert_allclose(fa.geometry.T_body_sensor, fb.geometry.T_body_sensor)
        assert fa.geometry.vertical_aperture_rad == pytest.approx(fb.geometry.vertical_aperture_rad)
    np.testing.assert_allclose(a.camera_info().K, b.camera_info().K)
    np.testing.assert_allclose(a.camera_info().D, b.camera_info().D)
    np.testing.assert_allclose(a.camera_info().T_body_sensor, b.camera_info().T_body_sensor)
    ga, gb = a.ground_truth(), b.ground_truth()
    # ground_truth.csv is read as float seconds (uwfuse.io.trajectory): ~0.2 µs at epoch times
    np.testing.assert_allclose(ga.t_ns, gb.t_ns, rtol=0, atol=1000)
    np.testing.assert_allclose(ga.positions_xyz, gb.positions_xyz, atol=1e-9)
