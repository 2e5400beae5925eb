"""A tiny simulated dive for fault tests, and the files estimate writes."""

from __future__ import annotations

from pathlib import Path

from uwfuse.io.nav_inputs import ATTITUDE_FILE, DEPTH_FILE, DVL_FILE, INS_FILE

OUTPUTS = ("sonar_estimates.csv", "camera_estimates.csv", "manifest.json")
#: what estimate adds where the input has navigation samples (a simulated dive does)
NAV_OUTPUTS = (DEPTH_FILE, ATTITUDE_FILE, DVL_FILE, INS_FILE)


def tiny_mission(out: Path, duration_s: float = 1.0, seed: int = 3) -> Path:
    """A tiny simulated dive (96×72 camera, 64×128 sonar) in MCAP and folder form."""
    from uwfuse.sim.config import SimConfig
    from uwfuse.sim.mission import simulate

    cfg = SimConfig(duration_s=duration_s, seed=seed).replace(
        camera={"width": 96, "height": 72}, sonar={"n_beams": 64, "n_ranges": 128}
    )
    simulate(cfg, out, formats=("mcap", "folder"))
    return out


def kept_folder(tmp_path_factory, env_var: str, name: str) -> tuple[Path, bool]:
    """(folder for a slow test's dives and runs, whether they are kept): the folder the
    environment variable ``env_var`` names (kept, finished runs reused), else a fresh
    temporary one called ``name``."""
    import os

    keep = os.environ.get(env_var)
    path = Path(keep) if keep else tmp_path_factory.mktemp(name)
    path.mkdir(parents=True, exist_ok=True)
    return path, bool(keep)
