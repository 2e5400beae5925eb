"""Cross-check of uwfuse.evaluate against evo: its Python API at test time on trajectories
the tests make (no stored files: these run in any clone), and its own stored results on
KITTI 00 (real data from ../shared, skipped without it)."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from uwfuse.evaluate import associate, ate, rpe
from uwfuse.evaluate.associate import from_poses, matching_time_indices
from uwfuse.evaluate.metrics import rpe_errors, statistics
from uwfuse.io.kitti import kitti_to_frd, read_kitti_poses, read_kitti_times
from uwfuse.io.trajectory import read_tum

evo_metrics = pytest.importorskip("evo.core.metrics", reason="evo not installed")
from evo.core import sync  # noqa: E402
from evo.tools import file_interface  # noqa: E402

STAT_KEYS = ("rmse", "mean", "median", "std", "min", "max", "sse")


@pytest.fixture(scope="module")
def kitti(shared_data):
    data = shared_data("trajectories", "KITTI_00_gt.txt").parent
    t = read_kitti_times(data / "KITTI_00_gt_times.txt")
    gt = read_kitti_poses(data / "KITTI_00_gt.txt")
    est = read_kitti_poses(data / "KITTI_00_ORB.txt")
    return (
        from_poses(t, kitti_to_frd(est)),
        from_poses(t, kitti_to_frd(gt)),
        file_interface.read_kitti_poses_file(str(data / "KITTI_00_ORB.txt")),
        file_interface.read_kitti_poses_file(str(data / "KITTI_00_gt.txt")),
    )


def _zip_stats(shared_data, name: str) -> dict:
    with zipfile.ZipFile(shared_data("trajectories", "res_files", name)) as z:
        return json.loads(z.read("stats.json"))


def _close(ours: dict, theirs: dict, keys=STAT_KEYS, rtol=1e-5, atol=1e-7):
    for k in keys:
        assert ours[k] == pytest.approx(float(theirs[k]), rel=rtol, abs=atol), k


def test_ape_se3_matches_stored_evo_result(kitti, shared_data):
    est, gt, _, _ = kitti
    ours = ate(est, gt, align_se3=True)["translation_m"]
    stored = _zip_stats(shared_data, "orb_ape.zip")
    _close(ours, stored)
    # the numbers quoted in the data README
    assert ours["rmse"] == pytest.approx(1.30345, abs=5e-6)
    assert ours["mean"] == pytest.approx(1.15700, abs=5e-6)
    assert ours["median"] == pytest.approx(1.06562, abs=5e-6)
    assert ours["max"] == pytest.approx(3.58795, abs=5e-6)


def _survey_poses(n: int) -> np.ndarray:
    """(n, 4, 4) body → world poses of a made-up survey: ~1.2 km of lawnmower legs with
    turns, climbs and banking, 1 s apart."""
    from scipy.spatial.transform import Rotation

    t = np.arange(n, dtype=float)
    yaw = 0.9 * np.sin(2 * np.pi * t / 400.0) + np.pi * (np.floor(t / 250.0) % 2)
    speed = 1.0 + 0.3 * np.sin(2 * np.pi * t / 97.0)
    p = np.zeros((n, 3))
    p[1:, 0] = np.cumsum(speed[1:] * np.cos(yaw[1:]))
    p[1:, 1] = np.cumsum(speed[1:] * np.sin(yaw[1:]))
    p[:, 2] = 20.0 + 5.0 * np.sin(2 * np.pi * t / 300.0)
    roll = 0.1 * np.sin(2 * np.pi * t / 50.0)
    pitch = 0.05 * np.cos(2 * np.pi * t / 70.0)
    R = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll])).as_matrix()
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3], T[:, :3, 3] = R, p
    return T


def _drifted(T: np.ndarray, seed: int) -> np.ndarray:
    """``T`` as an odometry front end would see it: each step's motion with seeded noise
    (0.5 % scale, 0.05° / step heading), chained from a start moved and turned off ``T[0]``."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    steps = np.linalg.inv(T[:-1]) @ T[1:]
    noise = np.tile(np.eye(4), (len(steps), 1, 1))
    noise[:, :3, :3] = Rotation.from_rotvec(rng.normal(0, np.radians(0.05), (len(steps), 3))
                                            ).as_matrix()  # fmt: skip
    steps = steps @ noise
    steps[:, :3, 3] *= 1.0 + rng.normal(0.0, 0.005, (len(steps), 1))
    out = np.empty_like(T)
    out[0] = T[0].copy()
    out[0, :3, 3] += [5.0, -3.0, 1.0]
    out[0, :3, :3] = Rotation.from_euler("z", 0.2).as_matrix() @ T[0, :3, :3]
    for k, s in enumerate(steps):
        out[k + 1] = out[k] @ s
    return out


@pytest.fixture(scope="module")
def survey():
    """Ground truth and a drifting estimate made here (no stored files): ours and evo's
    objects of the same poses and stamps."""
    from evo.core.trajectory import PosePath3D

    gt_T = _survey_poses(1500)
    est_T = _drifted(gt_T, seed=1)
    t = 1.7e9 + np.arange(len(gt_T), dtype=float)
    return (
        from_poses(t, est_T),
        from_poses(t, gt_T),
        PosePath3D(poses_se3=list(est_T)),
        PosePath3D(poses_se3=list(gt_T)),
    )


def test_ape_matches_evo_api_aligned_and_unaligned(survey):
    est, gt, evo_est, evo_ref = survey
    assert ate(est, gt, align_se3=False)["translation_m"]["rmse"] > 5.0  # a real error
    for aligned in (True, False):
        e = evo_est.__class__(poses_se3=evo_est.poses_se3)  # copy: align() works in place
        if aligned:
            e.align(evo_ref)
        m = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
        m.process_data((evo_ref, e))
        _close(ate(est, gt, align_se3=aligned)["translation_m"], m.get_all_statistics())
        m = evo_metrics.APE(evo_metrics.PoseRelation.rotation_angle_deg)
        m.process_data((evo_ref, e))
        _close(ate(est, gt, align_se3=aligned)["rotation_deg"], m.get_all_statistics(), rtol=1e-4)


@pytest.mark.parametrize("delta", [1.0, 10.0, 100.0])
@pytest.mark.parametrize("pairs_from", ["estimate", "reference"])
def test_rpe_distance_matches_evo_api(survey, delta, pairs_from):
    est, gt, evo_est, evo_ref = survey
    ours = rpe(est, gt, delta, "m", pairs_from=pairs_from)
    for rel, key, rtol in (
        (evo_metrics.PoseRelation.translation_part, "translation_m", 1e-5),
        (evo_metrics.PoseRelation.rotation_angle_deg, "rotation_deg", 1e-4),
    ):
        m = evo_metrics.RPE(
            rel, delta, evo_metrics.Unit.meters, pairs_from_reference=pairs_from == "reference"
        )
        m.process_data((evo_ref, evo_est))
        assert ours["n_pairs"] == len(m.error) > 5
        _close(ours[key], m.get_all_statistics(), rtol=rtol, atol=2e-6)


def test_rpe_matches_stored_2018_evo_result(kitti, shared_data):
    """evo's stored orb_rpe.zip (2018) was made before evo started its path pairs at pose 0:
    then the first pair began at the first pose 10 m along. Rebuild those pairs and compare."""
    est, gt, _, _ = kitti
    stored = _zip_stats(shared_data, "orb_rpe.zip")
    steps = np.linalg.norm(np.diff(est.positions_xyz, axis=0), axis=1)
    ids, acc = [], 0.0
    for k, s in enumerate(steps, start=1):
        acc += s
        if acc >= 10.0:
            ids.append(k)
            acc = 0.0
    pairs = np.array(list(zip(ids, ids[1:], strict=False)))
    e_t, _ = rpe_errors(est, gt, pairs)
    ours = statistics(e_t)
    _close(ours, stored)
    assert ours["rmse"] == pytest.approx(0.22626, abs=5e-6)
    assert ours["mean"] == pytest.approx(0.16902, abs=5e-6)
    # and today's evo pairing (first pair starts at pose 0) gives one pair more
    assert rpe(est, gt, 10.0, "m", pairs_from="estimate")["n_pairs"] == len(pairs) + 1


def _tum_pair(tmp_path):
    """A 100 Hz ground truth and a jittered ~30 Hz drifting estimate with gaps, written as
    TUM files by uwfuse (what a user hands evo): their paths."""
    from uwfuse.io.trajectory import write_tum

    rng = np.random.default_rng(7)
    T = _survey_poses(1500)
    t_gt = 1.7e9 + np.arange(1500) * 0.01  # the survey, slowed to 100 Hz: 15 s
    keep = np.arange(2, 1498, 3)
    keep = keep[(keep < 600) | (keep > 700)]  # a gap in the estimate
    t_est = t_gt[keep] + rng.uniform(-0.012, 0.012, len(keep))  # some beyond max_dt
    est_T = _drifted(T, seed=3)[keep]
    has_gt = (np.arange(1500) < 1000) | (np.arange(1500) > 1100)  # a gap in the truth
    write_tum(tmp_path / "gt.tum", from_poses(t_gt[has_gt], T[has_gt]))
    write_tum(tmp_path / "est.tum", from_poses(t_est, est_T))
    return tmp_path / "gt.tum", tmp_path / "est.tum"


def test_tum_association_ape_rpe_match_evo(tmp_path):
    gt_p, est_p = _tum_pair(tmp_path)
    gt, est = read_tum(gt_p), read_tum(est_p)
    e, g = associate(est, gt, max_dt=0.01)
    ref_e = file_interface.read_tum_trajectory_file(str(gt_p))
    est_e = file_interface.read_tum_trajectory_file(str(est_p))
    ref_e, est_e = sync.associate_trajectories(ref_e, est_e, max_diff=0.01)
    assert len(e) == est_e.num_poses and 200 < len(e) < len(est) - 20  # some too far to match
    np.testing.assert_allclose(e.t, est_e.timestamps, atol=1e-9)
    np.testing.assert_allclose(g.t, ref_e.timestamps, atol=1e-9)

    for aligned in (False, True):
        x = est_e.__class__(
            timestamps=est_e.timestamps.copy(), poses_se3=[p.copy() for p in est_e.poses_se3]
        )
        if aligned:
            x.align(ref_e)
        m = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
        m.process_data((ref_e, x))
        _close(ate(e, g, align_se3=aligned)["translation_m"], m.get_all_statistics())

    m = evo_metrics.RPE(evo_metrics.PoseRelation.translation_part, 0.1, evo_metrics.Unit.meters)
    m.process_data((ref_e, est_e))
    _close(rpe(e, g, 0.1, "m", pairs_from="estimate")["translation_m"], m.get_all_statistics())


def test_matching_time_indices_equals_evo_on_random_stamps():
    rng = np.random.default_rng(5)
    s1 = np.sort(rng.uniform(0, 10, 300))
    s2 = np.sort(rng.uniform(-1, 11, 500))
    for max_dt in (0.005, 0.02, 0.2):
        a1, a2 = matching_time_indices(s1, s2, max_dt, offset_2=0.01)
        b1, b2 = sync.matching_time_indices(s1, s2, max_dt, offset_2=0.01)
        np.testing.assert_array_equal(a1, b1)
        np.testing.assert_array_equal(a2, b2)
        assert len(a1) > 0
