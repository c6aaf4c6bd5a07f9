"""The autonomy engine: map -> viewpoints -> suggestions -> operator/timeout -> safe motion.

:class:`AutonomyEngine` holds everything the robot needs to explore a structure with
an operator and nothing of the simulator, so the same object runs against a real
vehicle: the caller feeds it depth frames (at the estimated camera pose) and state
estimates, ticks it with the mission time, and samples :meth:`AutonomyEngine.reference`
for the controller. Each tick runs the behaviour tree of
:mod:`merrow.planner.behaviour` once.

The strategies (:mod:`merrow.planner.strategies`) decide where to look next; all three
share the map, the simulated sensor, the motion layer and the limits.

One refinement of the paper's frontier score: a frontier voxel that was in view from
two reached viewpoints and is still a frontier (occluded, seen only at grazing angles,
beyond what the camera resolves) no longer counts as information. Without it such
voxels keep the mission wandering between viewpoints that learn nothing new.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
import py_trees

from merrow.control.vehicle_model import VehicleModel
from merrow.frames import FloatArray, Pose, wrap_angle
from merrow.mapping.collision import CollisionWorld
from merrow.mapping.occupancy import MapSettings, OccupancyMap, thinned_frame
from merrow.planner.arbitration import Arbiter, DecisionKind, Mode
from merrow.planner.behaviour import build_tree
from merrow.planner.candidates import FlownGoals, flown_goal, flyable_sets, near_any, unseen_goal_steps
from merrow.planner.engine_records import CycleRecord, EngineEvent, EngineState
from merrow.planner.lookahead import Lookahead
from merrow.planner.monitor import MonitorVerdict, RuntimeMonitor, estimate_start, margin_in_force
from merrow.planner.operators import MissionStatus, Operator
from merrow.planner.path_types import PathStatus
from merrow.planner.paths import PathPlanner
from merrow.planner.replanning import MotionMode, SafeMotion
from merrow.planner.sensor_model import SimulatedSensor
from merrow.planner.settings import AutonomySettings, MappingSettings, MotionSettings
from merrow.planner.strategies import Strategy, make_strategy
from merrow.planner.suggestions import Suggestion
from merrow.planner.utility import HeadingFeasibility
from merrow.planner.viewpoints import CameraGeometry, ViewpointSet
from merrow.types import Bounds, CameraIntrinsics, DepthFrame, ReferenceSample, VehicleState

logger = logging.getLogger(__name__)


class AutonomyEngine:
    """Explores a structure with an operator, on the safe motion layer.

    Built in one step, connected at the start state: the map (or the given shared one),
    the collision world, the planner, the motion layer and the behaviour tree exist
    from construction on; :meth:`ingest_depth` and :meth:`tick` run it. The water the
    vehicle occupies at the start is marked free in the map.

    Args:
        autonomy: Strategy, viewpoints, utility, suggestions and arbitration.
        mapping: The occupancy map and how depth frames feed it.
        motion: Collision checks, planning, replanning and arrival.
        operator: Who may command the robot.
        model: The vehicle model (current feasibility; its parameters give the vehicle
            size and motion limits).
        intrinsics: The depth camera's pinhole model.
        camera_mount: Camera pose in the body frame.
        bounds: The exploration volume, NED (m).
        start: The vehicle state at the start.
        seabed_depth: Depth of a flat seabed (m) for the planner's seabed clearance, or None.
        seed: Seed of the viewpoint sampling; the planner uses ``seed + 1`` unless its
            settings give a seed.
        occupancy_map: An existing map to use (e.g. one shared by a fleet); None
            creates this engine's own.
    """

    def __init__(
        self,
        autonomy: AutonomySettings,
        mapping: MappingSettings,
        motion: MotionSettings,
        *,
        operator: Operator,
        model: VehicleModel,
        intrinsics: CameraIntrinsics,
        camera_mount: Pose,
        bounds: Bounds,
        start: VehicleState,
        seabed_depth: float | None = None,
        seed: int = 0,
        occupancy_map: OccupancyMap | None = None,
    ) -> None:
        self.autonomy = autonomy
        self.mapping = mapping
        self.motion_settings = motion
        self.operator = operator
        self.model = model
        self.strategy: Strategy = make_strategy(autonomy.strategy)
        frontier = (
            mapping.frontier
            if self.strategy.frontier_rule is None
            else replace(mapping.frontier, rule=self.strategy.frontier_rule)
        )
        self.map_settings = replace(MapSettings.from_bounds(bounds, mapping), frontier=frontier)
        self.collision_settings = motion.collision
        planner_seed = motion.planner.seed if motion.planner.seed is not None else seed + 1
        self.planner_settings = replace(motion.planner, seed=planner_seed)
        self.sensor = SimulatedSensor(intrinsics, camera_mount, autonomy.sensor)
        self.camera = CameraGeometry.from_mount(camera_mount)
        arbitration = replace(autonomy, timeout=0.0, start_autonomous=True) if not self.strategy.shared else autonomy
        self.arbiter = Arbiter(arbitration)
        self.rng = np.random.default_rng(seed)
        self.state = EngineState()
        self.estimate = start
        """The latest state estimate."""
        self.cycle = 0
        """Number of suggestion cycles run."""
        self._last_cycle = -math.inf
        self._last_world_update = -math.inf
        self._low_information = 0
        self._failed_goals: list[FloatArray] = []
        self._arrived_at: float | None = None
        self._last_mode = self.arbiter.mode
        self._world_revision = -1
        self._t = 0.0
        self._low_information_reason = ""
        self.empty_frames = 0
        """Depth frames that saw nothing within range (not inserted)."""
        self.frames_offered = 0
        """Depth frames given to :meth:`ingest_depth` (every ``mapping.insert_every``-th is used)."""
        self._mapped = False
        self._feasibility = HeadingFeasibility(model, autonomy.current_margin)
        self._flown: FlownGoals = []
        self.claimed_goals: Callable[[], Sequence[FloatArray]] | None = None
        """Goals ``[x, y, z, yaw]`` other vehicles have chosen (a fleet sets this):
        viewpoints within :attr:`claim_radius` of one are not offered."""
        self.claim_radius = 0.0
        """Radius (m) around a claimed goal in which viewpoints are dropped."""
        self.dynamic_obstacles: Callable[[], FloatArray] | None = None
        """Extra obstacle points (N, 3) NED, e.g. other vehicles and their planned
        trajectories; read at every collision world rebuild (then done every period)."""

        self.map = occupancy_map if occupancy_map is not None else OccupancyMap(self.map_settings)
        self.examined = np.zeros(self.map.view.shape, dtype=np.uint8)
        """Per voxel: reached viewpoints that had it in view as a frontier voxel."""
        # The vehicle at any heading, with its margin and the planner's padding.
        self.vehicle_size = tuple(float(v) for v in model.config.size)
        length, width, height = self.vehicle_size
        half_diagonal = float(np.hypot(length, width)) / 2.0
        self.clearance_radius = (
            half_diagonal
            + motion.collision.margin
            + self.planner_settings.planning_padding
            + self.map_settings.resolution
        )
        """Horizontal distance (m) from the vehicle centre at which it clears an obstacle at any heading."""
        # The water the vehicle's box grown by the planner's margin covers at any heading:
        # horizontally the half diagonal of the grown box (not of the bare one), plus one
        # voxel so every voxel that box touches is carved.
        grow = motion.collision.margin + self.planner_settings.planning_padding
        reach = float(np.hypot(0.5 * length + grow, 0.5 * width + grow))
        res = self.map_settings.resolution
        self._carve_half_extents = np.array([reach + res, reach + res, 0.5 * height + grow + res])
        self.map.mark_free_box(start.eta[:3], self._carve_half_extents)
        self.world = CollisionWorld(self.vehicle_size, self.collision_settings)
        self.margin = motion.collision.margin
        """The collision margin in force (m): the configured one plus ``k * sigma``, quantised."""
        planner = PathPlanner.from_bounds(self.world, bounds, self.planner_settings, seabed_depth)
        self.lookahead = Lookahead(
            self.map.view,
            self.vehicle_size,
            lambda: self.margin,
            motion.lookahead,
            lambda: self.collision_settings.unknown_clearance_at(self.margin),
            intrinsics.horizontal_fov,
        )
        self.motion = SafeMotion(planner, model.config.limits, motion.replan, self.lookahead)
        self.runtime_monitor = RuntimeMonitor(motion.monitor)
        self._replan_at: float | None = None
        self._retries = 0
        self._hold_pose = self._pose4(start)
        self.state.visited.append(start.eta[:3].copy())
        self.tree = build_tree(self)
        self.tree.setup()

    @staticmethod
    def _pose4(state: VehicleState) -> FloatArray:
        return np.array([state.eta[0], state.eta[1], state.eta[2], state.eta[5]])

    def ingest_depth(self, frame: DepthFrame, camera_pose: Pose) -> None:
        """Insert a depth frame seen from ``camera_pose`` (the estimated camera pose).

        Only every ``mapping.insert_every``-th frame offered is inserted (the first one
        included); its pixels are thinned by ``mapping.pixel_stride`` before insertion.
        Pixels without a return clear their ray up to ``mapping.clearing_range``.
        """
        self.frames_offered += 1
        if (self.frames_offered - 1) % self.mapping.insert_every != 0:
            return
        returns = np.isfinite(frame.depth)
        if not returns.any():
            self.empty_frames += 1  # nothing within range: open water (it may still clear)
            if self.mapping.clearing_range <= 0 or not np.isposinf(frame.depth).any():
                return
        frame = thinned_frame(frame, self.mapping.pixel_stride, camera_pose)
        self.map.insert_depth_frame(frame, clearing_range=self.mapping.clearing_range)

    def tick(self, t: float, estimate: VehicleState) -> py_trees.common.Status:
        """Run the behaviour tree once at mission time ``t`` with the latest estimate."""
        self.estimate = estimate
        self._t = t
        self._update_margin()
        position = estimate.eta[:3]
        if np.linalg.norm(position - self.state.visited[-1]) >= 1.0:
            self.state.visited.append(position.copy())
        # The water the vehicle (with its margin) is in cannot be solid: without this, a
        # forward-looking camera never sees the water behind and beside the vehicle, and
        # under "unknown is obstacle" the vehicle could not go back the way it came.
        self.map.mark_free_box(position, self._carve_half_extents, only_unknown=True)
        self.tree.tick()
        return self.tree.root.status

    def reference(self, t: float) -> ReferenceSample:
        """The reference for the controller at time ``t``: the trajectory, or hold station."""
        ref = self.motion.reference(t)
        if ref is not None:
            return ref
        hold = self._hold_pose
        return ReferenceSample(t, hold.copy(), np.zeros(4), np.zeros(4))

    def _update_margin(self) -> None:
        """Grow the margin in force with the estimate's position sigma (quantised; the obstacles are shared)."""
        m = self.motion_settings
        margin = margin_in_force(m, self.margin, self.estimate.position_std)
        if abs(margin - self.margin) < 1e-9:
            return
        self.margin = margin
        planner = self.motion.planner
        planner.world = self.world if margin <= m.collision.margin else self.world.with_margin(margin)
        self.log("margin", f"margin {margin:.2f} m (position sigma {self.estimate.position_std:.3f} m)")

    def _estimate_start(self, t: float) -> ReferenceSample:
        return estimate_start(t, self.estimate, self.motion.reference(t))

    def _replan_start(self, t: float) -> ReferenceSample | None:
        """The estimated state when it is far from the reference, else None (start from the reference)."""
        ref = self.motion.reference(t)
        if ref is None:
            return None
        error = float(np.linalg.norm(self.estimate.eta[:3] - ref.position[:3]))
        return self._estimate_start(t) if error > self.motion_settings.monitor.replan_from_estimate else None

    def monitor(self, t: float, estimate: VehicleState) -> MonitorVerdict | None:
        """Check the estimated state at mission time ``t``; call it every control period.

        The estimated vehicle box (with the margin in force) is checked against the
        collision world, the tracking error against its bound. On a violation the
        vehicle stops on the safest stop candidate from the estimated state (a
        ``safety`` event when even that enters the margin) and replans from the
        estimate once stopped.

        Returns:
            The verdict (None when the monitor is off).
        """
        settings = self.motion_settings.monitor
        if not settings.enabled:
            return None
        self.estimate = estimate
        self._update_margin()
        world = self.motion.planner.world
        ref = self.motion.reference(t)
        verdict = self.runtime_monitor.check(t, estimate, ref, world)
        if verdict.entered_margin:
            self.state.estimated_clearance_violations += 1
        if not verdict.violated or t < self.runtime_monitor.quiet_until or self.state.finished:
            return verdict
        if (
            not verdict.tracking_exceeded
            and ref is not None
            and verdict.tracking_error <= settings.replan_from_estimate
            and world.in_collision(ref.position[:3], float(ref.position[3]))
        ):
            return verdict  # on track on a plan that backs out of the margin (the only kind that starts in it)
        self._t = max(self._t, t)
        start = self._estimate_start(t)
        update = self.motion.emergency_stop(start, self.runtime_monitor.came_from)
        assert update.trajectory is not None
        self.state.monitor_stops += 1
        if verdict.tracking_exceeded:
            self.state.tracking_violations += 1
        self.runtime_monitor.quiet_until = update.trajectory.end_time + settings.cooldown
        self._replan_at = update.trajectory.end_time if self.state.active_goal is not None else None
        self.log("monitor", f"{verdict.describe()}: {update.reason}")
        if not update.safe:
            self.state.safety_events += 1
            self.log("safety", update.reason)
        return verdict

    @property
    def time(self) -> float:
        """Mission time of the current tick (s)."""
        return self._t

    def log(self, what: str, detail: str) -> None:
        """Add an entry to the engine's log."""
        self.state.events.append(EngineEvent(self._t, what, detail))
        logger.info("t=%.1f %s: %s", self._t, what, detail)

    def update_world(self) -> None:
        """Rebuild the collision world from the map when due and the map changed."""
        t = self._t
        dynamic = self.dynamic_obstacles is not None
        if t - self._last_world_update < self.motion_settings.collision_update_period or (
            not dynamic and self.map.revision == self._world_revision
        ):
            return
        self._last_world_update = t
        self._world_revision = self.map.revision
        extra = self.dynamic_obstacles() if self.dynamic_obstacles is not None else None
        # The water the vehicle has been in, and is in now, cannot be solid.
        self.world.update_from_map(
            self.map, np.vstack([self.state.visited, self.estimate.eta[:3]]), extra_obstacles=extra
        )

    def suggestion_due(self) -> bool:
        """True when a new suggestion cycle should run.

        That is every cycle period, and right after arriving at a viewpoint.
        """
        return self._t - self._last_cycle >= self.autonomy.cycle_period

    def run_suggestion_cycle(self) -> None:
        """Generate, evaluate and rank viewpoints; present the suggestions."""
        started = time.perf_counter()
        self._last_cycle = self._t
        self.cycle += 1
        sets = self._candidate_sets()
        suggestions, information = self.strategy.rank(self, sets)
        suggestions = [self._flown_goal(s) for s in suggestions]
        self.state.suggestions = suggestions
        candidates = sum(len(s) for s in sets)
        elapsed = (time.perf_counter() - started) * 1e3
        self.state.cycles.append(CycleRecord(self._t, candidates, elapsed, information, len(suggestions)))
        mapped = self._mapped
        informative = self.strategy.informative(self, information, suggestions)
        if informative:
            self._low_information = 0
        elif self.motion.mode is not MotionMode.FOLLOWING:
            # Judged from where the vehicle stopped, not from mid-transit views.
            self._low_information += 1
        if not mapped and self._low_information >= self.autonomy.low_information_cycles:
            self._low_information_reason = "no structure in view: nothing has been mapped"
        else:
            self._low_information_reason = f"no suggestion sees {self.autonomy.min_frontier_seen} or more new voxels"
        self.operator.present(self.status(), [s.presented(rank) for rank, s in enumerate(suggestions)])

    def status(self) -> MissionStatus:
        """What the operator is shown of the mission now."""
        return MissionStatus(
            self._t, self.arbiter.mode.value, self.arbiter.seconds_to_autonomy(self._t), self.state.active_goal
        )

    def _failed(self, goal: FloatArray) -> bool:
        return bool(self._failed_mask(goal[None, :])[0])

    def _failed_mask(self, poses: FloatArray) -> np.ndarray:
        """Which poses (N, 4) lie within 0.5 m of a goal already flown or refused."""
        return near_any(poses, self._failed_goals, 0.5)

    def _candidate_sets(self) -> list[ViewpointSet]:
        """The strategy's viewpoint sets, keeping only viewpoints the motion layer can fly to.

        See :func:`merrow.planner.candidates.flyable_sets`; the goals flown for the kept
        viewpoints are kept for :meth:`_flown_goal`.
        """
        occupied = self.map.occupied_centers()
        self._mapped = len(occupied) > 0
        sets = self.strategy.candidate_sets(self, occupied)

        def excluded(poses: FloatArray) -> np.ndarray:
            return self._failed_mask(poses) | self._claimed(poses)

        out, self._flown = flyable_sets(sets, self.motion.planner, self.map, self.estimate.eta, excluded)
        return out

    def _flown_goal(self, suggestion: Suggestion) -> Suggestion:
        """The suggestion with its goal replaced by the goal flown for its viewpoint (see :meth:`_candidate_sets`)."""
        return flown_goal(self._flown, suggestion)

    def _claimed(self, poses: FloatArray) -> np.ndarray:
        """Which poses (N, 4) lie within ``claim_radius`` of a goal another vehicle chose."""
        claimed = list(self.claimed_goals()) if self.claimed_goals is not None else []
        return near_any(poses, claimed, self.claim_radius)

    def feasibility(self, yaws: FloatArray) -> FloatArray:
        """Current feasibility factor in [0, 1] of each heading (rad) in the estimated current."""
        return self._feasibility(yaws, self.estimate.current_ned)

    def low_information(self) -> bool:
        """True when the last cycles found nothing worth seeing."""
        return self._low_information >= self.autonomy.low_information_cycles

    def arbitrate(self) -> None:
        """Poll the operator, let the arbiter decide, and act on the decision."""
        t = self._t
        commands = self.operator.poll(t)
        self._drop_claimed_suggestions()
        presented = [s.presented(rank) for rank, s in enumerate(self.state.suggestions)]
        busy = self.motion.mode is MotionMode.FOLLOWING
        decision = self.arbiter.step(t, commands, presented, busy, self.goal_problem)
        if self.arbiter.mode is not self._last_mode:
            if {self.arbiter.mode, self._last_mode} == {Mode.SHARED, Mode.AUTONOMOUS}:
                self.state.mode_switches += 1
            self.log("mode", f"{self._last_mode.value} -> {self.arbiter.mode.value}")
            self._last_mode = self.arbiter.mode
        if decision.kind is DecisionKind.GO:
            if decision.goal is None:
                raise RuntimeError("the arbiter decided GO without a goal")
            self._go(decision.goal, decision.origin or "autonomous", decision.suggestion_id)
        elif decision.kind is DecisionKind.HOLD:
            self._hold()
        elif decision.kind is DecisionKind.FINISH:
            self.finish("operator finished the mission")

    def _drop_claimed_suggestions(self) -> None:
        # Another vehicle may have chosen a goal since this engine's cycle (earlier in
        # the same tick): suggestions near it must not be flown, nor offered.
        if self.claimed_goals is None or self.claim_radius <= 0 or not self.state.suggestions:
            return
        claimed = self._claimed(np.array([s.goal for s in self.state.suggestions]))
        if claimed.any():
            dropped = [s.id for s, c in zip(self.state.suggestions, claimed, strict=True) if c]
            self.state.suggestions = [s for s, c in zip(self.state.suggestions, claimed, strict=True) if not c]
            self.log("claimed", f"dropped {dropped}: another vehicle chose a goal within {self.claim_radius:g} m")

    def goal_problem(self, goal: FloatArray) -> str | None:
        """Why a suggestion's goal ``[x, y, z, yaw]`` (NED) should no longer be flown, or None.

        It should not when it was flown or refused already, or another vehicle claimed it.
        """
        goal = np.asarray(goal, dtype=float)
        if self._failed(goal):
            return "a goal within 0.5 m was already flown or refused"
        if self._claimed(goal[None, :])[0]:
            return f"another vehicle chose a goal within {self.claim_radius:g} m"
        return None

    def _start_reference(self) -> ReferenceSample | FloatArray:
        """Where a new plan starts: the reference (continuity), or the estimate when it is far from it."""
        ref = self.motion.reference(self._t)
        if ref is None:
            return self._pose4(self.estimate)
        from_estimate = self._replan_start(self._t)
        return from_estimate if from_estimate is not None else ref

    def _go(self, goal: FloatArray, origin: str, suggestion_id: str | None) -> None:
        self._replan_at = None
        self._retries = 0
        start = self._start_reference()
        update = self.motion.set_goal(self._t, goal, start)
        label = suggestion_id or "operator goal"
        path = update.path
        if origin == "operator_inject" and path is not None and path.status is PathStatus.GOAL_IN_UNKNOWN:
            # An operator's goal in water no sensor has cleared: go as far as the cleared
            # water reaches, facing the goal, so the camera looks into what is unseen.
            # Failing that, turn on the spot to face it.
            for step, what in unseen_goal_steps(goal, self._pose4(self.estimate), path.alternative_goal):
                attempt = self.motion.set_goal(self._t, step, start)
                if attempt.mode is MotionMode.FOLLOWING:
                    self.log("edge", f"{label} {np.round(goal, 2).tolist()} lies in unseen water: {what}")
                    goal, update = step, attempt
                    break
        if update.mode is MotionMode.FOLLOWING:
            self.state.active_goal = np.asarray(goal, dtype=float).copy()
            self.state.active_origin = origin
            self.state.goals.append((self._t, self.state.active_goal, origin))
            self._arrived_at = None
            if origin != "autonomous":
                self._low_information = 0  # the operator wants more: judge afresh from there
            if origin == "operator_inject":
                self.state.last_rejection = None
            self.log("goal", f"{origin}: {label} -> {np.round(goal, 2).tolist()}")
            return
        reason = update.reason or "no path"
        self.motion.hold(self._t)  # refused: do not keep replanning towards it
        self._failed_goals.append(np.asarray(goal, dtype=float))
        self.state.suggestions = [s for s in self.state.suggestions if not self._failed(s.goal)]
        self.state.active_goal = None
        if origin == "operator_inject":
            self.state.last_rejection = reason
        self.arbiter.goal_failed(self._t, reason)
        self.log("refused", f"{origin}: {label}: {reason}")

    def _hold(self) -> None:
        self.motion.hold(self._t)
        self.state.active_goal = None
        self.log("hold", "holding station")

    def execute(self) -> py_trees.common.Status:
        """Follow the trajectory and keep it safe; RUNNING while flying, SUCCESS when idle."""
        t = self._t
        if self._replan_at is not None and self.motion.mode is MotionMode.HOLDING:
            if t < self._replan_at:
                return py_trees.common.Status.RUNNING  # the monitor's stop is being flown
            self._replan_at = None
            if self.state.active_goal is not None:
                self._replan_to_active(self._estimate_start(t), "after a monitor stop")
        update = self.motion.update(t, self._replan_start(t))
        if update.replanned:
            self.log("replan", update.reason)
            if not update.safe:
                self.state.safety_events += 1
                self.log("safety", update.reason)
            if update.mode is MotionMode.HOLDING and self.state.active_goal is not None:
                self._goal_failed(update.reason)
        if self.motion.mode is MotionMode.FOLLOWING:
            return py_trees.common.Status.RUNNING
        if self.motion.mode is MotionMode.ARRIVED and self.state.active_goal is not None:
            return self._arrival(t)
        return py_trees.common.Status.SUCCESS

    def _goal_failed(self, reason: str) -> None:
        assert self.state.active_goal is not None
        self._failed_goals.append(self.state.active_goal)
        self.arbiter.goal_failed(self._t, reason)
        self.state.active_goal = None

    def _replan_to_active(self, start: ReferenceSample, why: str) -> None:
        """Plan again to the active goal from ``start``; the goal fails when no way is found."""
        assert self.state.active_goal is not None
        update = self.motion.set_goal(self._t, self.state.active_goal, start)
        self.log("replan", f"{why}: {update.reason}")
        if not update.safe:
            self.state.safety_events += 1
            self.log("safety", update.reason)
        if update.mode is not MotionMode.FOLLOWING:
            self._goal_failed(update.reason)

    def _arrival(self, t: float) -> py_trees.common.Status:
        """At the end of the trajectory: arrived within both tolerances, or wait, retry or drop."""
        goal = self.state.active_goal
        assert goal is not None
        if self._arrived_at is None:
            self._arrived_at = t
        m = self.motion_settings
        distance = float(np.linalg.norm(self.estimate.eta[:3] - goal[:3]))
        heading = abs(float(wrap_angle(self.estimate.eta[5] - goal[3])))
        if distance <= m.goal_tolerance and heading <= m.heading_tolerance:
            self.log("arrived", f"{self.state.active_origin} goal {np.round(goal, 2).tolist()}")
            self.state.visited.append(self.estimate.eta[:3].copy())
            self._examine(goal)
            # A viewpoint is flown once: if arriving did not clear what drew the
            # vehicle there, going again would not either (Yamauchi's rule too).
            self._failed_goals.append(goal)
            self.state.active_goal = None
            self._last_cycle = -math.inf  # fresh suggestions from the new viewpoint
            return py_trees.common.Status.SUCCESS
        if t - self._arrived_at <= m.arrival_timeout:
            return py_trees.common.Status.RUNNING
        reason = (
            f"goal {np.round(goal, 2).tolist()} not reached: {distance:.2f} m (tolerance {m.goal_tolerance:g}) "
            f"and {math.degrees(heading):.0f} deg (tolerance {math.degrees(m.heading_tolerance):.0f}) off "
            f"{m.arrival_timeout:g} s after the trajectory ended"
        )
        self._arrived_at = None
        if self._retries < m.arrival_retries:
            self._retries += 1
            self.log("retry", f"{reason}; retry {self._retries} of {m.arrival_retries} from the estimate")
            self._replan_to_active(self._estimate_start(t), "retry")
            return py_trees.common.Status.RUNNING
        self.state.goals_dropped += 1
        self.log("dropped", reason)
        self._goal_failed(reason)
        self.motion.hold(t)
        self._last_cycle = -math.inf
        return py_trees.common.Status.SUCCESS

    def _examine(self, pose: FloatArray) -> None:
        """Count the frontier voxels in view from a reached viewpoint as examined once more."""
        hits = self.sensor.frontier_hits(self.map.view, pose)
        flat = self.examined.reshape(-1)
        flat[hits] = np.minimum(flat[hits], 254) + 1

    def finish(self, reason: str) -> None:
        """End the mission: brake to a stop and hold."""
        if self.state.finished:
            return
        self._hold()
        self.state.finished = True
        self.state.finish_reason = reason
        self.log("finish", reason)

    @property
    def low_information_reason(self) -> str:
        """Why the last cycles were uninformative."""
        return self._low_information_reason
