"""A synthetic run folder as uwfuse run writes it, and a parser of the report it makes."""

from __future__ import annotations

import json
from html.parser import HTMLParser
from pathlib import Path

import numpy as np

from uwfuse.evaluate import evaluate_run
from uwfuse.evaluate.associate import poses_se3
from uwfuse.evaluate.metrics import _rel
from uwfuse.geometry import matrix_to_rpy_batch
from uwfuse.io.estimates import (
    CameraEstimates,
    SonarEstimates,
    write_camera_estimates,
    write_sonar_estimates,
)
from uwfuse.io.trajectory import Trajectory, write_ground_truth, write_trajectory, write_tum


def survey(n: int, dt: float) -> Trajectory:
    """A known survey path: ``n`` poses ``dt`` s apart, 60 m forward while weaving ±15 m and
    bobbing 8 ± 3 m, headed along the path."""
    t = 1000.0 + np.arange(n) * dt
    s = (t - t[0]) / (t[-1] - t[0])
    p = np.stack([60 * s, 15 * np.sin(2 * np.pi * 2 * s), 8 + 3 * np.sin(2 * np.pi * s)], 1)
    d = np.gradient(p, axis=0)
    rpy = np.stack([0.02 * np.sin(t), 0.01 * np.cos(t), np.arctan2(d[:, 1], d[:, 0])], 1)
    return Trajectory(t, p, rpy)


def _walk_cov(n: int, q: np.ndarray) -> np.ndarray:
    k = np.arange(1, n + 1, dtype=float)
    return k[:, None, None] * np.diag(q)[None] + np.eye(6)[None] * 1e-10


def make_run_dir(
    root: Path, ground_truth: bool = True, baselines: bool = True, seed: int = 0
) -> Path:
    """A run folder as ``uwfuse run`` writes it, from a known survey path."""
    rng = np.random.default_rng(seed)
    run = root / "run"
    gt = survey(601, 0.1)  # camera frames at 10 Hz, 60 s
    n = len(gt)
    q = np.array([1e-6, 1e-6, 1e-5, 4e-4, 4e-4, 1e-4])
    walk = np.cumsum(rng.normal(size=(n, 3)) * 0.02, axis=0)
    fused = Trajectory(gt.t, gt.positions_xyz + walk, gt.orientations_rpy, _walk_cov(n, q))
    write_trajectory(run / "trajectory.csv", fused, run / "trajectory_cov.npy")
    write_tum(run / "trajectory.tum", fused)
    if baselines:
        ramp = np.linspace(0, 1, n)[:, None]
        sonar = Trajectory(gt.t, gt.positions_xyz + ramp * [3.0, -2.0, 0.5],
                           gt.orientations_rpy, _walk_cov(n, 2 * q))  # fmt: skip
        cam_cov = _walk_cov(n, 2 * q)
        cam_cov[300:] *= 5.0  # an outage makes the camera-only run less certain
        camera = Trajectory(gt.t, gt.positions_xyz * 1.04, gt.orientations_rpy, cam_cov)
        for name, tr in (("sonar", sonar), ("camera", camera)):
            d = run / "baselines" / name
            write_trajectory(d / "trajectory.csv", tr, d / "trajectory_cov.npy")
    if ground_truth:
        write_ground_truth(run / "ground_truth.csv", gt)

    # camera estimates: every frame pair; sonar at 5 Hz (every second frame)
    T = poses_se3(gt)
    rel = _rel(T[:-1], T[1:])
    u = rel[:, :3, 3] / np.linalg.norm(rel[:, :3, 3], axis=1)[:, None]
    u = u + rng.normal(size=u.shape) * 0.01
    drpy = matrix_to_rpy_batch(rel[:, :3, :3])
    inl_c = rng.integers(250, 600, n - 1)
    inl_c[200:260] = rng.integers(10, 150, 60)  # camera outage
    inl_c[230] = 0
    u[230] = np.nan
    drpy[230] = np.nan
    est_dir = run / "estimates"
    write_camera_estimates(
        est_dir / "camera_estimates.csv", CameraEstimates(gt.t[:-1], gt.t[1:], u, drpy, inl_c)
    )
    i = np.arange(0, n, 2)
    rs = _rel(T[i[:-1]], T[i[1:]])
    dxy = rs[:, :2, 3] + rng.normal(size=(len(i) - 1, 2)) * 0.005
    dyaw = np.arctan2(rs[:, 1, 0], rs[:, 0, 0])
    inl_s = rng.integers(220, 500, len(i) - 1)
    inl_s[150:180] = rng.integers(0, 120, 30)  # sonar outage
    dxy[inl_s == 0] = np.nan
    dyaw[inl_s == 0] = np.nan
    dxy[165] += [0.5, 0.0]  # a sonar blunder inside the outage
    write_sonar_estimates(
        est_dir / "sonar_estimates.csv", SonarEstimates(gt.t[i[:-1]], gt.t[i[1:]], dxy, dyaw, inl_s)
    )
    bl = {}
    if baselines:
        bl = {"sonar": sonar, "camera": camera}
    metrics = evaluate_run(fused, bl, gt if ground_truth else None)
    (run / "metrics.json").write_text(json.dumps(metrics, allow_nan=False), encoding="utf-8")
    manifest = {
        "tool": "uwfuse",
        "version": "0.1.0",
        "command": "uwfuse run mission.mcap -o run",
        "inputs": [{"path": "mission.mcap", "size_bytes": 123456, "sha256": "ab" * 32}],
        "config": {"fuse": {"noise": {"inlier_threshold": 200, "sonar_trans_var_max": 0.01}}},
        "stage_timings": {"estimate_s": 12.5, "fuse_s": 3.25, "evaluate_s": 0.4},
        "counts": {"camera_frames": n, "sonar_pings": len(i), "nodes": n},
        "warnings": ["camera: 60 pairs below 200 inliers (1000.0–1006.0 s)"],
    }
    (run / "manifest.json").write_text(json.dumps(manifest), encoding="utf-8")
    return run


class ReportParser(HTMLParser):
    def __init__(self):
        super().__init__()
        self.stack: list[str] = []
        self.imgs: list[dict] = []
        self.headings: list[str] = []
        self.external: list[str] = []
        self._in_h = False
        self.errors: list[str] = []

    VOID = {"meta", "img", "br", "hr", "link", "input"}

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a)
        for k in ("href", "src"):
            v = a.get(k, "")
            if v and not (v.startswith("#") or v.startswith("data:")):
                self.external.append(v)
        if tag in ("script", "link", "iframe"):
            self.external.append(tag)
        if tag in ("h1", "h2", "h3"):
            self._in_h = True
            self.headings.append("")
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if tag in ("h1", "h2", "h3"):
            self._in_h = False
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"unbalanced </{tag}> (open: {self.stack[-3:]})")
            return
        self.stack.pop()

    def handle_data(self, data):
        if self._in_h:
            self.headings[-1] += data


def parse_report(path: Path) -> ReportParser:
    p = ReportParser()
    p.feed(path.read_text(encoding="utf-8"))
    p.close()
    return p
