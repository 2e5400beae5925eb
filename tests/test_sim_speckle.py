"""Sonar speckle between pings: real pings from one pose share theirs; the simulator's
``speckle_model = "scene"`` does the same and carries it with the scene, the default
``"ping"`` draws it afresh for every ping."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.helpers.data import shared_data_path
from uwfuse.config import stage_config
from uwfuse.errors import ConfigError
from uwfuse.geometry import make_T, rot_z
from uwfuse.sim.config import SimConfig
from uwfuse.sim.mission import Scene, sonar_times_ns


def fine_correlation(a: np.ndarray, b: np.ndarray, sigma_px: float = 2.0) -> float:
    """Correlation of the two pings' fine texture (each minus its Gaussian blur of
    ``sigma_px``) over the cells where both hold an echo: the speckle they share."""
    a, b = a.astype(np.float32), b.astype(np.float32)
    m = (a > 5) & (b > 5)
    ha = a - cv2.GaussianBlur(a, (0, 0), sigma_px)
    hb = b - cv2.GaussianBlur(b, (0, 0), sigma_px)
    return float(np.corrcoef(ha[m], hb[m])[0, 1])


def test_real_pings_from_one_pose_share_their_speckle() -> None:
    """The three near-static Oculus pings (``../shared/data/oculus_pings``): their fine
    texture correlates strongly from ping to ping, against ≈ 0 for pings shifted by 20 range
    bins. Speckle is the interference of fixed scatterers, not a fresh draw."""
    f = shared_data_path("oculus_pings", "three_pings_polar_uint8.npy")
    p = np.load(f)
    pairs = [fine_correlation(p[i], p[j]) for i, j in ((0, 1), (1, 2), (0, 2))]
    print("Oculus ping-to-ping fine-texture correlation", np.round(pairs, 3))
    assert min(pairs) > 0.78
    assert abs(fine_correlation(p[0], np.roll(p[1], 20, axis=0))) < 0.05


def _scene(model: str, looks: float) -> Scene:
    cfg = SimConfig(duration_s=8.0, seed=3)
    cfg = cfg.replace(sonar={"speckle_model": model, "speckle_looks": looks})
    sc = Scene(cfg)
    sc.calibrate_sonar(int(sonar_times_ns(cfg)[0]))
    return sc


@pytest.fixture(scope="module")
def scenes() -> dict[str, Scene]:
    return {"ping": _scene("ping", 6.0), "scene": _scene("scene", 30.0)}


def _from_the_head_moved(sc: Scene, T_move: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ping 10's pose and that pose with the sonar head moved by ``T_move`` (4×4, in the sonar
    frame), each rendered with its own per-ping draw."""
    son = sc.sonar
    T = sc.path.T_world_body(sc.t_rel(int(sonar_times_ns(sc.cfg)[10])))
    T_moved = T @ son.T_bs @ T_move @ np.linalg.inv(son.T_bs)
    return son.render(T, np.random.default_rng(1)), son.render(T_moved, np.random.default_rng(2))


def test_scene_speckle_is_shared_by_pings_from_one_pose(scenes) -> None:
    """Two pings rendered from the same pose (their own per-ping draws): the fine texture
    correlates as the real pings' above with the scene's speckle and 30 looks on top, and
    hardly at all with the default per-ping speckle of 6 looks."""
    t = int(sonar_times_ns(scenes["ping"].cfg)[10])
    got = {}
    for name, sc in scenes.items():
        got[name] = fine_correlation(sc.render_sonar(10, t), sc.render_sonar(11, t))
    print("same pose, fine-texture correlation", {k: round(v, 3) for k, v in got.items()})
    assert got["scene"] > 0.78
    assert got["ping"] < 0.2


def test_scene_speckle_turns_with_the_scene(scenes) -> None:
    """A yaw of exactly three beams between two pings from one position: the second ping
    shifted back by three beams matches the first's fine texture (the scene's speckle came
    along), and the shift the other way does not; the per-ping speckle matches neither."""
    got = {}
    for name, sc in scenes.items():
        step = float(sc.sonar.bearings[1] - sc.sonar.bearings[0])
        # turned to starboard about the sonar head itself (no range changes)
        a, b = _from_the_head_moved(sc, make_T(rot_z(3 * step), np.zeros(3)))
        # a world point at bearing β is at β − 3 steps after the turn: 3 columns to port
        got[name] = [fine_correlation(a[:, 3:-3], np.roll(b, k, axis=1)[:, 3:-3]) for k in (3, -3)]
    print("yawed 3 beams, shifted back / the wrong way", got)
    assert got["scene"][0] > 0.7
    assert got["scene"][1] < 0.3
    assert max(got["ping"]) < 0.25


def test_scene_speckle_decorrelates_off_axis_as_the_sonar_moves(scenes) -> None:
    """The sonar moved 2 range bins (11 cm) along its centre beam: its pings shifted back by
    the two bins still share the centre beams' speckle (ranges there all change alike), but
    not the outer beams': across a 1° beam at bearing b the range difference changes by about
    11 cm · sin b · 1°, 0.6 mm ≈ 0.4 wavelengths at 18°."""
    got = {}
    for name, sc in scenes.items():
        son = sc.sonar
        a, b = _from_the_head_moved(sc, make_T(np.eye(3), np.array([2 * son.dr, 0.0, 0.0])))
        a, b = a[100:450], np.roll(b, 2, axis=0)[100:450]
        deg = np.abs(np.degrees(son.bearings))
        got[name] = [
            fine_correlation(a[:, (deg >= lo) & (deg < hi)], b[:, (deg >= lo) & (deg < hi)])
            for lo, hi in ((0, 3), (15, 22))
        ]
    print("moved 2 bins ahead, shifted back: centre / outer beams", got)
    assert got["scene"][0] > 0.6
    assert got["scene"][1] < 0.2
    assert got["ping"][0] < 0.2


def test_scatterers_are_unit_power_and_continuous() -> None:
    """The surface's complex scatterer texture: E|c|² ≈ 1 over the surface, and values 1 mm
    apart nearly equal at the 8 cm cell (no jump when the samples move a little)."""
    sc = Scene(SimConfig(duration_s=8.0, seed=3))
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 50, 20000).astype(np.float32)
    y = rng.uniform(-20, 20, 20000).astype(np.float32)
    re, im = sc.world.scatterers(x, y, 0.08)
    assert np.mean(re**2 + im**2) == pytest.approx(1.0, rel=0.1)
    re2, im2 = sc.world.scatterers(x + np.float32(0.001), y, 0.08)
    d = np.hypot(re2 - re, im2 - im)
    assert np.median(d) < 0.05


def test_scatterer_lattice_finer_than_the_samples_is_refused(tmp_path: Path) -> None:
    """A lattice under two surface samples (here 5 cm at 25 samples/m) and an unknown model
    are refused from the TOML, naming the key."""
    for text, key in (
        ('speckle_model = "scene"\nscene_speckle_cell_m = 0.05', "scene_speckle_cell_m"),
        ('speckle_model = "coherent"', "speckle_model"),
    ):
        f = tmp_path / "sim.toml"
        f.write_text(f"[sim.sonar]\n{text}\n")
        with pytest.raises(ConfigError, match=key):
            stage_config(f, "sim")
