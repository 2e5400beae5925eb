"""``uwfuse config``: the effective configuration, every key with its meaning."""

from __future__ import annotations

import click

from uwfuse.cli.options import config_option, verbosity_options

TABLES = ("input", "estimate", "fuse", "sim")


@click.command(name="config")
@click.argument("tables", nargs=-1, type=click.Choice(TABLES))
@config_option
@verbosity_options
def command(tables: tuple[str, ...], config_path: str | None) -> None:
    """Print the effective configuration as TOML: the defaults, or those of --config FILE
    (checked as every command checks it), each key with its meaning, unit and valid range.

    TABLES: only these tables (input, estimate, fuse, sim); default all. The same reference
    is docs/config.md in the uwfuse repository.
    """
    from uwfuse.config import load_config
    from uwfuse.config_doc import commented_toml

    cfgs = load_config(config_path)
    click.echo(commented_toml({t: cfgs[t] for t in tables or TABLES}), nl=False)
