"""The scenario file (``kind: scenario``): a simulated world with a name.

The settings themselves belong to the simulator (:mod:`merrow.sim.world`,
:mod:`merrow.sim.structures`, :mod:`merrow.sim.currents`,
:mod:`merrow.sim.sensor_settings`); this module only composes them into the file's
schema and tells pydantic how to pick a structure or current by its ``type``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Literal

from pydantic import Field

from merrow import checks
from merrow.config import resources
from merrow.config.vehicle import VehicleConfig
from merrow.sim.currents import CurrentSettings, still_water
from merrow.sim.structures import Structure
from merrow.sim.world import World

__all__ = ["CurrentConfig", "ScenarioConfig", "StructureConfig"]

# Tagged unions: pydantic picks the member by ``type`` and reports only its errors.
StructureConfig = Annotated[Structure, Field(discriminator="type")]
CurrentConfig = Annotated[CurrentSettings, Field(discriminator="type")]


@dataclass(frozen=True, kw_only=True)
class ScenarioConfig(World):
    """A scenario file: a :class:`merrow.sim.world.World` with a name.

    ``vehicle`` is given as a path to a vehicle file (loaded on load), so it is the
    app's :class:`VehicleConfig`; ``structures`` and ``current`` are the world's,
    re-annotated as tagged unions for the loader.

    Attributes:
        kind: Always ``"scenario"``.
        name: Short name (required here, unlike the world's).
        description: What the scenario is for.
    """

    kind: Literal["scenario"] = "scenario"
    # field(): without it the redeclared field would inherit the world's default name.
    name: str = field()
    description: str = ""
    vehicle: VehicleConfig
    structures: tuple[StructureConfig, ...]
    current: CurrentConfig = field(default_factory=still_water)

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.one_of(self, "kind", ["scenario"])
        camera = self.sensors.depth_camera
        resources.check_memory(
            "sensors.depth_camera",
            f"{camera.width} x {camera.height} px needs about "
            f"{resources.camera_bytes(camera.width, camera.height):.2g} bytes of frame buffers",
            resources.camera_bytes(camera.width, camera.height),
        )
