"""Settings of the autonomy engine: exploration, the map it feeds and the safe motion layer.

Each composes the settings of the pieces it drives (the arbiter, the utility, the
simulated sensor, the occupancy map, the collision world, the path planner, the
replanning), so every field is declared once, beside the code that reads it. The
defaults are the values missions run with.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

from merrow import checks
from merrow.mapping.collision import CollisionSettings
from merrow.mapping.occupancy import OccupancySettings
from merrow.planner.arbitration import ArbiterSettings
from merrow.planner.camera_aim import CameraAimSettings
from merrow.planner.lookahead import LookaheadSettings
from merrow.planner.monitor import MonitorSettings
from merrow.planner.path_types import PlannerSettings
from merrow.planner.replanning import ReplanSettings
from merrow.planner.sensor_model import SensorModelSettings
from merrow.planner.utility import UtilitySettings

__all__ = ["AutonomySettings", "MappingSettings", "MotionSettings", "StrategyName"]

StrategyName = Literal["shared_autonomy", "classic_frontier", "greedy_nbv"]


@dataclass(frozen=True, kw_only=True)
class AutonomySettings(ArbiterSettings):
    """The autonomy engine: viewpoints, utility, suggestions and arbitration.

    The arbitration's fields (``timeout``, ``start_autonomous``, ``select_grace``) are
    inherited; the baselines always start autonomous with no timeout.

    Attributes:
        strategy: ``shared_autonomy`` (the paper's), or a baseline: ``classic_frontier``
            (nearest frontier cluster, Yamauchi) or ``greedy_nbv`` (best single sampled
            view by information gain).
        cycle_period: Seconds between suggestion cycles (s).
        suggestions_per_set: ``n``: suggestions kept per viewpoint set.
        local_box: Size ``[x, y, z]`` of the local sampling box around the vehicle (m).
        local_samples: Viewpoints sampled in the local box per cycle.
        global_samples: Occupied voxels sampled for global viewpoints per cycle.
        global_distance: Dilation of the occupied map for global viewpoints (m): the
            paper's maximum sensing distance. Missions fill it, with ``sensor.max_range``
            and ``utility.sensing_range``, from the one sensing distance (the depth
            camera's range); 10 m is the default camera's range.
        frontier_distance: Stand-off along a frontier cluster's normal (m).
        min_frontier_seen: Least frontier voxels a suggestion must see to count as informative.
        low_information_cycles: Consecutive uninformative cycles that end the mission.
        current_margin: Thrust margin regarded as comfortable in the current (fraction, (0, 1]).
        utility: Weights and distance scales of the five-term utility.
        sensor: The simulated sensor that evaluates viewpoints (rays and range).
    """

    strategy: StrategyName = "shared_autonomy"
    cycle_period: float = 2.0
    suggestions_per_set: int = 3
    local_box: tuple[float, float, float] = (8.0, 8.0, 4.0)
    local_samples: int = 350
    global_samples: int = 150
    global_distance: float = 10.0
    frontier_distance: float = 3.0
    min_frontier_seen: int = 3
    low_information_cycles: int = 4
    current_margin: float = 0.2
    utility: UtilitySettings = UtilitySettings()
    sensor: SensorModelSettings = SensorModelSettings()

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.one_of(self, "strategy", get_args(StrategyName))
        checks.positive(self, "cycle_period", "local_box", "global_distance", "frontier_distance")
        checks.in_range(self, "suggestions_per_set", 1)
        checks.non_negative(self, "local_samples", "global_samples", "min_frontier_seen")
        checks.in_range(self, "low_information_cycles", 1)
        checks.length(self, "local_box", 3)
        checks.in_range(self, "current_margin", 0.0, 1.0, low_open=True)


@dataclass(frozen=True, kw_only=True)
class MappingSettings(OccupancySettings):
    """The occupancy map the engine keeps, and how it feeds depth frames into it.

    The map's volume is the exploration bounds the engine is given; the fusion fields
    are inherited from :class:`merrow.mapping.occupancy.OccupancySettings`. The
    ``classic_frontier`` baseline always uses the classic frontier rule.

    Attributes:
        insert_every: Insert every k-th depth frame (1 = all); the others are dropped.
        pixel_stride: Use every k-th pixel of a depth frame in each direction.
        clearing_range: How far (m, along the ray) a depth pixel without a return
            clears the map: a camera that sees no texture within this range takes it
            as no structure. The frame's range (the camera's, limited by the water's
            visibility) and ``max_range`` also bound it; 0 clears only along rays that
            hit something. 5 m is half the default camera's range: stereo matching on
            a dim, low-texture surface is what fails first at range, and a structure
            it missed there is still seen again closer in before the vehicle reaches it.
            Longer ranges also let rays grazing a thin pile clear the voxels that hold
            only a sliver of it (at 8 m fewer than half of a 0.6 m pile's surface
            voxels stay occupied). 5 m is enough ahead: with the collision's
            ``unknown_clearance`` the water the vehicle box flies through at its depth
            enters the view of the 20-25 degree down-pitched camera 2-4 m ahead.
    """

    insert_every: int = 1
    pixel_stride: int = 2
    clearing_range: float = 5.0

    def __post_init__(self) -> None:
        super().__post_init__()
        checks.in_range(self, "insert_every", 1)
        checks.in_range(self, "pixel_stride", 1)
        checks.non_negative(self, "clearing_range")


@dataclass(frozen=True, kw_only=True)
class MotionSettings:
    """The safe motion layer: collision checks, planning, replanning and arrival.

    Attributes:
        collision: Margins and the unknown policy of the collision world.
        planner: The path planner (its ``seed`` None follows the engine's seed).
        replan: Planning budget and trajectory settings of the motion layer.
        collision_update_period: Seconds between rebuilds of the collision octree (s).
        goal_tolerance: Distance (m) from the estimated position to the goal within
            which (and within ``heading_tolerance``) the goal counts as reached.
        heading_tolerance: Heading error (rad) within which the goal counts as reached.
        arrival_timeout: Seconds after the trajectory ended within which the goal must
            be reached; then it is retried or dropped.
        arrival_retries: Replans (from the estimate) to a goal not reached in time
            before it is dropped.
        sigma_gain: ``k`` of the margin in force, ``collision.margin + k * sigma`` with
            sigma the estimate's position standard deviation (m per m).
        margin_step: The ``k * sigma`` part is rounded up to whole steps (m), so the
            margin in force changes seldom.
        max_margin_growth: Largest ``k * sigma`` part (m).
        lookahead: Facing and speed-cap rules near unseen space.
        camera_aim: Where a camera on a tilt servo looks.
        monitor: The runtime monitor on the estimated state.
    """

    collision: CollisionSettings = CollisionSettings()
    planner: PlannerSettings = PlannerSettings()
    replan: ReplanSettings = ReplanSettings()
    collision_update_period: float = 2.0
    goal_tolerance: float = 0.5
    heading_tolerance: float = 0.35
    arrival_timeout: float = 10.0
    arrival_retries: int = 1
    sigma_gain: float = 2.0
    margin_step: float = 0.05
    max_margin_growth: float = 1.0
    lookahead: LookaheadSettings = LookaheadSettings()
    camera_aim: CameraAimSettings = CameraAimSettings()
    monitor: MonitorSettings = MonitorSettings()

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "collision_update_period", "goal_tolerance", "heading_tolerance", "margin_step")
        checks.non_negative(self, "arrival_timeout", "arrival_retries", "sigma_gain", "max_margin_growth")
