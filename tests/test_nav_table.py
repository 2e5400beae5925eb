"""Issue 21's table: the vehicle's own navigation in the graph, on rendered simulated dives
(unaligned, start pose known) through ``uwfuse run`` with every sensor the simulator writes:
at 320×240, 60 s nominal, turns, dropouts and ``dvl_outages`` on seeds 0–2 and one 10-minute
nominal dive; at 640×480, the 60 s nominal dives again. Prints each run's final drift (% of the
path) with its final heading error, and the issue's checks.

About 45 minutes on two cores, so not in CI's runs:
``python -m pytest -q -m table -s``. ``UWFUSE_NAV_TABLE_DIR=DIR`` keeps the dives and runs in
DIR and reuses a run folder that has its ``metrics.json``; by default both are made afresh in
a temporary folder.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from tests.helpers.missions import kept_folder
from tests.helpers.nav_dive import DEPTH_SD
from tests.helpers.nav_table import (
    PAIR_NAV,
    SCENARIOS,
    cell,
    checks,
    dive_name,
    fused_over_ins,
    markdown,
    pair_below_singles,
    run_dive,
    simulated_dive,
)

pytestmark = pytest.mark.table

SEEDS = (0, 1, 2)
SIZE = "320x240"
WORKERS = 2
#: measured limits (strict: each must still miss)
IN_LOCK_XFAIL = (
    "in the DVL's lock the fused run and the INS share the DVL's +0.5 % scale and the gyro's "
    "drift, which no other sensor observes (the sonar reads 3-10 % short, the camera has no "
    "scale): the fused run is within 0.006-0.16 % of the path of the INS on both sides; 5 of "
    "12 dives miss (nominal s1, s2, turns s0, s2, dropouts s1: 1.04-2.17x)"
)
PAIR_XFAIL = (
    "the pair with depth and attitude is below both single sensors with them on 5 of 9 "
    "distinct dives; nominal s1 and s2 (sonar+depth+attitude 0.45 and 1.27 % against the "
    "pair's 1.91 and 1.55 %), turns s0 and s1 (camera+depth+attitude 2.33 and 1.54 % against "
    "2.64 and 2.15 %) miss"
)


@pytest.fixture(scope="module")
def show(pytestconfig):
    """Print past pytest's capture (the table is this module's output)."""
    capture = pytestconfig.pluginmanager.getplugin("capturemanager")

    def _show(text: str) -> None:
        with capture.global_and_fixture_disabled():
            print(text, flush=True)

    return _show


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> tuple[Path, bool]:
    """(folder of the dives and runs, whether finished runs are reused)."""
    return kept_folder(tmp_path_factory, "UWFUSE_NAV_TABLE_DIR", "nav_table")


def _table(root: tuple[Path, bool], dives, duration_s: float, show, size: str = SIZE) -> dict:
    path, keep = root
    table = {}
    for scenario, seed in dives:
        t0 = time.perf_counter()
        dive = simulated_dive(path, scenario, seed, duration_s, size, WORKERS)
        name = dive_name(scenario, seed, duration_s, size)
        table[name] = run_dive(dive, path / "runs" / name, WORKERS, keep=keep)
        show(f"{name}: simulated and run in {time.perf_counter() - t0:.0f} s")
    text = markdown(table) + "\n\n" + checks(table)
    (path / f"table_{int(duration_s)}s_{size}.md").write_text(text + "\n")
    show("\n" + text + "\n")
    return table


@pytest.fixture(scope="module")
def minute_dives(root, show) -> dict:
    """The 60 s table: {dive: {"rows": {run: row}, "seconds"}}."""
    return _table(root, [(sc, s) for sc in SCENARIOS for s in SEEDS], 60.0, show)


@pytest.fixture(scope="module")
def ten_minute_dive(root, show) -> dict:
    """The 10-minute nominal dive's table (seed 0)."""
    return _table(root, [("nominal", 0)], 600.0, show)


@pytest.fixture(scope="module")
def vga_nominal(root, show) -> dict:
    """The 60 s nominal dives at 640×480 (seeds 0–2)."""
    return _table(root, [("nominal", s) for s in SEEDS], 60.0, show, size="640x480")


@pytest.mark.xfail(strict=True, reason=IN_LOCK_XFAIL)
def test_fused_never_worse_than_the_ins_on_60s_dives(minute_dives):
    ratios = fused_over_ins(minute_dives)
    assert len(ratios) == 12
    assert max(ratios.values()) <= 1.0, ratios


def test_fused_better_than_the_ins_on_the_10_minute_dive(ten_minute_dive):
    (ratio,) = fused_over_ins(ten_minute_dive).values()
    assert ratio <= 1.0


def test_fused_halves_the_ins_drift_through_dvl_outages(minute_dives):
    ratios = {k: v for k, v in fused_over_ins(minute_dives).items() if k.startswith("dvl_")}
    assert len(ratios) == 3
    assert max(ratios.values()) <= 0.5, ratios


@pytest.mark.xfail(strict=True, reason=PAIR_XFAIL)
def test_pair_with_depth_and_attitude_below_either_sensor_with_them(minute_dives):
    below = pair_below_singles(minute_dives)
    assert len(below) == 12
    assert all(below.values()), below


def test_fused_depth_error_within_three_depth_sigmas(minute_dives, ten_minute_dive):
    dz = {k: r["rows"]["fused"]["dz_max_m"] for k, r in (minute_dives | ten_minute_dive).items()}
    assert max(dz.values()) <= 3 * DEPTH_SD, dz


def test_sonar_with_depth_and_attitude_depth_sigma_bounded_by_the_sensor(minute_dives):
    sz = {k: cell(r["rows"], "sonar+depth+attitude") for k, r in minute_dives.items()}
    values = np.array([x["sz_max_m"] for x in sz.values() if x is not None])
    assert len(values) == 12
    # at the sensor's σ (each node holds its own sample), not the 10⁵ m of sonar alone
    assert values.max() <= DEPTH_SD * 1.001
    sonar_alone = [cell(r["rows"], "sonar")["sz_max_m"] for r in minute_dives.values()]
    assert min(sonar_alone) > 1e3


def test_pair_with_depth_and_attitude_within_1_2_percent_at_640x480(vga_nominal):
    drift = {k: cell(r["rows"], PAIR_NAV)["drift_pct"] for k, r in vga_nominal.items()}
    assert len(drift) == 3
    assert max(drift.values()) <= 1.2, drift
