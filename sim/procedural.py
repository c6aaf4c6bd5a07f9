"""Seeded generator of safety scenarios: thin piles, braced frames, walls with openings, decks, hulls.

:func:`generate` turns a seed into a :class:`merrow.sim.world.World` built only from
the primitives of :mod:`merrow.sim.primitives` (none of the shipped scenarios'
shapes), with one of :data:`FAMILIES`:

* ``pile_cluster``: a grid of 3 to 9 thin piles (0.3-1.0 m diameter, 2-5 m apart),
  some raked;
* ``braced_frame``: a jacket-like frame of four legs with horizontal and X braces
  (0.4-0.8 m) in two or three bays;
* ``wall_openings``: a wall with one to three rectangular openings;
* ``deck``: a deck slab on piles, high enough for the vehicle to pass under, sometimes
  overhanging a wall behind it;
* ``hull``: a ship hull afloat at the surface;
* ``mixture``: two of the others side by side.

The family of seed ``k`` is ``FAMILIES[k % 6]`` unless one is asked for, so every six
consecutive seeds hold every family. The bounds surround the structures (3 m of
water on every side), the seabed is flat, and the vehicle starts in free water: in
about half of the worlds facing directly away from a structure surface 1.5-3 m
behind it (box-to-surface distance), with an operator goal on the far side of that
structure (:attr:`ProceduralScenario.goal`), otherwise in open water at least
:attr:`ProceduralSettings.start_clearance` from every structure, facing one within
camera range (the mission ends at once when nothing is ever in view). The current is
constant and horizontal, in a random direction, up to
:attr:`ProceduralSettings.current_fraction` of the vehicle's station-keeping limit
(:func:`station_keeping_limit`). The vehicle carries the sensors of the shipped
scenarios: the depth camera (on its tilt servo) and a DVL locking on the seabed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from merrow import checks
from merrow.control.vehicle_model import VehicleModel, VehicleParameters
from merrow.frames import Pose
from merrow.sim.currents import ConstantCurrentSettings
from merrow.sim.primitives import Box, Cylinder, ShipHull
from merrow.sim.scene import Scene
from merrow.sim.sensor_settings import DepthCameraSettings, DvlSettings, SensorSuite
from merrow.sim.structures import Structure, structure_mesh
from merrow.sim.world import Water, World
from merrow.types import Bounds, PoseSettings

FAMILIES = ("pile_cluster", "braced_frame", "wall_openings", "deck", "hull", "mixture")
"""The scenario families, in the order seeds cycle through them."""

_PAD = 3.0  # water around the structures inside the bounds (m)
_SEABED_GAP = 0.4  # bounds stop this far above the seabed (m), as the shipped scenarios do
_START_TRIES = 400
_WORLD_TRIES = 5  # worlds drawn for one seed before giving up on a start
_GOAL_CLEARANCE = 1.0  # smallest box clearance (m) of a facing-away goal


@dataclass(frozen=True, kw_only=True)
class ProceduralSettings:
    """What the generator draws from.

    Attributes:
        facing_away_probability: Chance that the vehicle starts facing away from a
            structure close behind it, in [0, 1].
        behind_distance: ``(low, high)`` distance (m) from the vehicle's box to the
            surface behind it in a facing-away start.
        start_clearance: Smallest distance (m) from the vehicle's box to any structure
            at a start in open water (> 0); a facing-away start keeps at least
            ``behind_distance[0]`` to everything.
        start_max_distance: Largest distance (m) from the box to the surface point an
            open-water start faces, above ``start_clearance`` (within camera range).
        current_fraction: Largest current as a fraction of the station-keeping limit,
            in [0, 1].
        camera_pitch_deg: Pitch of the depth camera on the vehicle (degrees, negative
            looks down), as on the shipped scenarios.
    """

    facing_away_probability: float = 0.5
    behind_distance: tuple[float, float] = (1.5, 3.0)
    start_clearance: float = 2.0
    start_max_distance: float = 6.0
    current_fraction: float = 0.8
    camera_pitch_deg: float = -20.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.in_range(self, "facing_away_probability", 0.0, 1.0)
        checks.in_range(self, "current_fraction", 0.0, 1.0)
        checks.length(self, "behind_distance", 2)
        checks.positive(self, "behind_distance", "start_clearance")
        checks.require(
            self.start_max_distance > self.start_clearance,
            "start_max_distance",
            f"{self.start_max_distance} must exceed start_clearance {self.start_clearance}",
        )
        checks.require(
            self.behind_distance[0] < self.behind_distance[1],
            "behind_distance",
            f"expected low < high, got {list(self.behind_distance)}",
        )


@dataclass(frozen=True)
class ProceduralScenario:
    """One generated world and what was drawn for it.

    Attributes:
        world: The world.
        family: Its family (one of :data:`FAMILIES`).
        facing_away: True when the vehicle starts facing away from a structure behind it.
        start_clearance: Distance (m) from the vehicle's box at the start to the nearest structure.
        current_speed: Speed of the current (m/s).
        station_keeping_limit: The vehicle's station-keeping limit (m/s).
        goal: Facing away: a goal ``[x, y, z, yaw]`` (NED, m, rad) on the far side of
            the structure behind the vehicle, looking back at it, for an operator to
            send (free of every structure by 1 m or more); None otherwise.
    """

    world: World
    family: str
    facing_away: bool
    start_clearance: float
    current_speed: float
    station_keeping_limit: float
    goal: tuple[float, float, float, float] | None = None


def station_keeping_limit(
    vehicle: VehicleParameters, density: float = 1025.0, headings: int = 72, tolerance: float = 1e-3
) -> float:
    """The largest horizontal current (m/s) the vehicle can hold station against at its worst heading.

    For a current speed ``U`` the wrench that holds the vehicle still and level at
    heading ``psi`` (damping, added mass and restoring forces at ``nu = 0`` in water
    moving at ``U``) is allocated to the thrusters by
    :func:`merrow.planner.utility.current_feasibility`; the limit is the largest ``U``
    (bisection to ``tolerance``) at which no thruster saturates at any of ``headings``
    headings spread over the full circle (the current's direction relative to the body
    is what matters, so turning the vehicle covers every direction).
    """
    from merrow.planner.utility import current_feasibility

    model = VehicleModel(vehicle, density)
    yaws = np.linspace(0.0, 2.0 * math.pi, headings, endpoint=False)

    def holds(speed: float) -> bool:
        factors = current_feasibility(model, yaws, np.array([speed, 0.0, 0.0]), required_margin=1.0)
        return bool(np.all(factors > 0.0))

    low, high = 0.0, 0.5
    while holds(high):
        low, high = high, 2.0 * high
        if high > 20.0:
            raise ValueError("vehicle: holds station in any current up to 20 m/s; check its thrust and damping")
    while high - low > tolerance:
        middle = 0.5 * (low + high)
        low, high = (middle, high) if holds(middle) else (low, middle)
    return low


def generate(
    seed: int,
    vehicle: VehicleParameters,
    family: str | None = None,
    settings: ProceduralSettings | None = None,
    limit: float | None = None,
) -> ProceduralScenario:
    """A safety scenario from a seed.

    Args:
        seed: Seed of every draw (>= 0); the same seed and vehicle give the same world.
        vehicle: The vehicle of the world (its size places the start; its thrust and
            damping set the current).
        family: One of :data:`FAMILIES`; None takes ``FAMILIES[seed % 6]``.
        settings: What to draw from; None for the defaults.
        limit: The vehicle's station-keeping limit (m/s) when already known (it is
            computed otherwise, about a second).

    Returns:
        The world and what was drawn.

    Raises:
        ValueError: for a negative seed, an unknown family, or when no start pose fits
            in any of ``_WORLD_TRIES`` worlds drawn.
    """
    if seed < 0:
        raise ValueError(f"seed: expected a value >= 0, got {seed}")
    settings = settings or ProceduralSettings()
    chosen = FAMILIES[seed % len(FAMILIES)] if family is None else family
    if chosen not in FAMILIES:
        raise ValueError(f"family: expected one of {list(FAMILIES)}, got {chosen!r}")
    rng = np.random.default_rng([seed, FAMILIES.index(chosen)])
    size = np.asarray(vehicle.size, dtype=float)
    for attempt in range(_WORLD_TRIES):
        # A world with no start that fits (e.g. open water too narrow) is drawn again,
        # from the same generator: the seed still decides everything.
        depth = float(rng.uniform(14.0, 22.0))
        if chosen == "mixture":
            first, second = rng.choice(FAMILIES[:-1], size=2, replace=False)
            parts = _side_by_side(_family(str(first), rng, depth, 0.7), _family(str(second), rng, depth, 0.7), rng)
        else:
            parts = _family(chosen, rng, depth, 1.0)
        structures = tuple(_named(parts))
        bounds = _bounds(structures, depth)
        scene = Scene({s.name: structure_mesh(s) for s in structures})
        facing_away = bool(rng.random() < settings.facing_away_probability)
        try:
            start, clearance, goal = _start(rng, scene, bounds, size, settings, facing_away)
            break
        except ValueError:
            if attempt == _WORLD_TRIES - 1:
                raise
    if limit is None:
        limit = station_keeping_limit(vehicle)
    speed = float(rng.uniform(0.0, settings.current_fraction * limit))
    heading = float(rng.uniform(0.0, 2.0 * math.pi))
    current = ConstantCurrentSettings(velocity=(speed * math.cos(heading), speed * math.sin(heading), 0.0))
    camera = DepthCameraSettings(
        mount=PoseSettings(position=(0.2, 0.0, 0.05), rpy_deg=(0.0, settings.camera_pitch_deg, 0.0))
    )
    world = World(
        vehicle=vehicle,
        seed=seed,
        water=Water(depth=depth),
        bounds=bounds,
        initial_pose=start,
        structures=structures,
        current=current,
        sensors=SensorSuite(depth_camera=camera, dvl=DvlSettings()),
        name=f"{chosen}_{seed}",
    )
    return ProceduralScenario(world, chosen, facing_away, clearance, speed, limit, goal)


def _family(name: str, rng: np.random.Generator, depth: float, scale: float) -> list[Structure]:
    """The structures of one family around the origin, ``scale`` shrinking their plan size."""
    builders = {
        "pile_cluster": _pile_cluster,
        "braced_frame": _braced_frame,
        "wall_openings": _wall_openings,
        "deck": _deck,
        "hull": _hull,
    }
    return builders[name](rng, depth, scale)


def _pile_cluster(rng: np.random.Generator, depth: float, scale: float) -> list[Structure]:
    rows, cols = int(rng.integers(1, 4)), int(rng.integers(2, 4))
    spacing = rng.uniform(2.0, 5.0, size=2) * max(scale, 0.8)
    spacing = np.maximum(spacing, 2.0)
    yaw = rng.uniform(0.0, math.pi)
    c, s = math.cos(yaw), math.sin(yaw)
    top = float(rng.choice([0.0, rng.uniform(2.0, 0.5 * depth)]))
    piles: list[Structure] = []
    for i in range(rows):
        for j in range(cols):
            u, v = (i - 0.5 * (rows - 1)) * spacing[0], (j - 0.5 * (cols - 1)) * spacing[1]
            x, y = c * u - s * v, s * u + c * v
            rake = rng.uniform(-0.4, 0.4, size=2) if rng.random() < 0.3 else np.zeros(2)
            diameter = float(rng.uniform(0.3, 1.0))
            piles.append(
                Cylinder(start=(x, y, depth + 0.5), end=(x + rake[0], y + rake[1], top), radius=0.5 * diameter)
            )
    return piles


def _braced_frame(rng: np.random.Generator, depth: float, scale: float) -> list[Structure]:
    side = float(rng.uniform(5.0, 8.0) * scale)
    leg_radius = 0.5 * float(rng.uniform(0.8, 1.4))
    brace_radius = 0.5 * float(rng.uniform(0.4, 0.8))
    bays = int(rng.integers(2, 4))
    top = float(rng.uniform(0.0, 0.3 * depth))
    batter = float(rng.uniform(0.0, 0.08))  # legs lean in by this much per metre of height
    yaw = float(rng.uniform(0.0, 0.5 * math.pi))
    c, s = math.cos(yaw), math.sin(yaw)

    def leg_point(k: int, z: float) -> tuple[float, float, float]:
        half = 0.5 * side - batter * (depth - z)
        u, v = [(-half, -half), (half, -half), (half, half), (-half, half)][k]
        return (c * u - s * v, s * u + c * v, z)

    parts: list[Structure] = [
        Cylinder(start=leg_point(k, depth + 0.5), end=leg_point(k, top), radius=leg_radius) for k in range(4)
    ]
    levels = np.linspace(depth - 1.0, top + 1.0, bays + 1)
    for k in range(4):
        n = (k + 1) % 4
        for b in range(bays):
            low, high = float(levels[b]), float(levels[b + 1])
            parts.append(Cylinder(start=leg_point(k, low), end=leg_point(n, high), radius=brace_radius))
            parts.append(Cylinder(start=leg_point(n, low), end=leg_point(k, high), radius=brace_radius))
        for level in levels[1:-1]:
            parts.append(
                Cylinder(start=leg_point(k, float(level)), end=leg_point(n, float(level)), radius=brace_radius)
            )
    return parts


def _wall_openings(rng: np.random.Generator, depth: float, scale: float) -> list[Structure]:
    length = float(rng.uniform(8.0, 14.0) * scale)
    thickness = float(rng.uniform(0.3, 1.0))
    top = float(rng.uniform(0.0, 0.4 * depth))
    height = depth - top
    yaw = float(rng.uniform(0.0, 360.0))
    openings = max(1, min(int(rng.integers(1, 4)), int(length // 3.5)))
    slot = length / openings
    pieces: list[tuple[float, float, float, float]] = []  # (u0, u1, z_top, z_bottom), z down
    cursor = -0.5 * length
    for k in range(openings):
        width = float(rng.uniform(1.5, min(3.0, 0.7 * slot)))
        u0 = -0.5 * length + k * slot + float(rng.uniform(0.15 * slot, slot - width - 0.15 * slot))
        bottom = float(rng.uniform(depth - 0.5 * height, depth - 1.0))  # sill top, depth of the opening's foot
        opening_height = float(rng.uniform(1.5, 3.0))
        pieces.append((cursor, u0, top, depth))
        pieces.append((u0, u0 + width, bottom, depth))  # sill
        if bottom - opening_height > top + 0.3:
            pieces.append((u0, u0 + width, top, bottom - opening_height))  # lintel
        cursor = u0 + width
    pieces.append((cursor, 0.5 * length, top, depth))
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    out: list[Structure] = []
    for u0, u1, z0, z1 in pieces:
        if u1 - u0 < 1e-3 or z1 - z0 < 1e-3:
            continue
        u = 0.5 * (u0 + u1)
        out.append(Box(centre=(c * u, s * u, 0.5 * (z0 + z1)), size=(u1 - u0, thickness, z1 - z0), yaw_deg=yaw))
    return out


def _deck(rng: np.random.Generator, depth: float, scale: float) -> list[Structure]:
    length, width = float(rng.uniform(6.0, 12.0) * scale), float(rng.uniform(5.0, 9.0) * scale)
    thickness = float(rng.uniform(0.4, 1.0))
    underside = float(rng.uniform(0.35 * depth, depth - 4.0))  # at least 4 m of water below it
    yaw = float(rng.uniform(0.0, 180.0))
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    parts: list[Structure] = [
        Box(centre=(0.0, 0.0, underside - 0.5 * thickness), size=(length, width, thickness), yaw_deg=yaw)
    ]
    radius = 0.5 * float(rng.uniform(0.4, 1.0))
    overhang = rng.random() < 0.5
    along = np.linspace(-0.5 * length + 1.0, 0.5 * length - 1.0, int(rng.integers(2, 4)))
    across = [-0.5 * width + 1.0] if overhang else [-0.5 * width + 1.0, 0.5 * width - 1.0]
    for u in along:
        for v in across:
            x, y = c * u - s * v, s * u + c * v
            parts.append(Cylinder(start=(x, y, depth + 0.5), end=(x, y, underside), radius=radius))
    if overhang:  # a wall under one long edge: the rest of the deck overhangs open water
        v = 0.5 * width - 0.5
        parts.append(
            Box(
                centre=(-s * v, c * v, 0.5 * (underside + depth + 0.5)),
                size=(length, 1.0, depth + 0.5 - underside),
                yaw_deg=yaw,
            )
        )
    return parts


def _hull(rng: np.random.Generator, depth: float, scale: float) -> list[Structure]:
    length = float(rng.uniform(12.0, 22.0) * scale)
    return [
        ShipHull(
            position=(0.0, 0.0, 0.0),
            heading_deg=float(rng.uniform(0.0, 360.0)),
            length=length,
            beam=float(rng.uniform(0.22, 0.35) * length),
            draft=float(rng.uniform(2.0, min(5.0, depth - 6.0))),
            freeboard=float(rng.uniform(0.5, 2.0)),
        )
    ]


def _side_by_side(first: list[Structure], second: list[Structure], rng: np.random.Generator) -> list[Structure]:
    """The second group moved beside the first along a random direction, 3-6 m of water between them."""
    from merrow.sim.structure_geometry import structure_extent

    def plan_radius(group: list[Structure]) -> float:
        lows, highs = zip(*(structure_extent(s) for s in group), strict=True)
        low, high = np.min(lows, axis=0), np.max(highs, axis=0)
        return float(np.max(np.abs(np.concatenate([low[:2], high[:2]]))))

    direction = float(rng.uniform(0.0, 2.0 * math.pi))
    gap = plan_radius(first) + plan_radius(second) + float(rng.uniform(3.0, 6.0))
    offset = np.array([gap * math.cos(direction), gap * math.sin(direction), 0.0])
    return first + [_moved(s, offset) for s in second]


def _moved(structure: Structure, offset: np.ndarray) -> Structure:
    from dataclasses import replace

    def shift(point: tuple[float, float, float]) -> tuple[float, float, float]:
        return (point[0] + float(offset[0]), point[1] + float(offset[1]), point[2])

    if isinstance(structure, Cylinder):
        return replace(structure, start=shift(structure.start), end=shift(structure.end))
    if isinstance(structure, Box):
        return replace(structure, centre=shift(structure.centre))
    if isinstance(structure, ShipHull):
        return replace(structure, position=shift(structure.position))
    raise TypeError(f"cannot move a {type(structure).__name__}")


def _named(structures: list[Structure]) -> list[Structure]:
    from dataclasses import replace

    return [replace(s, name=f"{s.type}_{k}") for k, s in enumerate(structures)]


def _bounds(structures: tuple[Structure, ...], depth: float) -> Bounds:
    from merrow.sim.structure_geometry import structure_extent

    lows, highs = zip(*(structure_extent(s) for s in structures), strict=True)
    low, high = np.min(lows, axis=0) - _PAD, np.max(highs, axis=0) + _PAD
    top = max(0.5, float(low[2]))
    return Bounds((float(low[0]), float(low[1]), top), (float(high[0]), float(high[1]), depth - _SEABED_GAP))


def _start(
    rng: np.random.Generator,
    scene: Scene,
    bounds: Bounds,
    size: np.ndarray,
    settings: ProceduralSettings,
    facing_away: bool,
) -> tuple[PoseSettings, float, tuple[float, float, float, float] | None]:
    """A start pose, its clearance and, facing away, the operator's goal through the structure behind.

    Facing away: the vehicle looks straight away from a sampled (near-vertical) surface
    point 1.5-3 m behind its box, and the goal lies on the line from the vehicle
    through that point, past it, looking back at it. In open water the vehicle faces
    a sampled surface point at ``start_clearance`` to ``start_max_distance`` (so its
    camera sees structure from the start).
    """
    half_diagonal = 0.5 * float(np.linalg.norm(size))
    inner_low = np.asarray(bounds.min) + half_diagonal + 0.2
    inner_high = np.asarray(bounds.max) - half_diagonal - 0.2
    inner_low[2] = max(inner_low[2], 1.5)
    samples = scene.surface_samples(0.3, bounds, seed=int(rng.integers(2**31)))
    candidates = np.flatnonzero(np.abs(samples.normals[:, 2]) < 0.3)
    if len(candidates) == 0:
        raise ValueError("structures: no near-vertical surface inside the bounds to start beside")

    def inside_bounds(p: np.ndarray) -> bool:
        return bool(np.all((p >= inner_low) & (p <= inner_high)))

    def clearance_at(p: np.ndarray, yaw: float) -> float:
        if scene.inside(p[None])[0] >= 0:
            return 0.0
        return scene.vehicle_clearance(Pose(p, np.array([0.0, 0.0, yaw])), size)

    for _ in range(_START_TRIES):
        k = int(rng.choice(candidates))
        point = samples.points[k]
        normal = samples.normals[k].copy()
        normal[2] = 0.0
        normal /= np.linalg.norm(normal)
        if facing_away:
            yaw = math.atan2(normal[1], normal[0])
            # The box's back face is half its length behind its centre.
            distance = float(rng.uniform(*settings.behind_distance)) + 0.5 * float(size[0])
            wanted = settings.behind_distance
        else:
            distance = float(rng.uniform(settings.start_clearance, settings.start_max_distance))
            distance += 0.5 * float(size[0])
            yaw = math.atan2(-normal[1], -normal[0]) + float(rng.uniform(-0.4, 0.4))
            wanted = (settings.start_clearance, math.inf)
        position = point + distance * normal
        if not inside_bounds(position):
            continue
        clearance = clearance_at(position, yaw)
        if not wanted[0] <= clearance <= wanted[1]:
            continue
        goal = None
        if facing_away:
            for _ in range(40):
                reach = float(rng.uniform(2.0, 8.0))
                target = point - reach * normal + rng.uniform(-0.5, 0.5, size=3) * (1.0, 1.0, 0.3)
                look = math.atan2(point[1] - target[1], point[0] - target[0])
                if inside_bounds(target) and clearance_at(target, look) >= _GOAL_CLEARANCE:
                    goal = (float(target[0]), float(target[1]), float(target[2]), look)
                    break
            if goal is None:
                continue
        xyz = (float(position[0]), float(position[1]), float(position[2]))
        pose = PoseSettings(position=xyz, rpy_deg=(0.0, 0.0, math.degrees(yaw)))
        return pose, float(clearance), goal
    kind = "facing away from a structure" if facing_away else "in open water"
    raise ValueError(f"initial_pose: found no start {kind} in {_START_TRIES} tries")
