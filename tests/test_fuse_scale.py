"""Marginals at mission length and under rescaled variances (paper Sec. V's failure mode)."""

from __future__ import annotations

import dataclasses

import gtsam
import numpy as np
import pytest

from uwfuse.fuse import fuse_estimates
from uwfuse.fuse.config import FuseConfig, NoiseConfig
from uwfuse.fuse.covariance import run_with_stack
from uwfuse.fuse.graph import build_graph, optimize
from uwfuse.fuse.measurements import compute_measurements
from uwfuse.fuse.synthetic import survey_mission


def scaled_config(scale: float) -> FuseConfig:
    """Every variance of the paper (noise endpoints, prior) multiplied by ``scale``; the
    camera's across-track variance is Eq. 13's (``camera_direction_sd_deg = 0``), since the
    direction's error ``(|t| · tan σ)²`` is no variance a scale reaches."""
    cfg = FuseConfig()
    n = cfg.noise
    noise = dataclasses.replace(
        n,
        camera_direction_sd_deg=0.0,
        sonar_trans_var_max=n.sonar_trans_var_max * scale,
        sonar_trans_var_min=n.sonar_trans_var_min * scale,
        sonar_rot_var_max=n.sonar_rot_var_max * scale,
        sonar_rot_var_min=n.sonar_rot_var_min * scale,
        camera_trans_mult_max=n.camera_trans_mult_max * scale,
        camera_trans_mult_min=n.camera_trans_mult_min * scale,
        camera_rot_var_max=n.camera_rot_var_max * scale,
        camera_rot_var_min=n.camera_rot_var_min * scale,
        unobserved_var=n.unobserved_var * scale,
    )
    prior = dataclasses.replace(
        cfg.prior, rot_var=cfg.prior.rot_var * scale, trans_var=cfg.prior.trans_var * scale
    )
    return dataclasses.replace(cfg, noise=noise, prior=prior)


def _check_cov(cov: np.ndarray) -> None:
    assert np.isfinite(cov).all()
    d = np.diagonal(cov, axis1=1, axis2=2)
    assert np.all(d > 0)
    np.testing.assert_allclose(cov, np.swapaxes(cov, 1, 2), rtol=1e-6, atol=1e-12)


@pytest.mark.slow
def test_long_chain_50k_marginals_finite_where_cholesky_fails():
    sonar, camera = survey_mission(50_000, seed=1)
    res = fuse_estimates(sonar, camera)
    cov = res.trajectory.cov6
    assert cov.shape == (50_001, 6, 6)
    _check_cov(cov)
    P = res.trajectory.position_cov_world
    assert P[-1, 0, 0] > P[25_000, 0, 0] > P[1, 0, 0]
    print(f"50k nodes: {res.seconds}")

    # GTSAM's default (Cholesky) Marginals on the same graph: the failure we avoid
    cfg = FuseConfig()
    meas = compute_measurements(sonar, camera, cfg)

    def default_marginals():
        built = build_graph(meas, cfg)
        values, _ = optimize(built, cfg)
        try:
            m = gtsam.Marginals(built.graph, values)
            m.marginalCovariance(gtsam.symbol("x", 50_000))
        except RuntimeError as e:
            return str(e)
        return None

    err = run_with_stack(default_marginals, 1024)
    assert err is not None and "Indeterminate linear system" in err


@pytest.fixture(scope="module")
def survey_10k():
    """A 10k-node survey and its covariances under the unscaled variances (one fusion for
    every scale below)."""
    sonar, camera = survey_mission(10_000, seed=2)
    return sonar, camera, fuse_estimates(sonar, camera, scaled_config(1.0)).trajectory.cov6


@pytest.mark.parametrize("scale", [1e-3, 1e-2, 1e-1, 1e1, 1e2, 1e3])
def test_marginals_under_variances_scaled_1e3_either_way(scale, survey_10k):
    sonar, camera, base = survey_10k
    res = fuse_estimates(sonar, camera, scaled_config(scale))
    _check_cov(res.trajectory.cov6)
    # same optimum, covariance scales with the variances
    for node in (1, 5_000, 10_000):
        np.testing.assert_allclose(
            np.diag(res.trajectory.cov6[node]), scale * np.diag(base[node]), rtol=2e-2
        )


STACK_SCRIPT = """
import dataclasses, sys
from uwfuse.fuse import fuse_estimates
from uwfuse.fuse.config import FuseConfig
from uwfuse.fuse.synthetic import survey_mission
n, stack, marginals, solver = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4]
cfg = FuseConfig()
if marginals == "bayes_tree":  # see the test's note
    iso = dataclasses.replace(cfg.noise, camera_direction_sd_deg=0.0)
    cfg = dataclasses.replace(cfg, noise=iso)
opt = dataclasses.replace(cfg.optimizer, stack_mib=stack, marginals=marginals, linear_solver=solver)
res = fuse_estimates(*survey_mission(n, seed=3), dataclasses.replace(cfg, optimizer=opt))
import numpy as np
assert np.isfinite(res.trajectory.cov6).all()
print("OK", len(res.trajectory))
"""


@pytest.mark.slow
@pytest.mark.parametrize(
    "stack_mib, marginals, solver, ok",
    [
        (8, "bayes_tree", "MULTIFRONTAL_CHOLESKY", False),  # GTSAM's recursion overflows 8 MiB
        (1024, "bayes_tree", "MULTIFRONTAL_CHOLESKY", True),  # our large-stack thread
        (1024, "chain", "SEQUENTIAL_CHOLESKY", True),  # the defaults
    ],
)
def test_250k_nodes_need_and_get_the_large_stack(stack_mib, marginals, solver, ok):
    """GTSAM's recursive elimination needs more than 8 MiB of stack at 250k nodes; our thread
    gives it. The Bayes-tree route runs with the paper's isotropic camera variance: with the
    default anisotropic one (1e-7 m² across a direction, 1e6 on unobserved axes) GTSAM's
    ``marginalCovariance`` reports an indeterminate system, which the default chain route
    does not."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    p = subprocess.run(
        [sys.executable, "-c", STACK_SCRIPT, "250000", str(stack_mib), marginals, solver],
        capture_output=True, text=True, cwd=root, env={"PYTHONPATH": str(root)},
    )  # fmt: skip
    if ok:
        assert p.returncode == 0 and "OK 250001" in p.stdout, p.stderr[-2000:]
    else:
        assert p.returncode < 0  # killed by SIGSEGV: the failure the large stack avoids


@pytest.mark.parametrize("n", [3, 2_000])
@pytest.mark.parametrize("direction_sd_deg", [0.0, 1.0], ids=["isotropic", "anisotropic"])
def test_chain_marginals_equal_gtsam_bayes_tree_marginals(n, direction_sd_deg):
    """Both QR routes give the same marginals. With the paper's isotropic camera translation
    variance, every entry within 1e-8 of the node's largest. The default's anisotropic one
    (across the direction ~1e-7 m², against 1e6 on the axes nothing observes) conditions the
    unobserved axes worse: there the two differ by ~1e-6 of the largest entry (a z variance
    of ~1e6 m² where no sensor sees z); so entries are compared as correlations, on the axes
    with a variance below 100 (m², rad²): within 1e-5."""
    sonar, camera = survey_mission(n, seed=4)
    cfg = FuseConfig(noise=NoiseConfig(camera_direction_sd_deg=direction_sd_deg))
    chain = fuse_estimates(sonar, camera, cfg).trajectory.cov6
    tree_opt = dataclasses.replace(cfg.optimizer, marginals="bayes_tree")
    cfg = dataclasses.replace(cfg, optimizer=tree_opt)
    tree = fuse_estimates(sonar, camera, cfg).trajectory.cov6
    if direction_sd_deg == 0.0:
        scale = np.abs(tree).max(axis=(1, 2))[:, None, None]
        np.testing.assert_allclose(chain / scale, tree / scale, atol=1e-8)
        return
    var = np.einsum("nii->ni", tree)
    sd = np.sqrt(var)
    seen = (var < 100.0)[:, :, None] & (var < 100.0)[:, None, :]
    corr_diff = np.abs(chain - tree) / (sd[:, :, None] * sd[:, None, :])
    assert seen.mean() > 0.25
    assert corr_diff[seen].max() < 1e-5
