"""`uwfuse run` (work in progress: see its issue)."""

import click

from uwfuse.cli.options import verbosity_options
from uwfuse.errors import RunError


@click.command(name="run")
@verbosity_options
def command() -> None:
    """Not yet implemented."""
    raise RunError("uwfuse run is not implemented yet")
