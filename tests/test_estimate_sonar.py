"""Sonar estimator against known rigid motions of sonar imagery: real ARIS fans (where
../shared holds them), seeded synthetic fans (always) and three near-static Oculus pings
(written by the test, and liboculus's where ../shared holds them)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from tests.helpers.oculus_pings import SOURCES as OCULUS_SOURCES
from tests.helpers.oculus_pings import recording as oculus_recording
from tests.helpers.sonar_scene import (
    ARIS_FRAMES,
    U0,
    V0,
    FanSource,
    S,
    fan_image,
    fan_sources,
    polar_from_scene,
    rot2d,
    sonar_moved,
)
from uwfuse.estimate.config import SonarConfig
from uwfuse.estimate.rigid2d import kabsch, ransac_rigid2d
from uwfuse.estimate.sonar import SonarEstimator, sensor_to_body_2d
from uwfuse.estimate.sonar_image import SonarPreprocessor
from uwfuse.geometry import make_T, rpy_to_matrix
from uwfuse.io.frames import SonarFrame, SonarGeometry


def _fan_geometry(T=None) -> SonarGeometry:
    return SonarGeometry(
        np.linspace(0.5, 5.6, 8),
        np.radians(np.linspace(-15, 15, 8)),
        np.eye(4) if T is None else T,
        cartesian_origin_px=(U0, V0),
        cartesian_m_per_px=S,
    )


MOTIONS = [(0.2, 0.05, 2.0), (-0.1, 0.15, -3.0), (0.3, -0.1, 1.0)]


@pytest.mark.parametrize("method", ["lk", "ecc"])
@pytest.mark.parametrize("src", fan_sources(range(ARIS_FRAMES), range(4)))
def test_fan_known_rigid_motions(src: FanSource, method: str) -> None:
    img = fan_image(src)
    est = SonarEstimator(SonarConfig(method=method))  # type: ignore[arg-type]
    g = _fan_geometry()
    for dx, dy, yaw_deg in MOTIONS:
        m = est.estimate_pair(
            SonarFrame(0, 0, img, g),
            SonarFrame(1, 10**8, sonar_moved(img, dx, dy, math.radians(yaw_deg)), g),
        )
        err = math.hypot(m.dx - dx, m.dy - dy) / math.hypot(dx, dy)
        yerr = abs(math.degrees(m.dyaw) - yaw_deg)
        print(f"{src} {method} ({dx}, {dy}, {yaw_deg}°): {100 * err:.2f} % yaw {yerr:.3f}°")
        assert err <= 0.01, (src, dx, dy, yaw_deg, m)
        assert yerr <= 0.2, (src, dx, dy, yaw_deg, m)
        assert m.inliers >= 200


@pytest.mark.parametrize("src", fan_sources([0], [0]))
def test_noise_pings_have_few_inliers(src: FanSource) -> None:
    img = fan_image(src)
    est = SonarEstimator(SonarConfig())
    g = _fan_geometry()
    rng = np.random.default_rng(1)
    good = est.estimate_pair(
        SonarFrame(0, 0, img, g), SonarFrame(1, 1, sonar_moved(img, 0.1, 0.0, 0.01), g)
    )
    counts = []
    for _ in range(4):
        n0 = (rng.random(img.shape) * 255 * (img > 0)).astype(np.uint8)
        n1 = (rng.random(img.shape) * 255 * (img > 0)).astype(np.uint8)
        counts.append(est.estimate_pair(SonarFrame(0, 0, n0, g), SonarFrame(1, 1, n1, g)).inliers)
    # 80 % signal, 20 % noise: fewer inliers than clean, more than pure noise
    mixed = cv2.addWeighted(sonar_moved(img, 0.1, 0.0, 0.01), 0.8, n1, 0.2, 0)
    half = est.estimate_pair(SonarFrame(0, 0, img, g), SonarFrame(1, 1, mixed, g)).inliers
    print(f"{src}: inliers clean", good.inliers, "half noise", half, "noise", counts)
    assert good.inliers > 300
    assert max(counts) < 0.05 * good.inliers
    assert max(counts) < half < good.inliers


@pytest.mark.parametrize("source", OCULUS_SOURCES)
def test_oculus_static_pings_near_zero(source: str) -> None:
    """Three pings from one place (written, and liboculus's where present): no motion."""
    a = oculus_recording(source).images
    g = SonarGeometry(
        0.002842 * np.arange(1, a.shape[1] + 1),
        np.radians(np.linspace(-30, 30, a.shape[2])),
        np.eye(4),
    )
    est = SonarEstimator(SonarConfig())
    for i in range(2):
        m = est.estimate_pair(SonarFrame(i, i, a[i], g), SonarFrame(i + 1, i + 1, a[i + 1], g))
        print("oculus", i, m)
        assert m.inliers > 200
        assert math.hypot(m.dx, m.dy) < 0.002  # 2 mm on a 2 m range
        assert abs(math.degrees(m.dyaw)) < 0.05


@pytest.mark.parametrize("src", fan_sources([3], [0]))
def test_polar_uneven_bins_and_extrinsic(src: FanSource) -> None:
    """Polar path: uneven range bins, 256 beams; a mount yawed 90° and shifted."""
    scene = cv2.GaussianBlur(fan_image(src), (0, 0), 0.7)
    ranges = 0.6 + 4.8 * np.linspace(0, 1, 600) ** 1.15  # uneven bins
    bearings = np.radians(np.linspace(-14, 14, 256))
    T = make_T(rpy_to_matrix(0.0, 0.0, math.radians(90.0)), np.array([1.0, 0.2, 0.0]))
    g = SonarGeometry(ranges, bearings, T)
    est = SonarEstimator(SonarConfig())
    dx, dy, yaw = 0.15, -0.05, math.radians(1.5)  # sonar motion in its own frame
    p0 = polar_from_scene(scene, ranges, bearings)
    p1 = polar_from_scene(sonar_moved(scene, dx, dy, yaw), ranges, bearings)
    m = est.estimate_pair(SonarFrame(0, 0, p0, g), SonarFrame(1, 1, p1, g))
    # expected body motion: B A B⁻¹ with the 90° mount
    A = np.eye(3)
    A[:2, :2], A[:2, 2] = rot2d(yaw), (dx, dy)
    B = np.eye(3)
    B[:2, :2], B[:2, 2] = rot2d(math.pi / 2), (1.0, 0.2)
    C = B @ A @ np.linalg.inv(B)
    print(f"{src} polar", m, "expected", C[0, 2], C[1, 2])
    assert math.hypot(m.dx - C[0, 2], m.dy - C[1, 2]) < 0.01 * math.hypot(C[0, 2], C[1, 2])
    assert abs(m.dyaw - yaw) < math.radians(0.2)


def test_sensor_to_body_signs() -> None:
    # points move backwards by 0.5 m: the sonar moved forwards 0.5 m
    dx, dy, dyaw = sensor_to_body_2d(np.eye(2), np.array([-0.5, 0.0]), np.eye(4))
    assert (dx, dy, dyaw) == pytest.approx((0.5, 0.0, 0.0))
    # points rotate by −5° about the sonar: the sonar yawed +5° (to starboard)
    dx, dy, dyaw = sensor_to_body_2d(rot2d(math.radians(-5)), np.zeros(2), np.eye(4))
    assert math.degrees(dyaw) == pytest.approx(5.0)
    # upside-down mount (roll 180°): sonar y is body −y, sonar yaw is body −yaw
    T = make_T(rpy_to_matrix(math.pi, 0.0, 0.0), np.zeros(3))
    dx, dy, dyaw = sensor_to_body_2d(rot2d(math.radians(-5)), np.array([0.0, -0.2]), T)
    assert math.degrees(dyaw) == pytest.approx(-5.0)
    assert dy == pytest.approx(-0.2 * math.cos(math.radians(5)), abs=0.02)


def test_kabsch_and_ransac_recover_rigid_motion() -> None:
    rng = np.random.default_rng(3)
    P = rng.uniform(-5, 5, (300, 2))
    R, t = rot2d(0.3), np.array([0.7, -0.2])
    Q = P @ R.T + t + rng.normal(0, 0.002, P.shape)
    Rk, tk = kabsch(P, Q)
    np.testing.assert_allclose(Rk, R, atol=1e-3)
    np.testing.assert_allclose(tk, t, atol=1e-3)
    Q[:120] = rng.uniform(-5, 5, (120, 2))  # 40 % outliers
    fit = ransac_rigid2d(P, Q, threshold=0.01, iterations=300, seed=0)
    assert fit.n_inliers == pytest.approx(180, abs=3)
    assert fit.angle == pytest.approx(0.3, abs=1e-3)
    assert not fit.inliers[:120].any() or fit.inliers[:120].sum() <= 2
    assert np.linalg.det(fit.R) == pytest.approx(1.0)
    # deterministic
    fit2 = ransac_rigid2d(P, Q, threshold=0.01, iterations=300, seed=0)
    np.testing.assert_array_equal(fit.R, fit2.R)


@pytest.mark.parametrize("src", fan_sources([0, 5], [0, 1]))
def test_motion_prior_helps_lk_through_a_fast_turn(src: FanSource) -> None:
    """A turn of 6–10° a ping (a slow ping rate on a turning vehicle) moves the far range by
    tens of pixels; LK started where the previous pair's motion puts the corners keeps more
    of them than LK started at no motion, and the yaw stays within 0.05°."""
    from uwfuse.estimate.sonar import SonarMotion

    img = fan_image(src)
    est = SonarEstimator(SonarConfig())
    g = _fan_geometry()
    for dx, yaw_deg in [(0.2, 6.0), (0.3, 10.0)]:
        f0 = SonarFrame(0, 0, img, g)
        f1 = SonarFrame(1, 10**8, sonar_moved(img, dx, 0.0, math.radians(yaw_deg)), g)
        cold = est.estimate_pair(f0, f1)
        # the previous ping pair, 15 % slower: the guess is close, not exact
        prior = SonarMotion(-(10**8), 0, 0.85 * dx, 0.0, math.radians(0.85 * yaw_deg), 300)
        warm = est.estimate_pair(f0, f1, prior=prior)
        print(f"{src} {yaw_deg}°: inliers {cold.inliers} cold, {warm.inliers} with the prior")
        assert warm.inliers > 1.1 * cold.inliers
        assert abs(math.degrees(warm.dyaw) - yaw_deg) <= 0.05
        assert abs(warm.dx - dx) <= 0.01 * dx + 0.003


@pytest.mark.parametrize("side", [-1, 1])
def test_heave_sensitivity_of_a_tilted_fan_under_a_ceiling(side: int) -> None:
    """Under a level ceiling H above the sonar, a body heave dz (down) moves a static echo at
    horizontal distance x out to sqrt(x² + 2 H dz) on the estimator's plane: the fan reads a
    step backwards of H/x per metre of heave. Over a floor (``side`` +1, the fan tilted down)
    the same heave brings the echoes nearer: a step forwards. The finite-difference
    sensitivity has both."""
    from uwfuse.estimate.sonar import heave_sensitivity

    H = 5.0
    rng = np.random.default_rng(0)
    x = rng.uniform(10.0, 25.0, 300)
    y = rng.uniform(-0.3, 0.3, 300) * x
    P = np.column_stack([x, y])
    # tilted 12° toward it (FRD: up is −z, so a positive pitch tilts the fan up)
    T = make_T(rpy_to_matrix(0.0, -side * math.radians(12.0), 0.0), np.zeros(3))
    jx, jy, jyaw = heave_sensitivity(P, P, side * H, T)
    expect = side * np.mean(H / np.hypot(x, y) * x / np.hypot(x, y))  # radial, projected on x
    print(f"heave sensitivity: dx {jx:.4f} m/m (expected ≈ {expect:.4f}), dy {jy:.4f}")
    assert jx == pytest.approx(expect, rel=0.1)
    assert abs(jy) < 0.02 and abs(jyaw) < 0.01


def test_despeckle_is_the_beam_width_across_beams_and_bins_along_range() -> None:
    """``speckle_beam_fwhm_deg`` is the beam width in degrees, whatever the beam spacing: a step
    edge comes out blurred by a Gaussian of that full width at half maximum across the beams
    and of σ = ``speckle_range_sigma_bins`` along range; negative values are refused."""
    from dataclasses import replace

    from uwfuse.config import from_mapping
    from uwfuse.errors import ConfigError

    def sd(edge: np.ndarray) -> float:  # σ of a blurred step edge, from its derivative
        d = np.diff(edge.astype(float))
        x = np.arange(len(d))
        m = (d * x).sum() / d.sum()
        return float(np.sqrt((d * (x - m) ** 2).sum() / d.sum()))

    ranges = np.linspace(1.0, 30.0, 201)
    cfg = replace(SonarConfig(), speckle_beam_fwhm_deg=1.0, speckle_range_sigma_bins=2.0)
    for spacing_deg in (0.1, 0.25):
        bearings = np.radians(spacing_deg * (np.arange(101) - 50))
        g = SonarGeometry(ranges, bearings, np.eye(4))
        img = np.zeros((201, 101), np.uint8)
        img[:, 50:] = 255
        across = SonarPreprocessor(cfg).despeckle(img, g)[100]
        fwhm_deg = sd(across) * 2.0 * math.sqrt(2.0 * math.log(2.0)) * spacing_deg
        assert fwhm_deg == pytest.approx(1.0, rel=0.05)
        img = np.zeros((201, 101), np.uint8)
        img[100:] = 255
        assert sd(SonarPreprocessor(cfg).despeckle(img, g)[:, 50]) == pytest.approx(2.0, rel=0.05)
    with pytest.raises(ConfigError, match="speckle_beam_fwhm_deg"):
        from_mapping(SonarConfig, {"speckle_beam_fwhm_deg": -1.0}, "estimate.sonar")
