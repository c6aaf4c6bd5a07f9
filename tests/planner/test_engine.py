"""The autonomy engine built from the parts' settings: ready in one step, strategies, frame thinning."""

from __future__ import annotations

import numpy as np
import pytest

from merrow.config import load_vehicle
from merrow.control.vehicle_model import VehicleModel
from merrow.frames import Pose
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.planner.engine import AutonomyEngine
from merrow.planner.operators import NoOperator
from merrow.planner.settings import AutonomySettings, MappingSettings, MotionSettings
from merrow.planner.strategies import ClassicFrontier, GreedyNbv, SharedAutonomy
from merrow.types import Bounds, CameraIntrinsics, DepthFrame, VehicleState

MODEL = VehicleModel(load_vehicle(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml"))
INTRINSICS = CameraIntrinsics.from_fov(32, 24, np.radians(80.0))
MOUNT = Pose([0.2, 0.0, 0.0])


def _engine(
    autonomy: AutonomySettings = AutonomySettings(), mapping: MappingSettings = MappingSettings()
) -> AutonomyEngine:
    start = VehicleState(eta=np.array([-5.0, 0.0, 5.0, 0.0, 0.0, 0.0]))
    bounds = Bounds(min=(-8.0, -8.0, 0.0), max=(8.0, 8.0, 10.0))
    return AutonomyEngine(
        autonomy,
        mapping,
        MotionSettings(),
        operator=NoOperator(),
        model=MODEL,
        intrinsics=INTRINSICS,
        camera_mount=MOUNT,
        bounds=bounds,
        start=start,
        seed=4,
    )


def _wall_frame(t: float) -> DepthFrame:
    return DepthFrame(t, Pose([-4.8, 0.0, 5.0]), INTRINSICS, np.full((INTRINSICS.height, INTRINSICS.width), 4.0), 8.0)


@pytest.mark.parametrize(
    ("name", "kind", "shared", "rule"),
    [
        ("shared_autonomy", SharedAutonomy, True, "surface"),
        ("classic_frontier", ClassicFrontier, False, "classic"),
        ("greedy_nbv", GreedyNbv, False, "surface"),
    ],
)
def test_engine_is_ready_after_construction_with_its_strategy(name: str, kind: type, shared: bool, rule: str) -> None:
    engine = _engine(AutonomySettings(strategy=name))  # type: ignore[arg-type]
    assert isinstance(engine.strategy, kind) and engine.strategy.shared is shared
    assert engine.map_settings.frontier.rule == rule
    assert engine.arbiter.settings.start_autonomous is (not shared)
    assert engine.planner_settings.seed == 5  # the engine's seed + 1
    assert engine.motion.planner.world is engine.world
    engine.ingest_depth(_wall_frame(0.0), _wall_frame(0.0).camera_pose)
    engine.tick(0.5, VehicleState(eta=np.array([-5.0, 0.0, 5.0, 0.0, 0.0, 0.0])))
    assert len(engine.state.cycles) == 1 and engine.map.occupied_centers().size > 0


def test_insert_every_keeps_every_kth_depth_frame() -> None:
    engine = _engine(mapping=MappingSettings(insert_every=3))
    inserted: list[float] = []
    insert = engine.map.insert_depth_frame
    engine.map.insert_depth_frame = lambda frame, **kw: inserted.append(frame.t) or insert(frame, **kw)  # type: ignore[method-assign]
    for k in range(7):
        frame = _wall_frame(0.1 * k)
        engine.ingest_depth(frame, frame.camera_pose)
    assert engine.frames_offered == 7
    assert inserted == pytest.approx([0.0, 0.3, 0.6])


def test_the_start_water_is_free_for_the_planner_at_every_heading() -> None:
    engine = _engine()
    engine.update_world()
    start = np.array([-5.0, 0.0, 5.0])
    planner = engine.motion.planner
    for yaw in np.linspace(-np.pi, np.pi, 37):
        assert planner.is_valid([*start, yaw])  # the grown box at the padded margin, at any heading
    assert planner.motion_valid([*start, 0.0], [*start, 3.0])  # turning on the spot
    assert not planner.is_valid([-3.0, 0.0, 5.0, 0.0])  # 2 m ahead: nothing has seen it


def test_open_water_frames_clear_up_to_the_clearing_range() -> None:
    open_water = DepthFrame(0.0, Pose([-4.8, 0.0, 5.0]), INTRINSICS, np.full((24, 32), np.inf), 8.0)
    cleared = _engine()
    cleared.ingest_depth(open_water, open_water.camera_pose)
    assert cleared.empty_frames == 1  # nothing within range...
    ahead = [[-2.0, 0.0, 5.0], [0.0, 0.0, 5.0]]
    assert cleared.map.state_at(ahead).tolist() == [1, 0]  # ...but free up to 5 m (FREE, then UNKNOWN)
    blind = _engine(mapping=MappingSettings(clearing_range=0.0))
    blind.ingest_depth(open_water, open_water.camera_pose)
    assert blind.map.state_at(ahead).tolist() == [0, 0]
    with pytest.raises(ValueError, match="clearing_range"):
        MappingSettings(clearing_range=-1.0)


def test_suggestions_are_goals_the_planner_accepts() -> None:
    engine = _engine()
    frame = _wall_frame(0.0)
    engine.ingest_depth(frame, frame.camera_pose)
    engine.tick(0.5, VehicleState(eta=np.array([-5.0, 0.0, 5.0, 0.0, 0.0, 0.0])))
    suggestions = engine.state.suggestions
    assert suggestions
    planner = engine.motion.planner
    start = np.array([-5.0, 0.0, 5.0, 0.0])
    for s in suggestions:
        assert planner.is_valid(s.goal)
        assert planner.plan(start, s.goal).status.value not in ("goal_in_unknown", "goal_in_collision")
