"""The ``uwfuse`` command group. Errors become exit codes here, and only here.

Exit codes: 0 ok; 1 bad input or failed run (one line on stderr, ``uwfuse: error: …``: an
:class:`UwfuseError`'s message, an ``OSError`` as ``PATH: reason``, or any other exception
named with its type); 2 usage
(click); 130 interrupted. Messages have control characters escaped. ``--debug`` shows the
traceback.
"""

from __future__ import annotations

import sys

import click

from uwfuse import __version__
from uwfuse.cli.options import _configure_logging, verbosity_options
from uwfuse.errors import UwfuseError, describe_os_error, escape


class UwfuseGroup(click.Group):
    """A click group that turns :class:`UwfuseError` into exit code 1 with a one-line message."""

    def invoke(self, ctx: click.Context):
        from uwfuse.estimate.pool import sigterm_as_interrupt

        try:
            with sigterm_as_interrupt():  # so temporary files are removed on SIGTERM too
                return super().invoke(ctx)
        except (click.ClickException, click.exceptions.Exit, click.Abort):
            raise
        except UwfuseError as e:
            self._fail(ctx, f"error: {escape(e)}", e.exit_code)
        except OSError as e:
            self._fail(ctx, f"error: {describe_os_error(e)}", 1)
        except MemoryError:
            self._fail(ctx, "error: out of memory", 1)
        except Exception as e:  # noqa: BLE001 - a bug or an unforeseen input: still one line
            what = f"{type(e).__name__}: {escape(e)}"
            self._fail(ctx, f"error: internal error: {what} (--debug shows where)", 1)
        except KeyboardInterrupt:
            if ctx.ensure_object(dict).get("debug"):
                raise
            click.echo("uwfuse: interrupted", err=True)
            ctx.exit(130)

    @staticmethod
    def _fail(ctx: click.Context, message: str, code: int) -> None:
        """``uwfuse: MESSAGE`` on stderr and exit ``code`` (re-raise under ``--debug``)."""
        if ctx.ensure_object(dict).get("debug"):
            raise
        click.echo(f"uwfuse: {message}", err=True)
        ctx.exit(code)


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
