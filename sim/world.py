"""What a simulated world is: a vehicle in a body of water with structures, a current and sensors.

:class:`World` is everything the simulator needs to run (the launch config's scenario
file only makes its name required and adds a description). Build one in plain Python, e.g.::

    World(vehicle=params, water=Water(depth=45.0), bounds=Bounds((-30, -30, 0), (30, 30, 45)),
          initial_pose=PoseSettings((-20.0, 0.0, 20.0)), structures=(Monopile(position=(0, 0, 45)),))
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from merrow import checks
from merrow.control.vehicle_model import VehicleParameters
from merrow.sim.currents import CurrentSettings, still_water
from merrow.sim.sensor_settings import SensorSuite
from merrow.sim.structure_geometry import structure_contains, structure_extent
from merrow.sim.structures import Structure
from merrow.sim.truth import TruthSettings, no_mismatch
from merrow.types import Bounds, PoseSettings


@dataclass(frozen=True, kw_only=True)
class Water:
    """The water body.

    Attributes:
        density: Water density (kg/m^3), in [900, 1100]; 1025 for sea water, 1000 fresh.
        depth: Depth of the flat seabed below the surface (m).
        seabed: Whether the seabed is part of the scene (rendered, sensed, collidable).
        visibility: Distance (m) along a line of sight beyond which the camera sees
            nothing (turbidity); it also bounds how far a ray that returned nothing clears
            the map. None for clear water (the camera's own range is the limit).
    """

    density: float = 1025.0
    depth: float
    seabed: bool = True
    visibility: float | None = None

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.in_range(self, "density", 900.0, 1100.0)
        checks.positive(self, "depth", "visibility")


@dataclass(frozen=True, kw_only=True)
class IntegrationSettings:
    """How the vehicle dynamics are integrated.

    Attributes:
        dt: Integration step of the vehicle dynamics (s), RK4; in (0, 0.1].
    """

    dt: float = 0.01

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.in_range(self, "dt", 0.0, 0.1, low_open=True)


@dataclass(frozen=True, kw_only=True)
class World:
    """A simulated world: the vehicle, the water and what is in it, and where the vehicle starts.

    Attributes:
        vehicle: The vehicle's hydrodynamic and thruster parameters.
        seed: Seed of every random source of the world's sensors (>= 0).
        water: The water body and seabed.
        bounds: The exploration volume (NED box); coverage counts only the structure
            surface inside it.
        initial_pose: Where the vehicle starts (NED, degrees); inside ``bounds``, above
            the seabed and outside every structure.
        structures: The structures in the scene, at least one; each must overlap
            ``bounds`` (one entirely outside them would add no surface to cover).
        current: The water current.
        sensors: The sensor suite.
        simulation: Integration settings.
        truth: How the simulated vehicle differs from ``vehicle`` (the nominal file the
            stack flies with); none by default.
        name: Short name, used in logs and run summaries.
    """

    vehicle: VehicleParameters
    seed: int = 0
    water: Water
    bounds: Bounds
    initial_pose: PoseSettings
    structures: tuple[Structure, ...]
    current: CurrentSettings = field(default_factory=still_water)
    sensors: SensorSuite = field(default_factory=SensorSuite)
    simulation: IntegrationSettings = field(default_factory=IntegrationSettings)
    truth: TruthSettings = field(default_factory=no_mismatch)
    name: str = "world"

    def __post_init__(self) -> None:
        object.__setattr__(self, "structures", tuple(self.structures))
        checks.finite(self)
        checks.non_negative(self, "seed")
        checks.require(len(self.structures) >= 1, "structures", "expected at least one structure")
        position = self.initial_pose.position
        checks.require(self.bounds.contains(position), "initial_pose", f"position {list(position)} lies outside bounds")
        checks.require(
            position[2] < self.water.depth,
            "initial_pose",
            f"position is at or below the seabed (water.depth {self.water.depth} m)",
        )
        for index, structure in enumerate(self.structures):
            try:
                low, high = structure_extent(structure)
                inside = bool(structure_contains(structure, position)[0])
            except ValueError as exc:  # a mesh file that cannot be read
                raise ValueError(f"structures[{index}]: {exc}") from None
            overlaps = bool(np.all(high >= self.bounds.min) and np.all(low <= self.bounds.max))
            checks.require(
                overlaps,
                f"structures[{index}]",
                f"{structure.name!r} spans {_corners(low, high)}, entirely outside bounds "
                f"{_corners(self.bounds.min, self.bounds.max)} (coverage would be empty)",
            )
            checks.require(
                not inside,
                "initial_pose",
                f"position {list(position)} lies inside structure {structure.name!r} (structures[{index}])",
            )


def _corners(low: object, high: object) -> str:
    return (
        f"{np.round(np.asarray(low, dtype=float), 3).tolist()}..{np.round(np.asarray(high, dtype=float), 3).tolist()}"
    )
