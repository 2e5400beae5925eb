"""``python -m uwfuse`` runs the CLI."""

from uwfuse.cli.main import cli

cli()
