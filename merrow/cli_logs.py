"""The ``merrow replay`` command and the ``--log-epoch`` check of the run commands (registered in :mod:`merrow.cli`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Optional

import typer

from merrow.cli_support import fail, output_folder

__all__ = ["epoch_problems", "replay"]


def replay(
    log: Annotated[Path, typer.Argument(metavar="LOG.mcap", help="A run's log.mcap (merrow sim, mission, fleet).")],
    vehicle: Annotated[
        Optional[Path],
        typer.Option(help="Vehicle file to replay with instead of the run's (its config.resolved.yaml)."),
    ] = None,
    controller: Annotated[
        bool,
        typer.Option(
            "--controller",
            help="Also step the run's controller on the replayed estimate and the recorded reference and compare "
            "its thrust (open loop: it does not change what happened).",
        ),
    ] = False,
    out: Annotated[Optional[Path], typer.Option(help="Folder for replay.json and replay.png.")] = None,
) -> None:
    """Re-run the EKF on a log's recorded sensors and wrenches; print how it differs from the recorded estimate.

    The vehicle settings are the run's (config.resolved.yaml beside the log, or one
    folder up for a fleet vehicle), or --vehicle's, to see what a change would have done
    on the same data. Prints a JSON summary (max and RMS position difference in m, yaw
    in rad, current in m/s; with --controller the thrust difference in N).
    """
    import json

    from merrow.replay import ReplayError, replay_log

    if out is not None:
        output_folder(out)
    try:
        result = replay_log(log, vehicle, controller, out)
    except ReplayError as exc:
        raise fail([str(exc)]) from None
    typer.echo(json.dumps(result.summary(), indent=2))


def epoch_problems(epoch: Optional[float]) -> list[str]:
    """The problem with a ``--log-epoch`` value, if any (one line each)."""
    if epoch is None or (math.isfinite(epoch) and epoch >= 0):
        return []
    return [f"--log-epoch: expected a Unix time >= 0 s, got {epoch}"]
