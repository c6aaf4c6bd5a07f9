"""Several vehicles in one scenario, and the live operator console of a mission.

:class:`FleetRunner` runs one :class:`merrow.mission.MissionRunner` per vehicle of a
mission's ``fleet:`` section (a mission without one is a fleet of one), in lockstep:
every simulator step of a tick is taken by all vehicles in turn, then every autonomy
engine ticks (once per ``TICK_PERIOD``), so the vehicles always share one time:

* each vehicle has its own simulator (same scene, its own seed), its own autonomy
  engine and safe motion layer;
* with ``shared_map`` one :class:`~merrow.mapping.occupancy.OccupancyMap` is fed by every
  vehicle's depth frames;
* the active goals of the other vehicles are claimed: viewpoints within
  ``claim_radius`` of one are not offered, so the vehicles spread out;
* with a shared map and ``work_shares.enabled`` the remaining frontier is divided among the vehicles
  (:mod:`merrow.planner.work_shares`, again every ``work_shares.period`` while the map
  changes), and each vehicle is offered viewpoints in its own share, those of the
  others too when none of its own can be flown or its own had nothing worth seeing;
* the other vehicles (estimated position and the rest of their planned trajectory,
  grown by their size and the separation margin) are obstacles of each vehicle's
  collision world;
* vehicle-vehicle contact (exact box distance of the true poses, every simulator step)
  counts as a collision, and the smallest gap between two vehicles is recorded.

:meth:`FleetRunner.snapshot` builds the :class:`merrow.console.ConsoleSnapshot` of all
vehicles and :func:`run_live` runs a fleet with the console, paced to wall time.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import coal
import numpy as np

from merrow import __version__
from merrow.config import MissionConfig
from merrow.frames import FloatArray, rotation_matrix
from merrow.mapping.occupancy import OccupancyMap
from merrow.mission import COVERAGE_SPACING, MissionRunner, make_operator
from merrow.planner.operators import NoOperator, Operator
from merrow.planner.work_shares import WorkShares, WorkShareSettings, divide_work
from merrow.provenance import source_revision
from merrow.sim.coverage import CoverageTracker
from merrow.sim.sim_log import StepResult
from merrow.types import CollisionEvent, DepthFrame, VehicleState

if TYPE_CHECKING:
    import trimesh

    from merrow.console import ConsoleSnapshot, OperatorConsole, VehicleView

logger = logging.getLogger(__name__)

DEFAULT_VEHICLE_NAME = "rov"
"""Name of the vehicle of a mission without a ``fleet:`` section."""
_SEED_STRIDE = 1009  # between the seeds of two vehicles (a prime: no overlap with small offsets)
_TRAJECTORY_SAMPLE_PERIOD = 0.25  # s between trajectory samples turned into obstacles


def fleet_names(config: MissionConfig) -> tuple[str, ...]:
    """The vehicle names of a mission (``("rov",)`` without a ``fleet:`` section)."""
    return (DEFAULT_VEHICLE_NAME,) if config.fleet is None else tuple(v.name for v in config.fleet.vehicles)


@dataclass(frozen=True)
class VehicleContact:
    """Contact between two vehicles (one record per episode).

    Attributes:
        t: Time of the first contact (s).
        vehicles: The two vehicle names.
        positions: Their true positions (2, 3), NED (m).
    """

    t: float
    vehicles: tuple[str, str]
    positions: FloatArray


@dataclass
class _Member:
    name: str
    runner: MissionRunner
    estimate: VehicleState | None = None
    box: Any = None
    half_extents: FloatArray = field(default_factory=lambda: np.zeros(3))
    rays_key: tuple[Any, ...] | None = None
    rays: tuple[FloatArray, FloatArray] | None = None


def _box_transform(eta: FloatArray) -> Any:
    tf = coal.Transform3s()
    tf.setTranslation(np.asarray(eta[:3], dtype=float))
    tf.setRotation(rotation_matrix(eta[3:6]))
    return tf


class FleetRunner:
    """Runs every vehicle of a mission together (see the module docstring).

    Args:
        config: The mission; its ``fleet:`` section lists the vehicles (none: one
            vehicle named ``rov`` at the scenario's start pose).
        operators: Vehicle name -> operator; missing names get the mission's operator
            (first vehicle; a scripted timeline commands only that one) or none.
        seed: Seed of the first simulator (the scenario's when None); vehicle ``i``
            uses ``seed + 1009 i`` for its simulator and ``config.seed + 1009 i`` for
            its autonomy.

    Attributes:
        names: Vehicle names, in the config's order.
        runners: Vehicle name -> its mission runner.
        coverage: Coverage of the true surface seen by any vehicle (after :meth:`setup`).
        shared_map: The map all vehicles feed (None when each has its own).
        min_separation: Smallest gap (m) between two vehicles' true boxes so far
            (inf with one vehicle).
        contacts: Vehicle-vehicle contact episodes.
        separation_margin: Gap (m) the motion layers keep between vehicles.
    """

    def __init__(
        self, config: MissionConfig, operators: dict[str, Operator] | None = None, seed: int | None = None
    ) -> None:
        self.config = config
        fleet = config.fleet
        scenario = config.scenario
        if fleet is None:
            entries = [(DEFAULT_VEHICLE_NAME, scenario.initial_pose, scenario.vehicle)]
            self.separation_margin = 1.0
            claim_radius = 0.0
            self._share = True
            self._work_settings = WorkShareSettings(enabled=False)
        else:
            entries = [(v.name, v.initial_pose, v.vehicle or scenario.vehicle) for v in fleet.vehicles]
            self.separation_margin = float(fleet.separation_margin)
            claim_radius = float(fleet.claim_radius)
            self._share = fleet.shared_map
            self._work_settings = fleet.work_shares
        operators = dict(operators or {})
        unknown = set(operators) - {name for name, _, _ in entries}
        if unknown:
            raise ValueError(
                f"operators: unknown vehicle names {sorted(unknown)}; expected some of {[n for n, _, _ in entries]}"
            )
        base_seed = int(scenario.seed if seed is None else seed)
        self.names: tuple[str, ...] = tuple(name for name, _, _ in entries)
        self._members: list[_Member] = []
        for index, (name, pose, vehicle) in enumerate(entries):
            member_scenario = dataclasses.replace(scenario, initial_pose=pose, vehicle=vehicle)
            member_config = dataclasses.replace(
                config,
                scenario=member_scenario,
                seed=config.seed + _SEED_STRIDE * index,
                fleet=None,
                name=f"{config.name}/{name}",
            )
            operator = operators.get(name)
            if operator is None:
                operator = make_operator(config) if index == 0 and config.operator.type != "console" else NoOperator()
            runner = MissionRunner(member_config, operator, seed=base_seed + _SEED_STRIDE * index)
            self._members.append(_Member(name, runner))
        self.runners: dict[str, MissionRunner] = {m.name: m.runner for m in self._members}
        self._claim_radius = claim_radius
        self.shared_map: OccupancyMap | None = None
        self.work_shares: WorkShares | None = None
        self._shares_made: tuple[float, int] | None = None  # (time, map revision) of the last division
        self.min_separation = math.inf
        self.contacts: list[VehicleContact] = []
        self._touching: set[tuple[int, int]] = set()
        self._checked_steps = 0
        self._ready = False
        self._steps_per_tick = 1
        self.wall_time = 0.0
        self._map_cache: tuple[int | None, FloatArray, FloatArray] = (None, np.zeros((0, 3)), np.zeros((0, 3)))
        self._owner_cache: tuple[tuple[int, int] | None, np.ndarray | None] = (None, None)
        self._structure: trimesh.Trimesh | None = None
        self._structure_built = False

    # ------------------------------------------------------------------ lifecycle
    def setup(self) -> None:
        """Build every vehicle's simulator and engine (one scene, and one map if shared)."""
        first = self._members[0].runner
        first.setup()
        scene = first.simulator.scene
        if self._share and len(self._members) > 1:
            self.shared_map = first.engine.map
        for member in self._members[1:]:
            member.runner.setup(self.shared_map, scene)
        single = len(self._members) == 1
        if single:
            self.coverage = first.coverage  # same samples (same seed): no second tracker
        else:
            samples = scene.surface_samples(COVERAGE_SPACING, self.config.scenario.bounds, seed=self.config.seed)
            self.coverage = CoverageTracker.for_camera(samples, scene, self.config.scenario.sensors.depth_camera)
        for index, member in enumerate(self._members):
            runner = member.runner
            member.estimate = runner.simulator.state
            length, width, height = runner.config.scenario.vehicle.size
            member.box = coal.Box(float(length), float(width), float(height))
            member.half_extents = np.array([np.hypot(length, width) / 2.0, np.hypot(length, width) / 2.0, height / 2.0])
            runner.add_listener(self._listener(member, observe=not single))
            if len(self._members) > 1:
                engine = runner.engine
                engine.claim_radius = self._claim_radius
                engine.claimed_goals = self._claims_for(index)
                engine.dynamic_obstacles = self._obstacles_for(index)
                if self.shared_map is not None and self._work_settings.enabled:
                    engine.outside_share = self._outside_share_for(index)
        steps = {m.runner.steps_per_tick for m in self._members}
        if len(steps) != 1:
            raise ValueError(
                f"fleet: every vehicle needs the same simulator steps per tick to step in lockstep, got {sorted(steps)}"
            )
        self._steps_per_tick = steps.pop()
        self._ready = True

    def _listener(self, member: _Member, observe: bool) -> Callable[[StepResult], None]:
        def on_step(result: StepResult) -> None:
            member.estimate = result.estimate
            if not observe:
                return
            for message in result.messages:
                if isinstance(message, DepthFrame):
                    self.coverage.observe(message.t, message.camera_pose)

        return on_step

    def _claims_for(self, index: int) -> Callable[[], list[FloatArray]]:
        def claims() -> list[FloatArray]:
            return [
                m.runner.engine.state.active_goal
                for k, m in enumerate(self._members)
                if k != index and m.runner.engine.state.active_goal is not None
            ]

        return claims

    def _divided_work(self) -> WorkShares:
        """The current shares, divided again when the period has passed and the map changed."""
        occupancy = self.shared_map
        assert occupancy is not None
        settings = self._work_settings
        t = self.t
        made = self._shares_made
        due = made is None or (t - made[0] >= settings.period - 1e-9 and occupancy.revision != made[1])
        if self.work_shares is None or due:
            positions = np.vstack([self._position(m) for m in self._members])
            self.work_shares = divide_work(occupancy.frontier_centers(), positions, settings.cell)
            self._shares_made = (t, occupancy.revision)
        return self.work_shares

    def _outside_share_for(self, index: int) -> Callable[[FloatArray, FloatArray], np.ndarray]:
        def outside(poses: FloatArray, targets: FloatArray) -> np.ndarray:
            return self._divided_work().outside(index, poses, targets)

        return outside

    def _obstacles_for(self, index: int) -> Callable[[], FloatArray]:
        own = self._members[index].runner
        resolution = own.config.mapping.resolution
        # Own box grown by the motion margin touches these voxels: grow the other box by
        # the rest of the separation margin, plus a voxel for the quantisation.
        grow = max(self.separation_margin - own.config.motion.collision.margin, 0.0) + resolution
        offsets: dict[int, FloatArray] = {}

        def box_offsets(k: int) -> FloatArray:
            if k not in offsets:
                half = self._members[k].half_extents + grow
                axes = [np.arange(-h, h + 0.5 * resolution, resolution) for h in half]
                offsets[k] = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
            return offsets[k]

        def obstacles() -> FloatArray:
            t = own.engine.time
            points = []
            for k, member in enumerate(self._members):
                if k == index:
                    continue
                centres = [self._position(member)]
                trajectory = member.runner.engine.motion.trajectory
                if trajectory is not None and trajectory.end_time > t:
                    times = np.arange(max(t, trajectory.start_time), trajectory.end_time, _TRAJECTORY_SAMPLE_PERIOD)
                    times = np.append(times, trajectory.end_time)
                    centres.append(trajectory.sample_many(times)[0][:, :3])
                centres_array = np.vstack(centres)
                points.append((centres_array[:, None, :] + box_offsets(k)[None, :, :]).reshape(-1, 3))
            return np.vstack(points) if points else np.zeros((0, 3))

        return obstacles

    @staticmethod
    def _position(member: _Member) -> FloatArray:
        assert member.estimate is not None
        return np.asarray(member.estimate.eta[:3], dtype=float)[None, :]

    # ------------------------------------------------------------------ running
    @property
    def ready(self) -> bool:
        """True once :meth:`setup` has run."""
        return self._ready

    @property
    def t(self) -> float:
        """Mission time (s)."""
        return self._members[0].runner.t

    @property
    def done(self) -> bool:
        """True when every vehicle's mission ended, or at the time limit."""
        if not self._ready:
            return False
        return all(m.runner.engine.state.finished for m in self._members) or self.t >= self.config.time_limit - 1e-9

    @property
    def steps_per_tick(self) -> int:
        """Simulator steps of every vehicle in one autonomy tick (after :meth:`setup`)."""
        return self._steps_per_tick

    def step(self, between_steps: Callable[[], None] | None = None) -> None:
        """One autonomy tick of the fleet, interleaved.

        ``steps_per_tick`` times every vehicle's simulator steps once, then every engine
        ticks (each sees the others at the same time), then the vehicle-vehicle checks
        of the tick.

        Args:
            between_steps: Called after each round of simulator steps (every vehicle
                moved to the same time), e.g. to pace and publish a live run; its wall
                time is not counted in :attr:`wall_time`.
        """
        if not self._ready:
            self.setup()
        runners = [m.runner for m in self._members]
        for _ in range(self._steps_per_tick):
            started = time.perf_counter()
            for runner in runners:
                runner.step_simulator()
            self.wall_time += time.perf_counter() - started
            if between_steps is not None:
                between_steps()
        started = time.perf_counter()
        for runner in runners:
            runner.tick_engine()
        self._check_separation()
        self.wall_time += time.perf_counter() - started

    def run(self, progress: Callable[[float, float], None] | None = None) -> dict[str, Any]:
        """Run to the end; returns :meth:`metrics`.

        Args:
            progress: Called after every tick with the mission time and the fleet coverage.
        """
        if not self._ready:
            self.setup()
        while not self.done:
            self.step()
            if progress is not None:
                progress(self.t, self.coverage.fraction)
        return self.metrics()

    def _check_separation(self) -> None:
        if len(self._members) < 2:
            return
        logs = [m.runner.simulator.log.states for m in self._members]
        # Every simulator step since the last check, at the same times in every log.
        start, stop = self._checked_steps, min(len(log["t"]) for log in logs)
        self._checked_steps = stop
        etas = [log["eta"][start:stop] for log in logs]
        times = logs[0]["t"][start:stop]
        request, result = coal.DistanceRequest(), coal.DistanceResult()
        n = stop - start
        for i in range(len(self._members)):
            for j in range(i + 1, len(self._members)):
                a, b = self._members[i], self._members[j]
                for k in range(n):
                    result.clear()
                    gap = float(
                        coal.distance(
                            a.box, _box_transform(etas[i][k]), b.box, _box_transform(etas[j][k]), request, result
                        )
                    )
                    self.min_separation = min(self.min_separation, gap)
                    pair = (i, j)
                    if gap <= 0.0 and pair not in self._touching:
                        self._touching.add(pair)
                        t = float(times[k])
                        positions = np.array([etas[i][k][:3], etas[j][k][:3]])
                        self.contacts.append(VehicleContact(t, (a.name, b.name), positions))
                        for member, other, p in ((a, b, positions[0]), (b, a, positions[1])):
                            member.runner.simulator.log.collisions.append(
                                CollisionEvent(t, p.copy(), -gap, f"vehicle {other.name}")
                            )
                        logger.warning("t=%.2f vehicles %s and %s touch", t, a.name, b.name)
                    elif gap > 0.0:
                        self._touching.discard(pair)

    # ------------------------------------------------------------------ results
    def metrics(self) -> dict[str, Any]:
        """The fleet's figures (JSON-ready).

        Fleet coverage and times to 90/95 %, ``collisions`` (contact episodes with the
        scene plus vehicle-vehicle episodes, each of those counted once;
        ``vehicle_contacts`` the latter alone), the smallest separation, and each
        vehicle's own :meth:`MissionRunner.metrics` (without its coverage history) under
        ``vehicles``.
        """
        history = np.array(self.coverage.history, dtype=float).reshape(-1, 2)

        def reached(level: float) -> float | None:
            hits = np.flatnonzero(history[:, 1] >= level)  # history is (N, 2), N may be 0
            return float(history[hits[0], 0]) if len(hits) else None

        per_vehicle = {m.name: m.runner.metrics() for m in self._members}
        return {
            "mission": self.config.name,
            "merrow_version": __version__,
            "source": source_revision().as_dict(),
            "scenario": self.config.scenario.name,
            "vehicles_count": len(self._members),
            "shared_map": self.shared_map is not None,
            "work_shares": self.shared_map is not None and self._work_settings.enabled,
            "duration_s": float(self.t),
            "coverage_final": float(self.coverage.fraction),
            "time_to_90_s": reached(0.90),
            "time_to_95_s": reached(0.95),
            "collisions": sum(v["collisions"] for v in per_vehicle.values()) - len(self.contacts),
            "vehicle_contacts": len(self.contacts),
            "min_separation_m": None if not math.isfinite(self.min_separation) else self.min_separation,
            "separation_margin_m": self.separation_margin,
            "wall_time_s": self.wall_time,
            "vehicles": {
                name: {k: v for k, v in m.items() if k != "coverage_history"} for name, m in per_vehicle.items()
            },
        }

    # ------------------------------------------------------------------ console
    def snapshot(self, trail_points: int = 400) -> ConsoleSnapshot:
        """What the console shows now.

        The map (the shared one, else the first vehicle's), one
        :class:`~merrow.console.VehicleView` per vehicle (NED) and, when the fleet
        divides its work, the vehicle whose share each frontier voxel is in.

        Args:
            trail_points: At most this many trail points per vehicle (evenly thinned).
        """
        from merrow.console import ConsoleSnapshot

        if not self._ready:
            self.setup()
        first = self._members[0].runner
        occupancy = first.engine.map
        assert occupancy is not None
        # The same arrays while the map is unchanged, so the console skips resending them.
        if self._map_cache[0] != occupancy.revision:
            self._map_cache = (occupancy.revision, occupancy.occupied_centers(), occupancy.frontier_centers())
        _, occupied, frontier = self._map_cache
        if not self._structure_built:
            meshes = list(first.simulator.scene.structure_meshes().values())
            import trimesh

            structure = trimesh.util.concatenate(meshes) if meshes else None
            # Concatenating meshes (Trimesh, from structure_meshes) gives a Trimesh.
            assert structure is None or isinstance(structure, trimesh.Trimesh)
            self._structure = structure
            self._structure_built = True
        views = tuple(self._view(member, trail_points) for member in self._members)
        owner = None
        if self.work_shares is not None:
            key = (occupancy.revision, id(self.work_shares))
            if self._owner_cache[0] != key:
                self._owner_cache = (key, self.work_shares.owners(frontier))
            owner = self._owner_cache[1]
        return ConsoleSnapshot(self.t, occupied, frontier, occupancy.resolution, views, self._structure, owner)

    def _view(self, member: _Member, trail_points: int) -> VehicleView:
        from merrow.console import VehicleView
        from merrow.planner.behaviour import status_lines

        runner = member.runner
        engine = runner.engine
        estimate = member.estimate if member.estimate is not None else runner.simulator.state
        eta = runner.simulator.log.states["eta"]
        stride = max(1, int(math.ceil(len(eta) / max(trail_points, 1))))
        trail = np.vstack([eta[::stride, :3], eta[-1:, :3]]) if len(eta) else np.zeros((0, 3))
        planned = sampled = None
        trajectory = engine.motion.trajectory
        if trajectory is not None and trajectory.end_time > self.t:
            planned = np.asarray(trajectory.nodes, dtype=float).reshape(-1, 4)
            times = np.linspace(max(self.t, trajectory.start_time), trajectory.end_time, 60)
            sampled = trajectory.sample_many(times)[0][:, :3]
        suggestions = engine.state.suggestions
        # The rays of the goal being flown, else of the best suggestion.
        highlighted = (
            engine.state.active_goal
            if engine.state.active_goal is not None
            else (suggestions[0].goal if suggestions else None)
        )
        rays = None
        if highlighted is not None:
            key = (tuple(np.round(highlighted, 6)), engine.map.revision)
            if member.rays_key != key:
                member.rays_key, member.rays = key, engine.sensor.visible_rays(engine.map.view, highlighted)
            rays = member.rays
        position = np.asarray(estimate.eta[:3], dtype=float)
        half = np.asarray(runner.config.autonomy.local_box, dtype=float) / 2.0
        return VehicleView(
            name=member.name,
            estimated_pose=np.asarray(estimate.eta, dtype=float),
            true_pose=np.asarray(runner.simulator.state.eta, dtype=float),
            trail=trail,
            planned_path=planned,
            trajectory=sampled,
            status=engine.status(),
            suggestions=tuple(s.presented(rank) for rank, s in enumerate(suggestions)),
            suggestion_breakdowns={s.id: dict(s.breakdown) for s in suggestions},
            selected_rays=rays,
            sampling_box=(position - half, position + half),
            current_ned=np.asarray(estimate.current_ned, dtype=float),
            last_rejection=engine.state.last_rejection,
            behaviour_tree=tuple(status_lines(engine.tree)),
        )


def run_live(
    fleet: FleetRunner,
    console: OperatorConsole,
    speed: float | None = 1.0,
    should_stop: Callable[[], bool] | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    progress: Callable[[float, float], None] | None = None,
) -> dict[str, Any]:
    """Run a fleet with the console.

    Publish a snapshot whenever the console is ready, also between the simulator steps
    of a tick (after each round in which every vehicle moved), and pace the mission to
    ``speed`` times wall time.

    Args:
        fleet: The fleet (set up here if needed).
        console: A started console whose operators the fleet polls.
        speed: Simulated seconds per wall second; None runs as fast as possible.
        should_stop: Polled every tick; True ends the run early (e.g. a test is done).
        clock: Wall clock (s), injectable for tests.
        sleep: Waits (s), injectable for tests.
        progress: Called after every tick with the mission time and the fleet coverage.

    Returns:
        :meth:`FleetRunner.metrics`.
    """
    if speed is not None and not (speed > 0 and math.isfinite(speed)):
        raise ValueError(f"speed: expected simulated s per wall s > 0 (or None), got {speed}")
    if not fleet.ready:
        fleet.setup()
    console.update(fleet.snapshot())
    wall0, sim0 = clock(), fleet.t

    def between_steps() -> None:
        # Every vehicle is at the fleet's time: keep to wall time and publish.
        if speed is not None:
            ahead = (fleet.t - sim0) / speed - (clock() - wall0)
            if ahead > 0:
                sleep(ahead)
        if console.ready():
            console.update(fleet.snapshot())

    while not fleet.done and not (should_stop is not None and should_stop()):
        fleet.step(between_steps)
        if console.ready():
            console.update(fleet.snapshot())
        if progress is not None:
            progress(fleet.t, fleet.coverage.fraction)
    console.update(fleet.snapshot())
    return fleet.metrics()
