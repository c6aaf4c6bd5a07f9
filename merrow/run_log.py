"""The MCAP log of a mission runner, the same for every run kind (mission, fleet, console).

:func:`open_mission_log` starts a :class:`merrow.sim.recording.McapRecorder` on a set-up
:class:`merrow.mission.MissionRunner` (scene, run metadata, every simulator step with its
sensors, controller and estimator); :func:`close_mission_log` adds the autonomy
engine's events and finishes the file. A fleet opens one per vehicle, in the vehicle's
folder, with the fleet's one epoch.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from merrow import __version__

if TYPE_CHECKING:
    from merrow.mission import MissionRunner
    from merrow.sim.recording import McapRecorder

MISSION_POINT_STRIDE = 8
"""Depth-frame subsampling of a mission's log (every 8th pixel along both axes)."""


def open_mission_log(
    runner: MissionRunner, path: Path, epoch: float | None = None, vehicle_name: str | None = None
) -> McapRecorder:
    """Start the log of a set-up runner at ``path``; its steps are recorded from now on.

    Args:
        runner: A runner after :meth:`~merrow.mission.MissionRunner.setup`.
        path: The MCAP file (its folder is created).
        epoch: The run-start epoch (Unix s, see :class:`~merrow.sim.recording.McapRecorder`);
            None reads the wall clock.
        vehicle_name: The vehicle's name in a fleet (in the metadata, for a replay).
    """
    from merrow.sim.recording import McapRecorder, RecorderSettings

    path.parent.mkdir(parents=True, exist_ok=True)
    recorder = McapRecorder(path, RecorderSettings(point_stride=MISSION_POINT_STRIDE), epoch)
    config = runner.config
    recorder.attach(
        runner.simulator,
        {
            "run_kind": "mission",
            "mission": config.name,
            "controller": config.control.controller,
            "estimator": config.control.estimator,
            "fleet_vehicle": vehicle_name,
            "merrow_version": __version__,
        },
    )
    recorder.write_scene(runner.simulator.scene.structure_meshes(), runner.t)
    runner.add_listener(recorder)
    return recorder


def close_mission_log(runner: MissionRunner, recorder: McapRecorder) -> None:
    """Write the engine's events into the log and finish it (safe after an error)."""
    try:
        for event in runner.engine.state.events:
            recorder.write_event(event.t, f"{event.what}: {event.detail}")
    finally:
        recorder.close()
