"""The fpend command line in this process: typer's CliRunner on :data:`fpend.cli.app`, with the
app turned into its click command once.

typer's CliRunner calls ``typer.main.get_command(app)`` on every invoke, rebuilding every
command's parameters from the function signatures (about 25 ms a call, more than many commands
take); a process builds it once, and click commands keep no state between runs, so the command
is built once here and handed to the same CliRunner.invoke.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import typer.main
import typer.testing
from typer.testing import CliRunner

from fpend.cli import app

_click_command = functools.cache(typer.main.get_command)


def invoke(args: Sequence[str], **options):
    """``CliRunner().invoke(app, args, **options)``, without rebuilding the click command."""
    build = typer.testing._get_command
    typer.testing._get_command = _click_command
    try:
        return CliRunner().invoke(app, list(args), **options)
    finally:
        typer.testing._get_command = build
