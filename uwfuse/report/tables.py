"""The report's tables and summary cards, as HTML fragments built from a run folder's data
(:class:`~uwfuse.report.rundir.RunData`) and its metrics dict (``metrics.json``)."""

from __future__ import annotations

import html
import json

from uwfuse.report.rundir import RunData, config_of

E = html.escape

#: Column headers of the metrics table: ``uwfuse run`` keys the baselines ``sonar_only`` /
#: ``camera_only`` in metrics.json, a report recomputed from the run folder ``sonar`` / ``camera``.
RUN_LABELS = {
    "sonar": "sonar only",
    "camera": "camera only",
    "sonar_only": "sonar only",
    "camera_only": "camera only",
}


def _fmt(v, digits: int = 4) -> str:
    if v is None:
        return "–"
    if isinstance(v, Unobserved):
        return '<span class="unobs">unobserved</span>'
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return f"{v:,}"
    if isinstance(v, float):
        if v != v:
            return "–"
        if v == 0:
            return "0"
        if abs(v) >= 1e5 or abs(v) < 1e-3:
            return f"{v:.{digits - 1}e}"
        return f"{v:.{digits}g}"
    return E(str(v))


def _get(d, *path):
    for k in path:
        if isinstance(d, dict):
            d = d.get(k)
        elif isinstance(d, list) and isinstance(k, int) and -len(d) <= k < len(d):
            d = d[k]
        else:
            return None
    return d


def _kv_table(d: dict) -> str:
    rows = []
    for k, v in d.items():
        if isinstance(v, dict):
            cell = _kv_table(v) if v else "–"
        elif isinstance(v, list):
            if v and all(isinstance(x, dict) for x in v):
                cell = "".join(_kv_table(x) for x in v)
            else:
                cell = E(", ".join(str(x) for x in v)) if v else "–"
        else:
            cell = _fmt(v)
        rows.append(f'<tr><th class="k">{E(str(k))}</th><td class="k">{cell}</td></tr>')
    return "<table>" + "".join(rows) + "</table>"


def _metric_rows(
    m: dict, unobserved: dict[str, list[str]] | None = None
) -> tuple[list[str], list[tuple[str, list, bool]]]:
    """The run names and the table rows (label, value per run, lower-is-better). A metric of
    a run whose axes it needs are unobserved (``unobserved_axes`` in metrics.json, else
    ``unobserved``: {run name: axes}) becomes :class:`Unobserved`."""
    names = list(_get(m, "trajectories") or {})
    unobserved = {
        n: _get(m, "trajectories", n, "unobserved_axes") or (unobserved or {}).get(n) or []
        for n in names
    }
    s = _get(m, "settings") or {}
    spec: list[tuple[str, tuple, bool]] = [
        ("nodes", ("n_nodes",), False),
        ("path length of the estimate [m]", ("path_length_m",), False),
        (
            "final position σ = √trace of the position covariance [m]",
            ("final_position_sd_m",),
            True,
        ),
    ]
    if m.get("ground_truth"):
        ev = ("evaluation",)
        spec += [
            ("ATE RMSE, SE(3)-aligned [m]", ev + ("ate", "aligned", "translation_m", "rmse"), True),
            ("ATE RMSE, unaligned [m]", ev + ("ate", "unaligned", "translation_m", "rmse"), True),
            ("ATE mean, unaligned [m]", ev + ("ate", "unaligned", "translation_m", "mean"), True),
            ("ATE median, unaligned [m]", ev + ("ate", "unaligned", "translation_m", "median"),
             True),
            ("ATE max, unaligned [m]", ev + ("ate", "unaligned", "translation_m", "max"), True),
            ("ATE rotation RMSE, unaligned [deg]",
             ev + ("ate", "unaligned", "rotation_deg", "rmse"), True),
        ]  # fmt: skip
        for k, d in enumerate(s.get("rpe_distances_m") or []):
            spec += [
                (f"RPE translation RMSE, {d:g} m [m]",
                 ev + ("rpe", "distance", k, "translation_m", "rmse"), True),
                (f"RPE rotation RMSE, {d:g} m [deg]",
                 ev + ("rpe", "distance", k, "rotation_deg", "rmse"), True),
                (f"drift over {d:g} m [% of distance]", ev + ("rpe", "distance", k, "drift_pct"),
                 True),
            ]  # fmt: skip
        for k, d in enumerate(s.get("rpe_times_s") or []):
            spec.append(
                (f"RPE translation RMSE, {d:g} s [m]",
                 ev + ("rpe", "time", k, "translation_m", "rmse"), True)
            )  # fmt: skip
        spec += [
            ("final position error [m]", ev + ("drift", "final_error_m"), True),
            ("true path length (ground truth) [m]", ev + ("drift", "path_length_m"), False),
            ("final drift = final error / true path [%]", ev + ("drift", "final_pct"), True),
            ("position ANEES (ideal 3)", ev + ("consistency", "position", "anees"), False),
            ("pose ANEES (ideal 6)", ev + ("consistency", "pose", "anees"), False),
            ("inside 3σ ellipsoid, position [%] (ideal 99.73)",
             ev + ("consistency", "position", "inside_3sigma_share"), False),
        ]  # fmt: skip
    rows = []
    for label, path, lower in spec:
        vals = [_get(m, "trajectories", n, *path) for n in names]
        if "inside" in label:
            vals = [None if v is None else 100.0 * v for v in vals]
        needs = _NEEDS.get(path[-1] if path[-1] != "anees" else path[-2], ())
        for i, n in enumerate(names):
            gone = set(unobserved.get(n) or ()) & set(needs)
            if gone and vals[i] is not None:
                vals[i] = Unobserved()
        rows.append((label, vals, lower))
    return names, rows


class Unobserved:
    """A table cell whose value the run's measurements do not determine."""

    def __str__(self) -> str:
        return "unobserved"


#: the axes a metric needs observed (by its key in metrics.json)
_NEEDS = {
    "final_position_sd_m": ("x", "y", "z"),
    "position": ("x", "y", "z"),
    "inside_3sigma_share": ("x", "y", "z"),
    "pose": ("x", "y", "z", "roll", "pitch", "yaw"),
}


def metrics_table(m: dict, unobserved: dict[str, list[str]] | None = None) -> str:
    """The side-by-side metrics table (fused | sonar only | camera only); ``unobserved`` as in
    :func:`_metric_rows`."""
    names, rows = _metric_rows(m, unobserved)
    head = "".join(f"<th>{E(RUN_LABELS.get(n, n))}</th>" for n in names)
    out = [f'<table class="metrics"><tr><th class="k">metric</th>{head}</tr>']
    for label, vals, lower in rows:
        nums = [v for v in vals if isinstance(v, int | float) and v == v]
        best = min(nums) if (lower and len(nums) > 1) else None
        if best is not None and nums.count(best) > 1:  # a tie has no winner
            best = None
        cells = "".join(
            f'<td class="best">{_fmt(v)}</td>' if best is not None and v == best else
            f"<td>{_fmt(v)}</td>"
            for v in vals
        )  # fmt: skip
        out.append(f'<tr><td class="k">{E(label)}</td>{cells}</tr>')
    out.append("</table>")
    return "".join(out)


def sensor_table(data: RunData) -> str:
    """Per-sensor stream summary, with ``fuse``'s own counts (per graph interval) beside the
    per-pair ones and what tells them apart."""
    from uwfuse.evaluate.sensors import stream_summary

    thr = data.inlier_threshold
    cols = {}
    for name, e in (("sonar", data.sonar), ("camera", data.camera)):
        if e is not None:
            cols[name] = stream_summary(e.t0, e.t1, e.inliers, thr)
    if not cols:
        return "<p>No estimates in the run folder: no per-sensor summary.</p>"
    counts = _get(data.manifest, "counts", "fuse_fused") or {}
    for name in cols:
        cols[name]["graph_below"] = counts.get(f"{name}_below_threshold")
    cols.get("sonar", {})["graph_uncovered"] = counts.get("sonar_uncovered")
    cols.get("camera", {})["graph_off_attitude"] = counts.get("camera_pairs_off_attitude")
    spec = (
        ("frames", "frames (pings / images)"),
        ("pairs", "frame pairs"),
        ("rate_hz", "rate [Hz]"),
        ("duration_s", "duration [s]"),
        ("max_interval_s", "longest interval [s]"),
        ("gaps", "gaps (interval > 1.5× median)"),
        ("failed_pairs", "failed pairs (0 inliers)"),
        ("weak_pairs", f"frame pairs below {thr} inliers"),
        ("graph_below", f"graph intervals below {thr} inliers (fuse)"),
        ("graph_uncovered", "graph intervals not wholly inside a sonar pair (fuse)"),
        ("graph_off_attitude", "graph intervals whose tilt the AHRS contradicts (fuse)"),
        ("median_inliers", "median inliers"),
        ("outage_windows", "outage windows"),
        ("outage_total_s", "time in outages [s]"),
        ("longest_outage_s", "longest outage [s]"),
    )
    if not counts:
        spec = tuple(r for r in spec if not r[0].startswith("graph_"))
    head = "".join(f"<th>{E(n)}</th>" for n in cols)
    rows = "".join(
        f'<tr><td class="k">{E(lab)}</td>'
        + "".join(f"<td>{_fmt(c.get(k))}</td>" for c in cols.values())
        + "</tr>"
        for k, lab in spec
    )
    note = (
        '<p class="meta">Frame pairs are each sensor\'s own (sonar ping to ping, camera frame to '
        "frame). The graph intervals are fuse's: one per pair of consecutive camera frames "
        "(the graph's nodes). A sonar pair spans several of them, and each interval takes the "
        "time-weighted inliers of the sonar pairs covering it (each capped at the threshold, 0 "
        "for any part no sonar pair covers, as at the ends of the dive), so one weak sonar "
        "pair makes several weak intervals. Outage windows: runs of consecutive frame pairs "
        "below the threshold.</p>"
        if counts
        else ""
    )
    return f'<table><tr><th class="k">sensor</th>{head}</tr>{rows}</table>{note}'


def summary_cards(data: RunData, m: dict) -> str:
    """The headline cards, each saying what it measures."""
    f = data.fused
    fused = ("trajectories", "fused")
    items = [
        (_fmt(len(f)), "fused nodes (camera frames)"),
        (_fmt(float(f.t[-1] - f.t[0]) if len(f) else 0.0) + " s", "duration"),
        (_fmt(_get(m, *fused, "path_length_m")) + " m", "path length of the fused estimate"),
    ]
    true_len = _get(m, *fused, "evaluation", "drift", "path_length_m")
    if true_len is not None:
        items.append((_fmt(true_len) + " m", "true path length (ground truth)"))
    sd = _get(m, *fused, "final_position_sd_m")
    if sd is not None:
        items.append(
            (_fmt(sd) + " m", "final σ (fused): √trace of the last node's position covariance")
        )
    ate = _get(m, *fused, "evaluation", "ate", "unaligned", "translation_m", "rmse")
    if ate is not None:
        items.append((_fmt(ate) + " m", "ATE RMSE (fused, unaligned: start pose known)"))
    d = _get(m, *fused, "evaluation", "drift", "final_pct")
    if d is not None:
        items.append((_fmt(d, 3) + " %", "final drift (fused): final position error ÷ true path"))
    return '<div class="cards">' + "".join(
        f'<div class="card"><div class="v">{v}</div><div class="l">{E(lab)}</div></div>'
        for v, lab in items
    ) + "</div>"  # fmt: skip


def run_details(data: RunData) -> str:
    man = data.manifest
    if not man:
        return "<p>No manifest.json in the run folder: no run details.</p>"
    parts = []
    known = ("inputs", "timings", "stage_timings", "counts", "warnings")
    top = {k: v for k, v in man.items() if k not in known + ("config", "effective_config")}
    if top:
        parts.append("<h3>Run</h3>" + _kv_table(top))
    inputs = man.get("inputs")
    if inputs:
        parts.append("<h3>Inputs</h3>")
        if isinstance(inputs, list) and all(isinstance(x, dict) for x in inputs):
            keys = list(dict.fromkeys(k for x in inputs for k in x))
            parts.append(
                "<table><tr>" + "".join(f'<th class="k">{E(k)}</th>' for k in keys) + "</tr>"
                + "".join("<tr>" + "".join(f'<td class="k">{_fmt(x.get(k))}</td>' for k in keys)
                          + "</tr>" for x in inputs) + "</table>"
            )  # fmt: skip
        elif isinstance(inputs, dict):
            parts.append(_kv_table(inputs))
        else:
            parts.append(f"<p>{E(str(inputs))}</p>")
    timings = man.get("stage_timings", man.get("timings"))
    if isinstance(timings, dict) and timings:
        parts.append(
            '<h3>Stage timings</h3><p class="meta">Seconds, wall clock.</p>' + _kv_table(timings)
        )
    counts = man.get("counts")
    if isinstance(counts, dict) and counts:
        parts.append("<h3>Counts</h3>" + _kv_table(counts))
    warnings = man.get("warnings")
    parts.append("<h3>Warnings</h3>")
    if warnings:
        parts.append("<ul>" + "".join(f"<li>{E(str(w))}</li>" for w in warnings) + "</ul>")
    else:
        parts.append("<p>None.</p>")
    return "".join(parts)


def used_config(data: RunData) -> tuple[dict, list[str]]:
    """The effective config without what the run did not use: the ``[sim]`` table (the
    simulator's, not the run's) and the ``[input]`` default mounts where
    ``estimates/manifest.json`` records the mounts the input gave (unset intrinsics are not in
    the manifest at all). Returns the config and a note per key left out."""
    cfg = {k: v for k, v in config_of(data.manifest).items() if k != "sim"}
    left: list[str] = []
    est = dict(cfg.get("estimate") or {})
    inp = dict(est.get("input") or {})
    mounts = _get(data.estimates_manifest, "T_body_sensor") or {}
    for sensor in ("camera", "sonar"):
        key = f"{sensor}_extrinsic"
        if key in inp and sensor in mounts:
            del inp[key]
            left.append(f"input.{key}: the {sensor} mount used is in the table above")
    if "input" in est:
        est["input"] = inp
    if est:
        cfg["estimate"] = est
    else:
        cfg.pop("estimate", None)
    return cfg, left


def mounts_table(data: RunData) -> str:
    """The sensor mounts ``estimate`` used (``estimates/manifest.json``) and where each came
    from (config, camera.yaml, MCAP metadata, /tf_static...), and the camera lever arm ``fuse``
    applied, as translation (m) and Z-Y-X roll, pitch, yaw (deg) in the body."""
    import numpy as np

    from uwfuse.geometry import matrix_to_rpy

    mounts = _get(data.estimates_manifest, "T_body_sensor") or {}
    records = _get(data.estimates_manifest, "mounts") or {}
    rows = []
    for sensor, T in mounts.items():
        try:
            T = np.asarray(T, dtype=float).reshape(4, 4)
        except (TypeError, ValueError):
            continue
        rpy = np.degrees(matrix_to_rpy(T[:3, :3]))
        cells = "".join(f"<td>{_fmt(float(v))}</td>" for v in (*T[:3, 3], *rpy))
        rec = records.get(sensor) if isinstance(records, dict) else None
        src = rec.get("source") if isinstance(rec, dict) else None
        cells += f"<td>{E(str(src)) if src else '-'}</td>"
        rows.append(f'<tr><td class="k">{E(str(sensor))}</td>{cells}</tr>')
    if not rows:
        return "<p>No sensor mounts recorded (estimates/manifest.json).</p>"
    head = "".join(f"<th>{h}</th>" for h in ("x [m]", "y [m]", "z [m]", "roll [°]",
                                              "pitch [°]", "yaw [°]", "from"))  # fmt: skip
    arm = data.camera_lever_arm_m
    arm_p = (
        f'<p class="meta">Camera lever arm fuse applied (lens in the body frame): '
        f"{', '.join(_fmt(v) for v in arm)} m.</p>"
        if arm is not None
        else '<p class="meta">Camera lever arm fuse applied: none.</p>'
    )
    return (
        "<h3>Sensor mounts used (T_body_sensor, body FRD)</h3>"
        f'<table><tr><th class="k">sensor</th>{head}</tr>{"".join(rows)}</table>{arm_p}'
    )


def config_section(data: RunData) -> str:
    """The sensor mounts used and the effective config of what the run used."""
    cfg, left = used_config(data)
    parts = [mounts_table(data)]
    if not cfg:
        parts.append("<p>No effective config recorded in manifest.json.</p>")
        return "".join(parts)
    try:
        import tomli_w

        text = tomli_w.dumps(cfg)
    except (ImportError, TypeError, ValueError):
        text = json.dumps(cfg, indent=2, default=str)
    parts.append(f"<h3>Effective config</h3><pre>{E(text)}</pre>")
    if left:
        parts.append(
            '<p class="meta">Left out (not used by this run): '
            + "; ".join(E(x) for x in left)
            + ".</p>"
        )
    return "".join(parts)
