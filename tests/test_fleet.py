"""Two vehicles on a small pile: shared map, claimed viewpoints, each other as obstacles."""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from merrow.config import ConfigError, load_mission
from merrow.console import ConsoleSnapshot
from merrow.fleet import FleetRunner, fleet_names, run_live
from merrow.planner import behaviours_cycle
from merrow.planner.behaviours_cycle import GenerateViewpoints
from merrow.planner.candidates import flyable_sets
from merrow.planner.operators import QueueOperator
from tests.fleet_cases import FLEET, small_pile_mission


@pytest.mark.slow
def test_two_vehicles_share_the_map_spread_out_and_keep_their_separation(tmp_path: Path) -> None:
    fleet = FleetRunner(load_mission(small_pile_mission(tmp_path, time_limit=150.0, fleet=FLEET)))
    fleet.setup()
    west, east = fleet.runners["west"], fleet.runners["east"]
    assert west.engine.map is east.engine.map is fleet.shared_map
    assert west.simulator.seed != east.simulator.seed
    apart: list[float] = []

    def record(t: float, coverage: float) -> None:
        active = [west.engine.state.active_goal, east.engine.state.active_goal]
        if all(goal is not None for goal in active):
            apart.append(float(np.linalg.norm(active[0][:3] - active[1][:3])))

    metrics = fleet.run(progress=record)
    assert metrics["collisions"] == 0 and metrics["vehicle_contacts"] == 0
    assert metrics["min_separation_m"] >= fleet.separation_margin
    # Both explored, each its own goals: two goals flown at the same time are never
    # within the claim radius (3 m) of each other.
    assert len(west.engine.state.goals) >= 3 and len(east.engine.state.goals) >= 3
    assert len(apart) > 20 and min(apart) >= 3.0
    # The fleet's coverage is at least what either vehicle saw alone.
    assert metrics["coverage_final"] >= max(v["coverage_final"] for v in metrics["vehicles"].values())
    assert metrics["coverage_final"] > 0.6


def test_other_vehicles_are_obstacles_of_the_collision_world(tmp_path: Path) -> None:
    fleet = FleetRunner(load_mission(small_pile_mission(tmp_path, time_limit=10.0, fleet=FLEET)))
    fleet.setup()
    west = fleet.runners["west"]
    obstacles = west.engine.dynamic_obstacles()
    assert len(obstacles) > 0
    # The east vehicle's start lies inside its own obstacle cloud, the west start far from it.
    assert np.min(np.linalg.norm(obstacles - [4.0, 0.5, 8.5], axis=1)) < 0.2
    assert np.min(np.linalg.norm(obstacles - [-4.0, 0.0, 8.5], axis=1)) > 5.0
    west.engine.update_world()
    assert west.engine.world.in_collision([4.0, 0.5, 8.5], 0.0)
    assert not west.engine.world.in_collision([-4.0, 0.0, 8.5], 0.0)


def test_vehicle_contact_counts_as_a_collision(tmp_path: Path) -> None:
    # A fleet cannot be configured to start overlapping: put east against west after setup.
    fleet = FleetRunner(load_mission(small_pile_mission(tmp_path, time_limit=10.0, fleet=FLEET)))
    fleet.setup()
    fleet.runners["east"].simulator.set_state([-3.7, 0.0, 8.5, 0.0, 0.0, 0.0])
    fleet.step()
    fleet.step()
    metrics = fleet.metrics()
    assert metrics["vehicle_contacts"] == 1 and metrics["collisions"] == 1  # one episode, not one per step
    assert metrics["min_separation_m"] < 0.0
    assert fleet.contacts[0].vehicles == ("west", "east") and fleet.contacts[0].t == pytest.approx(0.0, abs=0.1)
    assert [c.what for c in fleet.runners["west"].simulator.log.collisions] == ["vehicle east"]


def test_separate_maps_and_the_shipped_fleet_mission(tmp_path: Path) -> None:
    separate = {**FLEET, "shared_map": False}
    fleet = FleetRunner(load_mission(small_pile_mission(tmp_path, time_limit=10.0, fleet=separate)))
    fleet.setup()
    assert fleet.shared_map is None and fleet.runners["west"].engine.map is not fleet.runners["east"].engine.map
    shipped = load_mission(Path(__file__).parents[1] / "launch_configs" / "missions" / "gravity_base_fleet.yaml")
    assert shipped.fleet is not None and [v.name for v in shipped.fleet.vehicles] == ["rov1", "rov2", "rov3"]
    assert shipped.fleet.vehicles[2].vehicle == shipped.scenario.vehicle


def test_fleet_config_is_validated(tmp_path: Path) -> None:
    bad = {
        **FLEET,
        "vehicles": [FLEET["vehicles"][0], {**FLEET["vehicles"][0], "initial_pose": {"position": [40.0, 0.0, 8.5]}}],
    }
    with pytest.raises(ConfigError) as error:
        load_mission(small_pile_mission(tmp_path, fleet=bad))
    text = "\n".join(error.value.problems)
    assert "vehicle names must be unique" in text
    with pytest.raises(ConfigError) as error:
        load_mission(
            small_pile_mission(
                tmp_path,
                fleet={
                    **FLEET,
                    "vehicles": [
                        FLEET["vehicles"][0],
                        {**FLEET["vehicles"][1], "initial_pose": {"position": [40.0, 0.0, 8.5]}},
                    ],
                },
            )
        )
    assert "outside the scenario bounds" in "\n".join(error.value.problems)


class _FakeConsole:
    """Takes every snapshot (a console that is always ready), noting each vehicle's
    simulator time when it arrives."""

    def __init__(self, fleet: FleetRunner) -> None:
        self.fleet = fleet
        self.snapshots: list[ConsoleSnapshot] = []
        self.times: list[list[float]] = []

    def ready(self) -> bool:
        return True

    def update(self, snapshot: ConsoleSnapshot) -> None:
        self.snapshots.append(snapshot)
        self.times.append([runner.simulator.t for runner in self.fleet.runners.values()])


def test_live_run_is_paced_and_publishes_every_vehicle(tmp_path: Path) -> None:
    fleet = FleetRunner(load_mission(small_pile_mission(tmp_path, time_limit=3.0, fleet=FLEET)))
    wall = [100.0]
    slept: list[float] = []

    def sleep(seconds: float) -> None:
        slept.append(seconds)
        wall[0] += seconds

    console = _FakeConsole(fleet)
    metrics = run_live(fleet, console, speed=2.0, clock=lambda: wall[0], sleep=sleep)  # type: ignore[arg-type]
    assert metrics["duration_s"] == pytest.approx(3.0)
    # Nothing else advances the fake clock: the sleeps are the paced wall time.
    assert sum(slept) == pytest.approx(3.0 / 2.0, abs=0.05)
    last = console.snapshots[-1]
    assert [v.name for v in last.vehicles] == ["west", "east"]
    np.testing.assert_allclose(last.vehicles[1].true_pose, fleet.runners["east"].simulator.state.eta)
    assert len(last.occupied) > 0 and last.resolution == pytest.approx(0.2)
    # Snapshots come between ticks too, after every simulator step, and in each one
    # both vehicles have moved to the snapshot's time.
    steps = round(3.0 / fleet.runners["west"].simulator.dt)
    assert len(console.snapshots) >= steps
    for snapshot, times in zip(console.snapshots, console.times, strict=True):
        assert times == pytest.approx([snapshot.t, snapshot.t])
    assert len({round(s.t, 6) for s in console.snapshots}) == steps + 1
    with pytest.raises(ValueError, match="speed"):
        run_live(fleet, console, speed=0.0)  # type: ignore[arg-type]


@pytest.mark.slow
def test_mission_command_runs_a_fleet_and_writes_each_vehicle(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from merrow.cli import app

    path = small_pile_mission(tmp_path, time_limit=4.0, fleet=FLEET)
    result = CliRunner().invoke(app, ["mission", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "out" / "fleet_metrics.json").read_text())
    assert summary["vehicles_count"] == 2 and summary["vehicle_contacts"] == 0
    for name in ("west", "east"):
        assert (tmp_path / "out" / name / "metrics.json").stat().st_size > 0


def _queued_fleet(tmp_path: Path, **mission: object) -> tuple[FleetRunner, dict[str, QueueOperator]]:
    config = load_mission(small_pile_mission(tmp_path, **mission))
    operators = {name: QueueOperator(name) for name in fleet_names(config)}
    return FleetRunner(config, operators), operators


def test_a_goal_chosen_in_this_tick_is_not_flown_by_another_vehicle(tmp_path: Path) -> None:
    fleet, operators = _queued_fleet(tmp_path, time_limit=20.0, fleet=FLEET)
    fleet.step()  # both engines ran their first suggestion cycle (t = 0.5 s)
    west, east = fleet.runners["west"].engine, fleet.runners["east"].engine
    assert west.state.suggestions and east.state.suggestions
    # The race: west's best viewpoint is also among east's suggestions (presented at
    # t = 1 s), and both operators pick it in the same tick (t = 1.5 s, no new cycle).
    chosen = west.state.suggestions[0]
    east.state.suggestions = [replace(chosen, id="east-copy"), *east.state.suggestions]
    fleet.step()
    operators["west"].push("select", suggestion_id=chosen.id)
    operators["east"].push("select", suggestion_id="east-copy")
    fleet.step()
    assert len(west.state.cycles) == len(east.state.cycles) == 1
    np.testing.assert_allclose(west.state.active_goal, chosen.goal)
    # West ticked first; east saw its claim in the same tick: the copy was dropped, the
    # select refused with the reason, and nothing left on offer is near west's goal.
    assert east.state.active_goal is None
    refused = [e.detail for e in east.arbiter.events if e.what == "refused"]
    assert refused and "east-copy" in refused[-1] and "another vehicle chose a goal" in refused[-1]
    assert all(np.linalg.norm(s.goal[:3] - chosen.goal[:3]) >= east.claim_radius for s in east.state.suggestions)
    assert any(e.what == "claimed" and "east-copy" in e.detail for e in east.state.events)


def test_a_select_from_the_previous_cycle_is_still_obeyed(tmp_path: Path) -> None:
    fleet, operators = _queued_fleet(tmp_path, time_limit=20.0)
    fleet.step()  # first cycle at t = 0.5 s
    engine = fleet.runners["rov"].engine
    first = list(engine.state.suggestions)
    assert first
    while len(engine.state.cycles) < 2:
        fleet.step()  # the next cycle replaced the list
    replaced_at = engine.time
    old = next(s for s in first if s.id not in {n.id for n in engine.state.suggestions})
    operators["rov"].push("select", suggestion_id=old.id)
    fleet.step()
    assert engine.time - replaced_at == pytest.approx(0.5)
    np.testing.assert_allclose(engine.state.active_goal, old.goal)
    assert engine.state.active_origin == "operator_select"
    assert any(e.what == "decision" and old.id in e.detail and "still valid" in e.detail for e in engine.arbiter.events)


@pytest.mark.slow
@pytest.mark.parametrize("divide", [True, False])
def test_each_vehicle_is_offered_its_share_of_the_remaining_frontier(
    tmp_path: Path, divide: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    fleet_config = FLEET | {"work_shares": {"enabled": divide, "cell": 2.0, "period": 5.0}}
    fleet = FleetRunner(load_mission(small_pile_mission(tmp_path, time_limit=40.0, fleet=fleet_config)))
    fleet.setup()
    engines = [fleet.runners[name].engine for name in fleet.names]
    vehicle_of = {id(engine.motion.planner): index for index, engine in enumerate(engines)}
    # Per call: vehicle, every candidate in its share, flyable count, asked for all of them.
    calls: list[tuple[int, bool, int, bool]] = []

    def recorded(sets, planner, *args):  # type: ignore[no-untyped-def]
        index = vehicle_of[id(planner)]
        shares = fleet.work_shares
        inside = shares is not None and not any(shares.outside(index, s.poses, s.targets).any() for s in sets)
        kept, flown = flyable_sets(sets, planner, *args)
        calls.append((index, inside, sum(len(s) for s in kept), engines[index].loop.whole_next))
        return kept, flown

    monkeypatch.setattr(behaviours_cycle, "flyable_sets", recorded)
    generators = [
        next(b for b in fleet.runners[name].engine.tree.root.iterate() if isinstance(b, GenerateViewpoints))
        for name in fleet.names
    ]
    left = 0
    while not fleet.done:
        fleet.step()
        for generate in generators:
            found = re.search(r"in its share \((\d+) left to the others\)", generate.feedback_message)
            left += int(found.group(1)) if found else 0
    if divide:
        assert fleet.work_shares is not None and min(fleet.work_shares.share_sizes()) > 0
        for vehicle in range(2):
            own = [c for c in calls if c[0] == vehicle]
            assert sum(call[1] for call in own) >= 4
            # Viewpoints of the other's share are offered only when none of its own can be
            # flown, or after a cycle in which its own had nothing worth seeing.
            for before, call in zip(own, own[1:], strict=False):
                assert call[1] or before[2] == 0 or call[3]
        assert left > 0  # the division left viewpoints to the other vehicle
        snapshot = fleet.snapshot()  # the console colours each frontier voxel by its share
        assert snapshot.frontier_owner is not None
        np.testing.assert_array_equal(snapshot.frontier_owner, fleet.work_shares.owners(snapshot.frontier))
    else:
        assert fleet.work_shares is None and left == 0 and len(calls) >= 8
        assert fleet.snapshot().frontier_owner is None
