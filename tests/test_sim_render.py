"""The renderings agree with the ground truth: a marker on the surface lands where the true
pose projects it (camera), a bright target appears at its true range and bearing (sonar)."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from uwfuse.geometry import inv_T
from uwfuse.sim.config import SimConfig
from uwfuse.sim.mission import Scene, camera_times_ns, sonar_times_ns


def _cfg(**kw) -> SimConfig:
    cfg = SimConfig(duration_s=8.0, seed=3, **kw)
    return dataclasses.replace(cfg, camera=dataclasses.replace(cfg.camera, width=320, height=240))


@pytest.fixture(scope="module")
def scene() -> Scene:
    return Scene(_cfg())


@pytest.mark.parametrize("frame, offset_px", [(30, (0, 0)), (120, (70, -40)), (200, (-90, 60))])
def test_camera_marker_lands_at_projection(scene: Scene, frame: int, offset_px) -> None:
    cam = scene.camera
    t_ns = int(camera_times_ns(scene.cfg)[frame])
    T_wc = scene.path.T_world_body(scene.t_rel(t_ns)) @ cam.T_bs
    # choose a surface point seen near a pixel: cast that pixel's ray through the renderer
    u0 = np.array([[[cam.K[0, 2] + offset_px[0], cam.K[1, 2] + offset_px[1]]]])
    n = cv2.undistortPoints(u0, cam.K, cam.D).reshape(2)
    ray = np.array([n[0], n[1], 1.0])
    ray /= np.linalg.norm(ray)
    d = T_wc[:3, :3] @ ray
    t_hit = cam.raycast_coarse(T_wc[:3, 3], d[None, :])[0]
    p = T_wc[:3, 3] + t_hit * d
    scene.world.markers.clear()
    scene.world.add_marker(p[0], p[1], 0.04, 40.0)
    try:
        img = scene.render_camera(frame, t_ns)
    finally:
        scene.world.markers.clear()
    ref = scene.render_camera(frame, t_ns)
    # the point's own height at (x, y) is the surface: project the surface point independently
    pw = np.array([p[0], p[1], float(scene.world.height(np.array([p[0]]), np.array([p[1]]))[0])])
    T_cw = inv_T(T_wc)
    pc = T_cw[:3, :3] @ pw + T_cw[:3, 3]
    proj, _ = cv2.projectPoints(pc[None, :], np.zeros(3), np.zeros(3), cam.K, cam.D)
    proj = proj.reshape(2)
    diff = img.astype(float) - ref.astype(float)
    mask = diff > 40
    assert mask.sum() >= 3, "marker not visible"
    vv, uu = np.nonzero(mask)
    w = diff[mask]
    centroid = np.array([np.sum(uu * w) / w.sum(), np.sum(vv * w) / w.sum()])
    assert np.linalg.norm(centroid - proj) < 1.0, (centroid, proj)
    assert np.linalg.norm(centroid - u0.reshape(2)) < 1.5


@pytest.mark.parametrize(
    "ping, rng_m, bearing_deg", [(5, 18.0, 0.0), (20, 24.0, -12.0), (30, 20.0, 15.0)]
)
def test_sonar_target_at_true_range_and_bearing(scene: Scene, ping, rng_m, bearing_deg) -> None:
    son = scene.sonar
    t_ns = int(sonar_times_ns(scene.cfg)[ping])
    T_ws = scene.path.T_world_body(scene.t_rel(t_ns)) @ son.T_bs
    # a surface point in the beam's half-plane at about the wanted range
    r, _ = son._surface_samples(T_ws)
    b = int(np.argmin(np.abs(son.bearings - np.radians(bearing_deg))))
    j = int(np.argmin(np.abs(r[b] - rng_m)))
    u = son.u[j]
    a = T_ws[:3, :3] @ np.array([np.cos(son.bearings[b]), np.sin(son.bearings[b]), 0.0])
    xy = T_ws[:3, 3] + u * a
    # solve the surface point on this beam's half-plane exactly as an independent check
    N = -scene.world.sign * T_ws[:3, 2]
    w = 0.0
    for _ in range(20):
        p = T_ws[:3, 3] + u * a + w * N
        z = float(scene.world.height(np.array([p[0]]), np.array([p[1]]))[0])
        w = (z - (T_ws[:3, 3] + u * a)[2]) / N[2]
    p = T_ws[:3, 3] + u * a + w * N
    ps = inv_T(T_ws)[:3, :3] @ p + inv_T(T_ws)[:3, 3]
    r_true = float(np.linalg.norm(ps))
    b_true = float(np.arctan2(ps[1], ps[0]))
    del xy
    scene.world.markers.clear()
    scene.world.add_marker(p[0], p[1], 0.12, 60.0)
    try:
        hot = scene.render_sonar(ping, t_ns).astype(float)
    finally:
        scene.world.markers.clear()
    cold = scene.render_sonar(ping, t_ns).astype(float)
    diff = cv2.GaussianBlur(hot - cold, (0, 0), 1.5)
    i, k = np.unravel_index(np.argmax(diff), diff.shape)
    assert diff[i, k] > 20
    dr = son.ranges[1] - son.ranges[0]
    assert abs(son.ranges[i] - r_true) < 2.5 * dr, (son.ranges[i], r_true)
    assert abs(np.degrees(son.bearings[k] - b_true)) < 0.6, (son.bearings[k], b_true)


def test_same_seed_same_frames() -> None:
    a, b = Scene(_cfg()), Scene(_cfg())
    t = camera_times_ns(a.cfg)
    assert np.array_equal(a.render_camera(0, t[0]), b.render_camera(0, t[0]))
    s = sonar_times_ns(a.cfg)
    assert np.array_equal(a.render_sonar(0, s[0]), b.render_sonar(0, s[0]))


def test_timing_pings_not_synchronised() -> None:
    cfg = _cfg()
    c, s = camera_times_ns(cfg), sonar_times_ns(cfg)
    assert np.all(np.diff(c) > 0) and np.all(np.diff(s) > 0)
    period = np.diff(s) * 1e-9
    assert 0.067 <= period.min() and period.max() <= 1.0
    assert period.std() > 0  # jittered
    assert not np.isin(s, c).any()
