"""What the ``merrow`` commands share: error exits, graceful stops, option types, extras and console access.

Every command reports bad input as one line per problem (:func:`fail`, exit code 2).
"""

from __future__ import annotations

import functools
import os
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Callable, Optional, TypeVar

import typer
from rich.console import Console
from rich.markup import escape

from merrow.signals import exit_code, stop_signals

if TYPE_CHECKING:
    from merrow.console import AccessSettings

__all__ = [
    "EXIT_BAD_INPUT",
    "LogEpochOption",
    "OriginOption",
    "PublicViewOption",
    "SetOption",
    "TokenFileOption",
    "TokenOption",
    "console",
    "console_access",
    "exit_on_error",
    "fail",
    "long_running",
    "output_folder",
    "require_extra",
]

console = Console(stderr=True)

EXIT_BAD_INPUT = 2


def fail(problems: list[str]) -> typer.Exit:
    """Print each problem on its own line and return the exit for bad input."""
    for problem in problems:
        console.print(f"[red]error:[/red] {escape(problem)}", highlight=False, soft_wrap=True)
    return typer.Exit(EXIT_BAD_INPUT)


F = TypeVar("F", bound=Callable[..., Any])


def long_running(command: F) -> F:
    """A command that SIGINT and SIGTERM stop gracefully (exit 130 and 143).

    That holds even when SIGINT was inherited as ignored; a stop before the run started
    exits the same way.
    """

    @functools.wraps(command)
    def run(*args: Any, **kwargs: Any) -> Any:
        with stop_signals():
            try:
                return command(*args, **kwargs)
            except KeyboardInterrupt as exc:
                raise typer.Exit(exit_code(exc) or 130) from None

    return run  # type: ignore[return-value]


def output_folder(out: Path) -> None:
    """Create the ``--out`` folder, or exit 2 with one line when it is a file or cannot be written."""
    if out.exists() and not out.is_dir():
        raise fail([f"--out: {out} is a file; expected a folder (new or existing)"])
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise fail([f"--out: cannot create the folder {out} ({exc.strerror or exc})"]) from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise fail([f"--out: the folder {out} is not writable"])


SetOption = Annotated[
    Optional[list[str]],
    typer.Option(
        "--set",
        metavar="KEY.PATH=VALUE",
        help="Override any key of the file, e.g. --set vehicle.mpc.horizon=30 (repeatable; validated like the file).",
    ),
]


EXTRAS = {
    "sim": ("trimesh", "foxglove", "matplotlib"),
    "console": ("viser",),
    "check": ("distributed",),
    "tune": ("optuna",),
}


def require_extra(extra: str, what: str) -> None:
    """Stop with one clear line when a command needs an extra that is not installed."""
    import importlib.util

    missing = [name for name in EXTRAS[extra] if importlib.util.find_spec(name) is None]
    if missing:
        raise fail(
            [f"{what} needs merrow's {extra} packages ({', '.join(missing)} missing): pip install 'merrow[{extra}]'"]
        )


LogEpochOption = Annotated[
    Optional[float],
    typer.Option(
        "--log-epoch",
        metavar="UNIX_S",
        help="Wall-clock time (Unix s) of simulated time 0 in log.mcap; default: now. "
        "Fix it to make the log of a deterministic run the same from run to run.",
    ),
]


TokenOption = Annotated[Optional[str], typer.Option("--token", hidden=True, help="Refused: the process list shows it.")]
TokenFileOption = Annotated[
    Optional[Path],
    typer.Option(
        "--token-file",
        help="Console operator token from this file (mode 600); default: $MERROW_CONSOLE_TOKEN, else a new one.",
    ),
]
PublicViewOption = Annotated[
    bool,
    typer.Option("--public-view", help="Console: let anyone who reaches it view; commanding still needs the token."),
]
OriginOption = Annotated[
    Optional[list[str]],
    typer.Option(
        "--origin",
        metavar="URL",
        help="Console: another origin it is reached under, e.g. https://console.example.org (TLS proxy).",
    ),
]


def console_access(
    token_file: Optional[Path], public_view: bool, origins: Optional[list[str]]
) -> tuple[str, "AccessSettings"]:
    """The operator token and access settings from the console options (exit 2 on a bad one)."""
    from merrow.console import AccessSettings, ConsoleSecurityError, load_token

    try:
        secret, _ = load_token(token_file)
        settings = AccessSettings(public_view=public_view, origins=tuple(origins or ()))
    except ConsoleSecurityError as exc:
        raise fail([f"--token-file: {exc}"]) from None
    except ValueError as exc:
        raise fail([f"--origin: {exc}"]) from None
    return secret, settings


def exit_on_error(error: BaseException | None, what: str, t: float) -> None:
    """Exit 130 after Ctrl-C (SIGINT), 143 after SIGTERM, 1 after an error (reported), and return otherwise."""
    if isinstance(error, KeyboardInterrupt):
        raise typer.Exit(exit_code(error) or 130)
    if error is not None:
        console.print(
            f"[red]error:[/red] {what} stopped at t={t:.1f} s: {type(error).__name__}: {escape(str(error))}",
            highlight=False,
        )
        raise typer.Exit(1)
