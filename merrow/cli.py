"""The ``merrow`` command line.

Every command reports bad input as one line per problem naming file, key and
expectation, and exits with code 2; it never shows a traceback for a config error.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from merrow.config import ConfigError, load_config

app = typer.Typer(help="merrow: shared-autonomy underwater inspection.", no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False)
console = Console(stderr=True)

EXIT_BAD_INPUT = 2


@app.callback()
def _root() -> None:
    """merrow: shared-autonomy underwater inspection."""


def fail(problems: list[str]) -> typer.Exit:
    """Print each problem on its own line and return the exit for bad input."""
    for problem in problems:
        console.print(f"[red]error:[/red] {problem}", highlight=False, soft_wrap=True)
    return typer.Exit(EXIT_BAD_INPUT)


@app.command()
def validate(files: Annotated[list[Path], typer.Argument(help="Launch config files (vehicle, scenario or mission).")]) -> None:
    """Check launch config files without running anything; report every error found."""
    problems: list[str] = []
    for file in files:
        try:
            config = load_config(file)
        except ConfigError as exc:
            problems.extend(exc.problems)
        else:
            console.print(f"[green]ok[/green] {file} ({config.kind} '{config.name}')", highlight=False)
    if problems:
        raise fail(problems)


def main() -> None:
    """Entry point of the ``merrow`` console script."""
    app()
