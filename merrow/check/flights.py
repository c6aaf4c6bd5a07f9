"""The pieces of one case's run: its scenario, the planner's map, the reference, the flight.

Each step either gives its product or raises :class:`CaseProblemError` with a typed reason
(``config:...``, ``planning:<PathStatus value>``, ``trajectory:...``), which the runner
turns into a failed result; anything else is a programming error.

The planner's map (``spec.map``):

* ``surface``: the structures' true surfaces sampled every 0.1 m (as
  ``benchmarks/motion.py`` does) plus their insides on a 0.4 m grid, as 0.2 m voxels of
  a :class:`~merrow.mapping.collision.CollisionWorld`; all other water is free.
* ``start_view``: what the scenario's depth camera sees from the start pose over a full
  turn of yaw (one frame every 30 degrees, pixels thinned by 2, rays without a return
  clearing 5 m), fused into an OctoMap and turned into a collision world with the
  default rule: unknown water is an obstacle, except around the start.
* ``file``: a saved OctoMap ``.bt``, turned into a collision world the same way.

Planning uses :class:`~merrow.planner.paths.PathPlanner` with the mission defaults
(:class:`~merrow.planner.path_types.PlannerSettings`, its iteration caps make plans
independent of the machine's speed) seeded from the case's seed, over the scenario's
bounds and seabed; trajectories are :func:`~merrow.control.checked_trajectory.build_checked_trajectory`
re-checked against the same planner (bounds, depth limits, margin).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from merrow.check.case import CaseSpec
from merrow.check.criteria import FlightRecord
from merrow.check.references import SampledTrajectory, read_trajectory
from merrow.config import ConfigError, ScenarioConfig, load_scenario
from merrow.frames import FloatArray, Pose
from merrow.mapping.collision import CollisionSettings, CollisionWorld
from merrow.planner.path_types import PlannerSettings
from merrow.planner.paths import PathPlanner
from merrow.types import ReferenceSample, Trajectory

__all__ = [
    "CaseProblemError",
    "Chain",
    "build_map",
    "build_reference",
    "fly",
    "load_case_scenario",
    "make_planner",
    "start_pose",
    "view_map",
]

RESOLUTION = 0.2
"""Voxel size (m) of the planner's map."""
SURFACE_SPACING = 0.1
"""Spacing (m) of the surface samples of the ``surface`` map."""
INTERIOR_SPACING = 0.4
"""Grid step (m) of the points filling the structures' insides in the ``surface`` map."""
VIEW_STEP_DEG = 30.0
"""Yaw step (deg) of the ``start_view`` frames."""
CLEARANCE_SERIES_RATE = 1.0
"""Rate (Hz) of the clearance samples of the time series."""


class CaseProblemError(Exception):
    """A case that cannot run, with its typed reason and a one-line message."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(f"{reason}: {message}")
        self.reason = reason
        self.message = " ".join(message.split())


def load_case_scenario(spec: CaseSpec) -> ScenarioConfig:
    """The case's scenario with its overrides (start, current, vehicle variant, ``set``)."""
    try:
        return load_scenario(spec.scenario, spec.overrides)
    except ConfigError as exc:
        more = f" (and {len(exc.problems) - 1} more)" if len(exc.problems) > 1 else ""
        raise CaseProblemError("config:scenario", exc.problems[0] + more) from None


def start_pose(scenario: ScenarioConfig) -> FloatArray:
    """The scenario's initial pose as ``[x, y, z, yaw]`` (NED m, rad)."""
    start = scenario.initial_pose
    return np.array([*start.position, math.radians(start.rpy_deg[2])], dtype=float)


def _surface_world(scenario: ScenarioConfig, scene: Any, seed: int) -> CollisionWorld:
    surface = scene.surface_samples(SURFACE_SPACING, scenario.bounds, seed=seed)
    lo, hi = np.asarray(scenario.bounds.min), np.asarray(scenario.bounds.max)
    axes = [np.arange(a, b + 1e-9, INTERIOR_SPACING) for a, b in zip(lo, hi, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    inside = grid[scene.inside(grid) >= 0]
    points = np.vstack([surface.points, inside])
    return CollisionWorld.from_points(points, RESOLUTION, scenario.vehicle.size, CollisionSettings())


def view_map(scenario: ScenarioConfig, scene: Any, start: FloatArray, seed: int) -> Any:
    """The OccupancyMap of the ``start_view`` map: the depth camera turned once on the spot at ``start``."""
    from merrow.mapping.occupancy import MapSettings, OccupancyMap, thinned_frame
    from merrow.planner.settings import MappingSettings
    from merrow.sim.depth_camera import DepthCamera

    mapping = MappingSettings()
    occupancy = OccupancyMap(MapSettings.from_bounds(scenario.bounds, mapping))
    camera = DepthCamera(scenario.sensors.depth_camera, scene, seed, visibility=scenario.water.visibility)
    for k in range(int(round(360.0 / VIEW_STEP_DEG))):
        yaw = start[3] + math.radians(k * VIEW_STEP_DEG)
        frame = camera.capture(0.0, Pose(start[:3].copy(), np.array([0.0, 0.0, yaw])))
        occupancy.insert_depth_frame(thinned_frame(frame, mapping.pixel_stride), clearing_range=mapping.clearing_range)
    return occupancy


def _map_world(scenario: ScenarioConfig, occupancy: Any, start: FloatArray) -> CollisionWorld:
    world = CollisionWorld(scenario.vehicle.size, CollisionSettings())
    world.update_from_map(occupancy, vehicle_positions=start[None, :3])
    return world


def build_map(spec: CaseSpec, scenario: ScenarioConfig, scene: Any, start: FloatArray) -> CollisionWorld:
    """The planner's collision world of the case (see the module docstring)."""
    kind = spec.map.get("kind", "surface")
    if kind == "surface":
        return _surface_world(scenario, scene, spec.seed)
    if kind == "start_view":
        return _map_world(scenario, view_map(scenario, scene, start, spec.seed), start)
    if kind == "file":
        from merrow.mapping.occupancy import MapSettings, OccupancyMap
        from merrow.mapping.octomap_io import MapFileError

        try:
            occupancy = OccupancyMap.from_file(spec.map["path"], MapSettings.from_bounds(scenario.bounds))
        except (OSError, ValueError, MapFileError) as exc:
            raise CaseProblemError("config:map", f"{spec.map['path']}: {exc}") from None
        return _map_world(scenario, occupancy, start)
    raise CaseProblemError("config:map", f"map: expected surface, start_view or file, got {kind!r}")


def make_planner(world: CollisionWorld, scenario: ScenarioConfig, seed: int) -> PathPlanner:
    """The case's path planner: mission defaults, seeded from the case's seed."""
    seabed = scenario.water.depth if scenario.water.seabed else None
    try:
        return PathPlanner.from_bounds(world, scenario.bounds, PlannerSettings(seed=seed + 1), seabed_depth=seabed)
    except ValueError as exc:  # no volume left between the depth limits
        raise CaseProblemError("config:bounds", str(exc)) from None


class Chain:
    """Trajectories flown one after the other (each starting where the previous ended); a :class:`Trajectory`."""

    def __init__(self, parts: list[Any]) -> None:
        self.parts = parts
        self._ends = [float(p.start_time + p.duration) for p in parts]

    @property
    def start_time(self) -> float:
        """Start of the first part (s)."""
        return float(self.parts[0].start_time)

    @property
    def duration(self) -> float:
        """From the first part's start to the last part's end (s)."""
        return self._ends[-1] - self.start_time

    def sample(self, t: float) -> ReferenceSample:
        """The active part's reference at ``t`` (s)."""
        k = min(int(np.searchsorted(self._ends, t, side="left")), len(self.parts) - 1)
        sample: ReferenceSample = self.parts[k].sample(t)
        return sample


def _checked(waypoints: FloatArray, scenario: ScenarioConfig, planner: PathPlanner, **kwargs: Any) -> Any:
    from merrow.control.checked_trajectory import build_checked_trajectory
    from merrow.control.trajectory import TrajectoryError

    try:
        checked = build_checked_trajectory(waypoints, scenario.vehicle.limits, planner, **kwargs)
    except TrajectoryError as exc:
        raise CaseProblemError("trajectory:error", str(exc)) from None
    if not checked.valid:
        _invalid(planner, checked.check.first_invalid_time, checked.check.first_invalid_position)
    return checked.trajectory


def _invalid(planner: PathPlanner, t: float | None, pose: FloatArray | None) -> None:
    assert pose is not None
    where = np.round(pose, 2).tolist()
    if not planner.in_bounds(pose[:3]):
        raise CaseProblemError(
            "trajectory:out_of_bounds", f"the trajectory leaves the bounds at t={t:.2f} s at {where}"
        )
    raise CaseProblemError("trajectory:in_collision", f"the trajectory enters the margin at t={t:.2f} s at {where}")


def _goals_reference(poses: FloatArray, start: FloatArray, scenario: ScenarioConfig, planner: PathPlanner) -> Chain:
    parts: list[Any] = []
    here, t = start, 0.0
    for goal in poses:
        result = planner.plan(here, goal)
        if not result.solved:
            raise CaseProblemError(f"planning:{result.status.value}", result.message or result.status.value)
        part = _checked(result.waypoints, scenario, planner, start_time=t, unchecked_lead=int(result.backed_out))
        parts.append(part)
        here, t = result.waypoints[-1], part.end_time
    return Chain(parts)


def _recorded_reference(path: str, planner: PathPlanner) -> SampledTrajectory:
    try:
        reference = read_trajectory(path)
    except (OSError, ValueError) as exc:
        raise CaseProblemError("config:trajectory", f"{path}: {exc}") from None
    times = np.arange(reference.start_time, reference.start_time + reference.duration + 1e-9, 0.05)
    poses = np.array([reference.sample(t).position for t in times])
    bad = planner.in_collision_batch(poses[:, :3], poses[:, 3])
    if np.any(bad):
        i = int(np.argmax(bad))
        _invalid(planner, float(times[i]), poses[i])
    return reference


def build_reference(spec: CaseSpec, scenario: ScenarioConfig, planner: PathPlanner, start: FloatArray) -> Trajectory:
    """The reference the case flies, planned and checked (see the module docstring)."""
    kind = spec.fly.get("kind")
    if kind == "goals":
        return _goals_reference(np.asarray(spec.fly["poses"], dtype=float).reshape(-1, 4), start, scenario, planner)
    if kind == "waypoints":
        poses = np.vstack([start, np.asarray(spec.fly["poses"], dtype=float).reshape(-1, 4)])
        return _checked(poses, scenario, planner)
    if kind == "trajectory":
        return _recorded_reference(str(spec.fly["path"]), planner)
    raise CaseProblemError("config:fly", f"fly: expected goals, waypoints or trajectory, got {kind!r}")


def fly(
    spec: CaseSpec, scenario: ScenarioConfig, scene: Any, reference: Trajectory, log_dir: Path | None = None
) -> FlightRecord:
    """Fly the reference plus the settle time in the closed-loop simulator and record it.

    The simulator, controller and estimator are built as ``merrow sim`` builds them
    (:mod:`merrow.wiring`), seeded with the case's seed; the depth camera is off (nothing
    maps during the flight), contact and clearance are measured. With ``log_dir`` the
    flight's run log (``log.mcap``, every channel of :mod:`merrow.sim.mcap_recorder`) and
    the scenario it flew (``config.resolved.yaml``, what ``merrow replay`` reads) go there.
    """
    from merrow import __version__
    from merrow.config.overrides import write_resolved
    from merrow.control.mpc import MPCController
    from merrow.sim.recording import MCAP_NAME, McapRecorder
    from merrow.sim.simulator import Simulator, SimulatorSettings
    from merrow.wiring import controller_rate, make_controller, make_estimator

    rate = controller_rate(spec.controller, scenario)
    simulator = Simulator(
        scenario, seed=spec.seed, settings=SimulatorSettings(controller_rate=rate, depth_camera=False)
    )
    try:
        simulator.controller = make_controller(spec.controller, scenario, simulator.model)
        simulator.estimator = make_estimator(spec.estimator, scenario, simulator.model)
    except ValueError as exc:
        raise CaseProblemError("config:stack", str(exc)) from None
    if isinstance(simulator.controller, MPCController):
        simulator.controller.trajectory = reference  # the MPC previews the reference over its horizon
    simulator.setup(scene)
    recorder = None
    if log_dir is not None:
        log_dir.mkdir(parents=True, exist_ok=True)
        write_resolved(scenario, log_dir, __version__)
        recorder = McapRecorder(log_dir / MCAP_NAME)
        run = {"run_kind": "check", "case": spec.case_id, "controller": spec.controller, "estimator": spec.estimator}
        recorder.attach(simulator, run)
        recorder.write_scene(scene.structure_meshes())
    try:
        record = _flight(spec, scenario, scene, reference, simulator, rate, recorder)
    finally:
        if recorder is not None:
            recorder.close()
    return record


def _flight(
    spec: CaseSpec,
    scenario: ScenarioConfig,
    scene: Any,
    reference: Trajectory,
    simulator: Any,
    rate: float,
    recorder: Any,
) -> FlightRecord:
    end = float(reference.start_time + reference.duration)
    steps = int(round((end + spec.settle_time) / simulator.dt))
    period = max(1, int(round(1.0 / (rate * simulator.dt))))
    clearance_every = max(1, int(round(1.0 / (CLEARANCE_SERIES_RATE * simulator.dt))))
    size = np.asarray(scenario.vehicle.size, dtype=float)
    rows: dict[str, list[Any]] = {k: [] for k in ("t", "eta", "ref", "est", "cov", "thrust")}
    clearance_t: list[float] = []
    clearance: list[float] = []
    with_covariance = simulator.estimator is not None
    for k in range(steps):
        try:
            result = simulator.step(reference)
        except FloatingPointError as exc:  # the vehicle state blew up: a problem of the case's setup
            raise CaseProblemError("simulation:diverged", str(exc)) from None
        if recorder is not None:
            recorder(result)
        if k % clearance_every == 0:
            clearance_t.append(result.t)
            clearance.append(float(scene.vehicle_clearance(Pose.from_eta(result.eta), size)))
        if k % period:
            continue
        rows["t"].append(result.t)
        rows["eta"].append(result.eta)
        rows["ref"].append(reference.sample(result.t).position)
        rows["est"].append(result.estimate.eta[:3])
        covariance = result.estimate.position_covariance
        with_covariance = with_covariance and covariance is not None
        rows["cov"].append(covariance if covariance is not None else np.eye(3))
        rows["thrust"].append(result.thrust)
    eta = np.array(rows["eta"])
    thrust = np.array(rows["thrust"])
    model = simulator.model
    saturated = np.any(
        (thrust >= np.asarray(model.thrust_max) - 1e-6) | (thrust <= np.asarray(model.thrust_min) + 1e-6), axis=1
    )
    status = getattr(simulator.controller, "status", None)
    final = reference.sample(end).position
    return FlightRecord(
        t=np.array(rows["t"]),
        position=eta[:, :3],
        yaw=eta[:, 5],
        reference=np.array(rows["ref"]),
        estimate=np.array(rows["est"]),
        covariance=np.array(rows["cov"]) if with_covariance else None,
        thrust=thrust,
        saturated=saturated,
        clearance_t=np.array(clearance_t),
        clearance=np.array(clearance),
        collisions=len(simulator.log.collisions),
        min_clearance=simulator.min_clearance,
        mpc_failures=int(getattr(status, "failures", 0)),
        mpc_overruns=int(getattr(status, "overruns", 0)),
        reference_end=end,
        final_pose=np.asarray(final, dtype=float),
    )
