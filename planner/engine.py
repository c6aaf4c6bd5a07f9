"""The autonomy engine: map -> viewpoints -> suggestions -> operator/timeout -> safe motion.

:class:`AutonomyEngine` holds everything the robot needs to explore a structure with
an operator and nothing of the simulator, so the same object runs against a real
vehicle: the caller feeds it depth frames (at the estimated camera pose) and state
estimates, ticks it with the mission time, and samples :meth:`AutonomyEngine.reference`
for the controller. Each tick runs the behaviour tree of
:mod:`merrow.planner.behaviour` once: its behaviours run the mission loop (world
update, viewpoints, suggestions, the operator or the timeout, planning, replanning,
execution, the end). The engine holds the parts they use (map, collision world,
motion layer, arbiter, operator, strategy), the state they share
(:attr:`AutonomyEngine.loop`), the runtime monitor and the controller's reference.

The strategies (:mod:`merrow.planner.strategies`) decide where to look next; all three
share the map, the simulated sensor, the motion layer and the limits.

One refinement of the paper's frontier score: a frontier voxel that was in view from
two reached viewpoints and is still a frontier (occluded, seen only at grazing angles,
beyond what the camera resolves) no longer counts as information. Without it such
voxels keep the mission wandering between viewpoints that learn nothing new.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
import py_trees

from merrow.control.vehicle_model import VehicleModel
from merrow.frames import FloatArray, Pose
from merrow.mapping.collision import CollisionWorld
from merrow.mapping.occupancy import MapSettings, OccupancyMap, thinned_frame
from merrow.planner.arbitration import Arbiter
from merrow.planner.behaviour import build_tree
from merrow.planner.behaviours_motion import fly_to
from merrow.planner.camera_aim import CameraAim
from merrow.planner.candidates import near_any
from merrow.planner.engine_records import EngineEvent, EngineState
from merrow.planner.lookahead import Lookahead
from merrow.planner.mission_loop import FailsafeInForce, LoopState
from merrow.planner.monitor import MonitorVerdict, RuntimeMonitor, estimate_start, margin_in_force
from merrow.planner.operators import MissionStatus, Operator
from merrow.planner.paths import PathPlanner
from merrow.planner.replanning import SafeMotion
from merrow.planner.sensor_model import SimulatedSensor
from merrow.planner.settings import AutonomySettings, MappingSettings, MotionSettings
from merrow.planner.strategies import Strategy, make_strategy
from merrow.planner.utility import HeadingFeasibility
from merrow.planner.viewpoints import CameraGeometry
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
        camera_mount: Camera pose in the body frame (at rest, for a camera on a tilt servo).
        camera_pitch_limits: Lowest and highest camera pitch (rad, body frame) of its tilt
            servo; None for a fixed camera.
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
        camera_pitch_limits: tuple[float, float] | None = None,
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
        rest_pitch = float(camera_mount.rpy[1])
        self.camera_aim = CameraAim(
            motion.camera_aim,
            rest_pitch,
            0.5 * intrinsics.vertical_fov,
            camera_pitch_limits if camera_pitch_limits is not None else (rest_pitch, rest_pitch),
        )
        arbitration = replace(autonomy, timeout=0.0, start_autonomous=True) if not self.strategy.shared else autonomy
        self.arbiter = Arbiter(arbitration)
        self.rng = np.random.default_rng(seed)
        self.state = EngineState()
        self.estimate = start
        """The latest state estimate."""
        self.cycle = 0
        """Number of suggestion cycles run."""
        self.loop = LoopState()
        """What the behaviour tree's steps share (and the runtime monitor tells them)."""
        self._t = 0.0
        self.empty_frames = 0
        """Depth frames that saw nothing within range (not inserted)."""
        self.frames_offered = 0
        """Depth frames given to :meth:`ingest_depth` (every ``mapping.insert_every``-th is used)."""
        self._feasibility = HeadingFeasibility(model, autonomy.current_margin)
        self.claimed_goals: Callable[[], Sequence[FloatArray]] | None = None
        """Goals ``[x, y, z, yaw]`` other vehicles have chosen (a fleet sets this):
        viewpoints within :attr:`claim_radius` of one are not offered."""
        self.claim_radius = 0.0
        """Radius (m) around a claimed goal in which viewpoints are dropped."""
        self.outside_share: Callable[[FloatArray, FloatArray], np.ndarray] | None = None
        """Which viewpoints (poses (N, 4), targets (N, 3)) lie in another vehicle's share
        of the remaining work (a fleet that divides its work sets this): they are not
        offered while this vehicle has viewpoints of its own worth flying to."""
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
        self._hold_pose = self._pose4(start)
        self.state.visited.append(start.eta[:3].copy())
        self.tree = build_tree()
        self.tree.setup(engine=self)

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

    def tick(self, t: float, estimate: VehicleState, failsafe: FailsafeInForce | None = None) -> py_trees.common.Status:
        """Run the behaviour tree once at mission time ``t`` with the latest estimate.

        ``failsafe`` is the failsafe the vehicle's supervision flies now, if any: the
        tree's guard pauses the mission while it is given.
        """
        self.estimate = estimate
        self._t = t
        self.loop.failsafe = failsafe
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

    def camera_pitch(self, t: float) -> float:
        """The camera pitch (rad, body frame) to command at mission time ``t`` (rules in :mod:`~.camera_aim`)."""
        aim = self.camera_aim
        if aim.fixed:
            return aim.rest_pitch
        here = self.estimate.eta[:3]
        ahead = self.motion.reference(t + aim.settings.look_ahead)
        offset = None if ahead is None else ahead.position[:3] - here
        if (offset is None or np.linalg.norm(offset) < aim.settings.min_distance) and self.loop.look_at is not None:
            offset = self.loop.look_at - here
        return aim.pitch_towards(offset)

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

    def estimate_start(self, t: float) -> ReferenceSample:
        """The estimated state as a plan's start at time ``t`` (see :func:`merrow.planner.monitor.estimate_start`)."""
        return estimate_start(t, self.estimate, self.motion.reference(t))

    def replan_start(self, t: float) -> ReferenceSample | None:
        """The estimated state when it is far from the reference, else None (start from the reference)."""
        ref = self.motion.reference(t)
        if ref is None:
            return None
        error = float(np.linalg.norm(self.estimate.eta[:3] - ref.position[:3]))
        return self.estimate_start(t) if error > self.motion_settings.monitor.replan_from_estimate else None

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
        start = self.estimate_start(t)
        update = self.motion.emergency_stop(start, self.runtime_monitor.came_from)
        assert update.trajectory is not None
        self.state.monitor_stops += 1
        if verdict.tracking_exceeded:
            self.state.tracking_violations += 1
        self.runtime_monitor.quiet_until = update.trajectory.end_time + settings.cooldown
        self.loop.replan_at = update.trajectory.end_time if self.state.active_goal is not None else None
        self.log("monitor", f"{verdict.describe()}: {update.reason}")
        self.note_safety(update.safe, update.reason)
        return verdict

    @property
    def time(self) -> float:
        """Mission time of the current tick (s)."""
        return self._t

    def log(self, what: str, detail: str) -> None:
        """Add an entry to the engine's log."""
        self.state.events.append(EngineEvent(self._t, what, detail))
        logger.info("t=%.1f %s: %s", self._t, what, detail)

    def note_safety(self, safe: bool, reason: str) -> None:
        """Count and log a plan or stop that could not keep the margin (``safe`` False)."""
        if not safe:
            self.state.safety_events += 1
            self.log("safety", reason)

    def update_world(self) -> None:
        """Rebuild the collision world from the map now (the tree does it when due and the map changed)."""
        extra = self.dynamic_obstacles() if self.dynamic_obstacles is not None else None
        # The water the vehicle has been in, and is in now, cannot be solid.
        self.world.update_from_map(
            self.map, np.vstack([self.state.visited, self.estimate.eta[:3]]), extra_obstacles=extra
        )

    def status(self) -> MissionStatus:
        """What the operator is shown of the mission now."""
        return MissionStatus(
            self._t, self.arbiter.mode.value, self.arbiter.seconds_to_autonomy(self._t), self.state.active_goal
        )

    def failed_mask(self, poses: FloatArray) -> np.ndarray:
        """Which poses (N, 4) lie within 0.5 m of a goal already flown or refused."""
        return near_any(poses, self.loop.failed_goals, 0.5)

    def claimed(self, poses: FloatArray) -> np.ndarray:
        """Which poses (N, 4) lie within ``claim_radius`` of a goal another vehicle chose."""
        claimed = list(self.claimed_goals()) if self.claimed_goals is not None else []
        return near_any(poses, claimed, self.claim_radius)

    def feasibility(self, yaws: FloatArray) -> FloatArray:
        """Current feasibility factor in [0, 1] of each heading (rad) in the estimated current."""
        return self._feasibility(yaws, self.estimate.current_ned)

    def goal_problem(self, goal: FloatArray) -> str | None:
        """Why a suggestion's goal ``[x, y, z, yaw]`` (NED) should no longer be flown, or None.

        It should not when it was flown or refused already, or another vehicle claimed it.
        """
        goal = np.asarray(goal, dtype=float)
        if self.failed_mask(goal[None, :])[0]:
            return "a goal within 0.5 m was already flown or refused"
        if self.claimed(goal[None, :])[0]:
            return f"another vehicle chose a goal within {self.claim_radius:g} m"
        return None

    def hold(self, what: str = "hold", detail: str = "holding station") -> None:
        """Drop the goal, brake to a stop and hold station; log it as ``what`` with ``detail``."""
        self.motion.hold(self._t)
        self.state.active_goal = None
        self.log(what, detail)

    def go(self, goal: FloatArray, origin: str = "operator_inject", suggestion_id: str | None = None) -> str | None:
        """Plan to ``goal`` ``[x, y, z, yaw]`` NED and fly it now, as the tree does for a decision.

        Returns:
            Why the goal was refused (the vehicle holds), or None when it is flown.
        """
        return fly_to(self, np.asarray(goal, dtype=float), origin, suggestion_id)

    def finish(self, reason: str) -> None:
        """End the mission: brake to a stop and hold."""
        if self.state.finished:
            return
        self.hold()
        self.state.finished = True
        self.state.finish_reason = reason
        self.log("finish", reason)
