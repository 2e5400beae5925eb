"""Options shared by every subcommand (rasterio-style option objects)."""

from __future__ import annotations

import logging
import math
import os
import sys
from pathlib import Path

import click


def _configure_logging(verbosity: int) -> None:
    """Counted -v minus -q → logging level on stderr: ≥1 DEBUG, 0 INFO (summaries),
    -1 WARNING (no summary), ≤-2 nothing but the one-line error."""
    level = {1: logging.DEBUG, 0: logging.INFO, -1: logging.WARNING}.get(
        max(-2, min(1, verbosity)), logging.CRITICAL + 1
    )
    root = logging.getLogger("uwfuse")
    root.handlers.clear()
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    root.addHandler(handler)
    root.setLevel(level)
    root.propagate = False


def verbosity_options(f):
    """-v/--verbose and -q/--quiet, counted, plus --debug (tracebacks)."""

    def _set(ctx: click.Context, param: click.Parameter, value):
        # -v/-q may be given before and after the subcommand: they add up
        obj = ctx.ensure_object(dict)
        counts = obj.setdefault("verbosity_counts", {})
        counts[(ctx.command_path, param.name)] = value
        v = sum(n if name == "verbose" else -n for (_, name), n in counts.items())
        obj["verbosity"] = v
        _configure_logging(v)
        return value

    f = click.option(
        "--debug",
        is_flag=True,
        default=False,
        expose_value=False,
        is_eager=True,
        callback=lambda ctx, p, v: ctx.ensure_object(dict).__setitem__("debug", v) if v else None,
        help="Show tracebacks on errors.",
    )(f)
    f = click.option(
        "-q",
        "--quiet",
        count=True,
        expose_value=False,
        callback=_set,
        help="Less output on stderr (repeat for none at all).",
    )(f)
    f = click.option(
        "-v",
        "--verbose",
        count=True,
        expose_value=False,
        callback=_set,
        help="More output on stderr (repeatable).",
    )(f)
    return f


config_option = click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False, path_type=str),
    default=None,
    help="TOML file overriding the defaults ([input], [estimate], [fuse], [sim] tables; "
    "`uwfuse config` prints them with their meaning).",
)

camera_topic_option = click.option(
    "--camera-topic", default=None, help="MCAP/bag camera topic (when there are several)."
)
sonar_topic_option = click.option(
    "--sonar-topic", default=None, help="MCAP/bag sonar topic (when there are several)."
)


def topic_options(f):
    """--camera-topic and --sonar-topic: which MCAP topics to read."""
    return camera_topic_option(sonar_topic_option(f))


def file_option(*decls: str, **kwargs):
    """An option naming a file (not a folder), passed on as a :class:`~pathlib.Path`."""
    return click.option(*decls, type=click.Path(dir_okay=False, path_type=Path), **kwargs)


def output_folder_option(dest: str, help: str):
    """-o/--output, required: the folder the command writes, passed on as ``dest``."""
    return click.option(
        "-o",
        "--output",
        dest,
        required=True,
        type=click.Path(file_okay=False, path_type=Path),
        help=help,
    )


def output_file_option(default: str, help: str):
    """-o/--output: the file the command writes, ``default`` (in the current folder) unless
    given."""
    return file_option("-o", "--output", default=Path(default), show_default=True, help=help)


class FiniteFloat(click.FloatRange):
    """A float option that must be finite (no ``inf``, ``nan``), within optional bounds."""

    name = "finite float"

    def convert(self, value, param, ctx):
        v = super().convert(value, param, ctx)
        if not math.isfinite(v):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return v


#: the most worker processes asked for (more than the jobs are never started anyway)
MAX_WORKERS = max(64, 4 * (os.cpu_count() or 1))

#: every command's ``--workers`` default: one process (the work stays in this one); more is
#: asked for, never assumed (a shared or batch machine's cores are not all this command's)
DEFAULT_WORKERS = 1

workers_option = click.option(
    "--workers",
    type=click.IntRange(min=1, max=MAX_WORKERS),
    default=DEFAULT_WORKERS,
    show_default=True,
    help="Worker processes (1: all in this process; up to one per core pays); the output "
    "is identical for any value.",
)


def _parse_origin(ctx: click.Context, param: click.Parameter, value: str | None):
    if value is None:
        return None
    from uwfuse.geodesy import Origin

    try:
        return Origin.parse(value)
    except ValueError as e:
        raise click.BadParameter(str(e), ctx, param) from None


origin_option = click.option(
    "--origin",
    callback=_parse_origin,
    default=None,
    metavar="LAT,LON[,HEADING]",
    help="Where the world frame's origin is on Earth (the ice hole; WGS84 degrees) and the "
    "heading of its x axis (degrees from true north, default 0): trajectory.csv gains "
    "latitude_deg, longitude_deg and a GeoJSON track (trajectory.geojson) goes beside it.",
)

overwrite_option = click.option(
    "--overwrite", is_flag=True, default=False, help="Replace existing outputs."
)


def verbosity(ctx: click.Context) -> int:
    """The counted verbosity of this invocation (-v minus -q)."""
    return ctx.find_root().ensure_object(dict).get("verbosity", 0)


def show_progress(ctx: click.Context) -> bool:
    """Progress bars: only on a TTY and not with -q."""
    return sys.stderr.isatty() and verbosity(ctx) >= 0
