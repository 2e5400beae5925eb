"""The ``uwfuse`` command group. Errors become exit codes here, and only here.

Exit codes: 0 ok; 1 bad input or failed run (one line on stderr); 2 usage (click);
130 interrupted. ``--debug`` shows the traceback.
"""

from __future__ import annotations

import sys

import click

from uwfuse import __version__
from uwfuse.cli.options import _configure_logging, verbosity_options
from uwfuse.errors import UwfuseError


class UwfuseGroup(click.Group):
    """A click group that turns :class:`UwfuseError` into exit code 1 with a one-line message."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except UwfuseError as e:
            if ctx.ensure_object(dict).get("debug"):
                raise
            click.echo(f"uwfuse: error: {e}", err=True)
            ctx.exit(e.exit_code)
        except KeyboardInterrupt:
            if ctx.ensure_object(dict).get("debug"):
                raise
            click.echo("uwfuse: interrupted", err=True)
            ctx.exit(130)


@click.group(cls=UwfuseGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="uwfuse")
@verbosity_options
@click.pass_context
def cli(ctx: click.Context) -> None:
    """Sonar and video fusion for under-ice vehicle trajectories.

    Pipeline: simulate → estimate → fuse → report (or all at once with run).
    """
    obj = ctx.ensure_object(dict)
    if "verbosity" not in obj:
        _configure_logging(0)


def _register() -> None:
    from uwfuse.cli import calibrate, config, estimate, fuse, inspect, report, run, simulate

    for mod in (simulate, estimate, fuse, report, run, inspect, calibrate, config):
        cli.add_command(mod.command)


_register()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(cli())
