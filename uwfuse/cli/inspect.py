"""``uwfuse inspect``: what a dive log holds and which streams ``estimate`` would use."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import click

from uwfuse.cli.options import config_option, verbosity_options

if TYPE_CHECKING:
    from uwfuse.io.frames import Source


def _fmt_t(t_ns: int | None) -> str:
    return "-" if t_ns is None else f"{t_ns / 1e9:.3f}"


def inspect_table(src: Source, path: str) -> tuple[str, list[dict[str, Any]]]:
    """(text table, rows) of the streams of an opened source."""
    streams = src.streams()
    rows: list[dict[str, Any]] = []
    for s in streams:
        span = (
            (s.t_end_ns - s.t_start_ns) / 1e9
            if s.t_start_ns is not None and s.t_end_ns is not None
            else None
        )
        rows.append(
            {
                "stream": s.name,
                "kind": s.kind,
                "type": s.message_type,
                "count": s.count,
                "rate_hz": s.rate_hz,
                "t_start_s": None if s.t_start_ns is None else s.t_start_ns / 1e9,
                "t_end_s": None if s.t_end_ns is None else s.t_end_ns / 1e9,
                "duration_s": span,
                "used": s.used,
            }
        )
    head = ("stream", "kind", "type", "count", "rate_hz", "start_s", "end_s", "used")
    body = [
        (
            str(r["stream"]),
            str(r["kind"]),
            str(r["type"]),
            str(r["count"]),
            "-" if r["rate_hz"] is None else f"{r['rate_hz']:.2f}",
            "-" if r["t_start_s"] is None else f"{r['t_start_s']:.3f}",
            "-" if r["t_end_s"] is None else f"{r['t_end_s']:.3f}",
            "yes" if r["used"] else "",
        )
        for r in rows
    ]
    widths = [
        max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)
    ]
    lines = [f"{path}"]
    lines.append("  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)).rstrip())
    for b in body:
        lines.append("  ".join(c.ljust(w) for c, w in zip(b, widths, strict=True)).rstrip())
    starts = [s.t_start_ns for s in streams if s.t_start_ns is not None]
    ends = [s.t_end_ns for s in streams if s.t_end_ns is not None]
    if starts and ends:
        lines.append(
            f"time span: {_fmt_t(min(starts))} … {_fmt_t(max(ends))} s "
            f"({(max(ends) - min(starts)) / 1e9:.3f} s)"
        )
    for line in getattr(src, "sonar_details", list)():
        lines.append(f"sonar/: {line}")
    for topic, (conv, tilt) in sonar_beams(src).items():
        lines.append(f"sonar beams: {topic} {conv} ({CONVENTION_TEXT[conv]}), tilt {tilt:+.2f}°")
    used = [s for s in streams if s.used]
    cam = [s.name for s in used if s.kind == "camera"]
    son = [s.name for s in used if s.kind == "sonar"]
    gt = [s.name for s in used if s.kind == "ground_truth"]
    nav_kinds = ("depth", "attitude", "dvl", "ins")
    nav = "".join(f", {s.kind} {s.name}" for s in used if s.kind in nav_kinds)
    lines.append(
        f"estimate would use: camera {cam[0] if cam else 'none'}, sonar {son[0] if son else 'none'}"
        + nav
    )
    for parent, child, how in tf_edges(src):
        lines.append(f"tf: {parent}→{child} ({how})")
    for kind, source in mount_sources(src).items():
        lines.append(f"{kind} mount: {source}")
    lines.append(
        f"run would use ground truth: {gt[0] if gt else 'none'}"
        + (" (the start pose and the evaluation; --ground-truth overrides)" if gt else "")
    )
    for kind, d in src.warnings.summary().items():
        lines.append(f"warning: {d['count']} {kind}: {d['examples'][0]}")
    return "\n".join(lines), rows


#: what each beam convention says (:mod:`uwfuse.io.sonar_beams`)
CONVENTION_TEXT = {
    "x_forward": "X forward, +Y starboard, Z down",
    "z_forward": "older: Z forward, +Y port",
}


def sonar_beams(src: Source) -> dict[str, tuple[str, float]]:
    """ProjectedSonarImage topic → (beam convention, fan tilt deg) of its first ping."""
    seen = getattr(src, "sonar_beams_seen", dict)()
    return {t: (c, math.degrees(tilt)) for t, (c, tilt) in seen.items()}


def tf_edges(src: Source) -> list[tuple[str, str, str]]:
    """(parent, child, static|dynamic) of the transforms an MCAP's tf topics hold."""
    mounts = getattr(src, "mounts", None)
    return mounts.edges_seen() if mounts is not None else []


def mount_sources(src: Source) -> dict[str, str]:
    """Where ``estimate`` would take each present sensor's mount from, or why it cannot."""
    from uwfuse.errors import InputError
    from uwfuse.io.mounts import MountNotFound

    def has(kind: str) -> bool:
        try:
            return src.has_camera() if kind == "camera" else src.has_sonar()
        except InputError:  # there but not usable as it is (untimed pings): still mounted
            return True

    out = {}
    for kind in ("camera", "sonar"):
        if has(kind):
            try:
                out[kind] = src.mount(kind).source
            except MountNotFound as e:
                out[kind] = f"none ({e.part()})"
            except InputError as e:
                out[kind] = f"none ({e})"
    return out


@click.command(name="inspect")
@click.argument("input_path", metavar="INPUT", type=click.Path(path_type=str))
@click.option("--camera-topic", default=None, help="MCAP/bag camera topic estimate should use.")
@click.option("--sonar-topic", default=None, help="MCAP/bag sonar topic estimate should use.")
@click.option(
    "--json", "as_json", is_flag=True, default=False, help="Print JSON instead of a table."
)
@config_option
@verbosity_options
def command(
    input_path: str,
    camera_topic: str | None,
    sonar_topic: str | None,
    as_json: bool,
    config_path: str | None,
) -> None:
    """List the streams of INPUT (.mcap, ROS 1 .bag, rosbag2 directory or .db3, or mission
    folder): types, counts, rates, time span, and which ones `uwfuse estimate` would use. A
    damaged MCAP (truncated, corrupt chunks, no summary) is listed as far as it reads, with
    what was lost."""
    import json

    from uwfuse.config import stage_config
    from uwfuse.io.sources import open_source

    cfg = stage_config(config_path, "input")
    src = open_source(input_path, cfg, camera_topic=camera_topic, sonar_topic=sonar_topic)
    text, rows = inspect_table(src, input_path)
    if as_json:
        used = [r for r in rows if r["used"]]
        doc = {
            "input": input_path,
            "streams": rows,
            "camera": next((r["stream"] for r in used if r["kind"] == "camera"), None),
            "sonar": next((r["stream"] for r in used if r["kind"] == "sonar"), None),
            "ground_truth": next((r["stream"] for r in used if r["kind"] == "ground_truth"), None),
            **{
                k: r["stream"]
                for k in ("depth", "attitude", "dvl", "ins")
                for r in used
                if r["kind"] == k
            },
            "sonar_details": getattr(src, "sonar_details", list)(),
            "sonar_beams": {
                t: {"convention": c, "tilt_deg": tilt} for t, (c, tilt) in sonar_beams(src).items()
            },
            "tf": [{"parent": p, "child": c, "kind": k} for p, c, k in tf_edges(src)],
            "mounts": mount_sources(src),
            "warnings": src.warnings.summary(),
        }
        click.echo(json.dumps(doc, indent=2))
    else:
        click.echo(text)
