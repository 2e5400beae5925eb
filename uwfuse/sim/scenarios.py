"""Scenarios: what changes between ``nominal``, ``dropouts``, ``featureless`` and ``turns``.

- ``nominal``: lawnmower survey under ridged ice, both sensors good.
- ``dropouts``: the nominal mission with alternating outages as in the paper's Fig. 8: the
  mission is cut into ``dropout_windows`` equal windows: both good, camera out, sonar out,
  camera out, sonar out, …, the last window good again. Camera outage: turbid, dim water
  (veiling light, no texture); sonar outage: noise-only pings.
- ``featureless``: a flat refrozen lead: no keels, almost no relief, faint texture, no strong
  features (both sensors weak). The world builder reads the scenario.
- ``dvl_outages``: the nominal mission with the DVL's bottom (ice) lock lost in two windows,
  20–40 % and 55–75 % of the dive (40 % in all; camera and sonar good).
- ``turns``: tight turns (150° in 6 s) between short legs and ±2.5 m depth changes (the
  vehicle path reads the scenario).

The outage windows are written to ``scenario.json`` (and the MCAP metadata record
``uwfuse.scenario``) as ``{"sensor": "camera"|"sonar"|"dvl", "start_s": …, "end_s": …,
"kind": "turbid"|"noise"|"no_lock"}`` with times in seconds since the UNIX epoch, like the frames;
``start_s`` inclusive, ``end_s`` exclusive.
"""

from __future__ import annotations

from dataclasses import dataclass

from uwfuse.sim.config import SimConfig

#: the ``dvl_outages`` windows, as fractions of the dive: [start, end)
DVL_OUTAGES = ((0.20, 0.40), (0.55, 0.75))


@dataclass(frozen=True)
class Window:
    sensor: str  # "camera", "sonar" or "dvl"
    start_s: float  # relative to the mission start
    end_s: float
    kind: str

    def contains(self, t_rel: float) -> bool:
        return self.start_s <= t_rel < self.end_s


def outage_windows(cfg: SimConfig) -> list[Window]:
    """Sensor-outage windows of the scenario, in seconds from the first camera frame."""
    if cfg.scenario == "dvl_outages":
        d = cfg.duration_s
        return [Window("dvl", a * d, b * d, "no_lock") for a, b in DVL_OUTAGES]
    if cfg.scenario != "dropouts":
        return []
    n = cfg.dropout_windows
    w = cfg.duration_s / n
    out = []
    for k in range(1, n - 1):
        sensor = "camera" if k % 2 == 1 else "sonar"
        out.append(Window(sensor, k * w, (k + 1) * w, "turbid" if sensor == "camera" else "noise"))
    return out


def degraded(windows: list[Window], sensor: str, t_rel: float) -> str | None:
    """The kind of outage of ``sensor`` at ``t_rel`` (s from start), or None."""
    for w in windows:
        if w.sensor == sensor and w.contains(t_rel):
            return w.kind
    return None


def scenario_record(cfg: SimConfig, windows: list[Window]) -> dict:
    """The ``scenario.json`` content (absolute times, s since the UNIX epoch)."""
    t0 = cfg.start_time_s
    return {
        "scenario": cfg.scenario,
        "surface": cfg.surface,
        "seed": cfg.seed,
        "duration_s": cfg.duration_s,
        "start_time_s": t0,
        "windows": [
            {"sensor": w.sensor, "start_s": t0 + w.start_s, "end_s": t0 + w.end_s, "kind": w.kind}
            for w in windows
        ],
    }
