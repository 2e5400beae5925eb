"""The dropout scenario degrades the right sensor, and only during its windows; the
featureless scenario is weak for both sensors."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from uwfuse.sim.config import SimConfig
from uwfuse.sim.mission import Scene, camera_times_ns, sonar_times_ns
from uwfuse.sim.scenarios import outage_windows, scenario_record


def _cfg(scenario: str) -> SimConfig:
    cfg = SimConfig(duration_s=12.0, scenario=scenario, seed=1)
    return dataclasses.replace(cfg, camera=dataclasses.replace(cfg.camera, width=320, height=240))


def _corners(img: np.ndarray) -> int:
    p = cv2.goodFeaturesToTrack(img, 500, 0.01, 5, blockSize=7)
    # corners must be real texture: quality relative to a fixed absolute floor
    if p is None:
        return 0
    eig = cv2.cornerMinEigenVal(img, 7)
    return int(sum(eig[int(y), int(x)] > 2e-4 for x, y in p.reshape(-1, 2)))


def _sonar_texture(ping: np.ndarray) -> float:
    """Mean of the upper half of the grey levels (surface returns; noise-only pings are low)."""
    return float(np.mean(np.sort(ping.ravel())[ping.size // 2 :]))


def test_windows_alternate_like_fig8() -> None:
    w = outage_windows(_cfg("dropouts"))
    assert [x.sensor for x in w] == ["camera", "sonar", "camera", "sonar"]
    assert w[0].start_s == 2.0 and w[-1].end_s == 10.0
    rec = scenario_record(_cfg("dropouts"), w)
    assert rec["windows"][0]["start_s"] == 1_700_000_002.0
    assert outage_windows(_cfg("nominal")) == []


def test_dropouts_degrade_right_sensor_only_in_windows() -> None:
    cfg = _cfg("dropouts")
    sc = Scene(cfg)
    ct, st = camera_times_ns(cfg), sonar_times_ns(cfg)
    cam_stats, son_stats = [], []
    for i in range(0, len(ct), 6):
        img = sc.render_camera(i, ct[i])
        cam_stats.append((sc.t_rel(ct[i]), _corners(img), float(img.std())))
    for i in range(len(st)):
        son_stats.append((sc.t_rel(st[i]), _sonar_texture(sc.render_sonar(i, st[i]))))
    cam_stats, son_stats = np.array(cam_stats), np.array(son_stats)
    windows = outage_windows(cfg)

    def inside(t, sensor):
        # margin: the camera's auto-exposure settles over a few frames after a change
        return np.array(
            [any(w.sensor == sensor and w.start_s <= x < w.end_s for w in windows) for x in t]
        )

    def settled(t, sensor):
        return np.array(
            [all(abs(x - w.start_s) > 0.25 and abs(x - w.end_s) > 0.25 for w in windows) for x in t]
        )

    c_out = inside(cam_stats[:, 0], "camera") & settled(cam_stats[:, 0], "camera")
    c_ok = ~inside(cam_stats[:, 0], "camera") & settled(cam_stats[:, 0], "camera")
    assert c_out.sum() >= 5 and c_ok.sum() >= 10
    # camera: texture (corners) collapses inside its windows, stays outside them
    assert cam_stats[c_out, 1].max() < 0.2 * cam_stats[c_ok, 1].min(), cam_stats
    s_out = inside(son_stats[:, 0], "sonar")
    assert s_out.sum() >= 5 and (~s_out).sum() >= 10
    assert son_stats[s_out, 1].max() < son_stats[~s_out, 1].min() - 20, son_stats


def test_featureless_is_weak_for_both() -> None:
    nom, flat = Scene(_cfg("nominal")), Scene(_cfg("featureless"))
    t = camera_times_ns(nom.cfg)
    s = sonar_times_ns(nom.cfg)
    cn = np.median([_corners(nom.render_camera(i, t[i])) for i in range(0, 300, 30)])
    cf = np.median([_corners(flat.render_camera(i, t[i])) for i in range(0, 300, 30)])
    assert cf < 0.5 * cn, (cf, cn)

    # sonar: a flat lead gives a smooth fan (little structure beyond speckle)
    def structure(sc, i):
        p = cv2.GaussianBlur(sc.render_sonar(i, s[i]).astype(np.float32), (0, 0), 3)
        return float(np.std(cv2.Laplacian(p, cv2.CV_32F)))

    sn = np.median([structure(nom, i) for i in range(0, 40, 5)])
    sf = np.median([structure(flat, i) for i in range(0, 40, 5)])
    assert sf < 0.8 * sn, (sf, sn)
