"""One case flown in the real closed-loop stack: each criterion met on a plain flight and missed where it must be.

The fast cases fly the PD controller on the true state (or the EKF) for a few simulated
seconds; the MPC cases are slow.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from merrow.check.case import SERIES_KEYS, CaseResult, CaseSpec
from merrow.check.criteria import CRITERIA, DEFAULT_THRESHOLDS
from merrow.check.runner import SERIES_NAME, run_case
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.replay import replay_log

MONOPILE = str(LAUNCH_CONFIGS_DIR / "scenarios" / "monopile.yaml")
HARBOUR = str(LAUNCH_CONFIGS_DIR / "scenarios" / "harbour_wall.yaml")
GRAVITY_BASE = str(LAUNCH_CONFIGS_DIR / "scenarios" / "gravity_base.yaml")
STRONG_SIDEWAYS = 'current={"type": "constant", "velocity": [0.0, 1.2, 0.0]}'
ONTO_PILE = ("initial_pose.position=[-4.3, 0.0, 20.0]", 'current={"type": "constant", "velocity": [1.2, 0.0, 0.0]}')


def short_case(**changes: object) -> CaseSpec:
    """A 1.5 m sideways move 10 m off the monopile, PD on the true state, 2 s of settling."""
    base = CaseSpec(
        case_id="short",
        name="short",
        scenario=MONOPILE,
        fly={"kind": "goals", "poses": [[-10.0, 1.5, 20.0, 0.0]]},
        controller="pd",
        estimator="truth",
        criteria=dict(DEFAULT_THRESHOLDS),
        settle_time=2.0,
    )
    return replace(base, **changes)  # type: ignore[arg-type]


def without(*names: str, **extra: float) -> dict[str, float]:
    return {k: v for k, v in {**DEFAULT_THRESHOLDS, **extra}.items() if k not in names}


def values(result: CaseResult) -> dict[str, float | None]:
    return {c.name: c.value for c in result.criteria}


def test_plain_flight_meets_every_criterion_and_writes_its_series(tmp_path: Path) -> None:
    result = run_case(short_case(estimator="ekf"), tmp_path)
    assert result.verdict == "passed" and result.reason is None and result.as_expected, result.message
    assert [c.name for c in result.criteria] == list(CRITERIA)  # every criterion, in the fixed order
    assert all(c.passed for c in result.criteria)
    measured = values(result)
    assert measured["collisions"] == 0 and measured["mpc_failures"] == 0 and measured["mpc_overruns"] == 0
    assert measured["min_clearance"] is not None and measured["min_clearance"] > 5.0  # 10 m off a 3 m pile
    assert 0 < measured["ekf_position_error_max"] < 0.5  # type: ignore[operator]
    assert result.series == SERIES_NAME
    with np.load(tmp_path / SERIES_NAME) as series:
        assert set(series.files) == set(SERIES_KEYS)
        n = len(series["t"])
        assert n == pytest.approx((result.spec["settle_time"] + 5.0) * 20, rel=0.5)  # 20 Hz ticks
        assert series["position"].shape == (n, 3) and series["reference"].shape == (n, 4)
        assert series["thrust"].shape[0] == n and series["saturated"].dtype == bool
        assert np.max(series["tracking_error"]) == pytest.approx(measured["tracking_max_error"])
        assert np.allclose(series["position"][-1], [-10.0, 1.5, 20.0], atol=0.3)
    assert CaseResult.from_json(json.loads(json.dumps(result.to_json()))) == result
    replayed = replay_log(tmp_path / "log.mcap")  # the case's run log, beside the scenario it flew
    assert replayed.states_compared > 50 and replayed.max_position_diff_m < 1e-9


def test_same_spec_gives_the_same_values(tmp_path: Path) -> None:
    spec = short_case(estimator="ekf", fly={"kind": "goals", "poses": [[-10.0, 0.8, 20.0, 0.3]]}, settle_time=0.5)
    first = run_case(spec, tmp_path / "a")
    second = run_case(spec, tmp_path / "b")
    assert values(first) == values(second)
    with np.load(tmp_path / "a" / SERIES_NAME) as a, np.load(tmp_path / "b" / SERIES_NAME) as b:
        for key in SERIES_KEYS:
            assert np.array_equal(a[key], b[key]), key


@pytest.mark.slow
def test_another_seed_gives_other_sensor_noise(tmp_path: Path) -> None:
    spec = short_case(estimator="ekf", fly={"kind": "goals", "poses": [[-10.0, 0.8, 20.0, 0.3]]}, settle_time=0.5)
    first = run_case(spec, tmp_path / "a")
    other = run_case(replace(spec, seed=1), tmp_path / "b")
    assert values(other)["ekf_position_error_max"] != values(first)["ekf_position_error_max"]
    assert first.verdict == other.verdict == "passed"


def test_current_onto_the_pile_is_a_collision(tmp_path: Path) -> None:
    spec = short_case(overrides=ONTO_PILE, fly={"kind": "goals", "poses": [[-4.3, 0.0, 20.5, 0.0]]})
    result = run_case(spec, tmp_path)
    assert (result.verdict, result.reason) == ("failed", "collisions"), result.message
    assert values(result)["collisions"] >= 1 and values(result)["min_clearance"] == 0.0


def test_current_onto_the_pile_saturates_the_thrusters(tmp_path: Path) -> None:
    # with the criteria before it off, the flight onto the pile fails on saturation
    spec = short_case(overrides=ONTO_PILE, fly={"kind": "goals", "poses": [[-4.3, 0.0, 20.5, 0.0]]})
    spec = replace(
        spec, criteria=without("collisions", "min_clearance", "tracking_max_error", "tracking_rms", "time_to_reach")
    )
    result = run_case(spec, tmp_path)
    assert result.reason == "saturation_fraction" and values(result)["saturation_fraction"] > 0.5  # type: ignore[operator]


def test_current_beyond_the_thrust_misses_the_tracking(tmp_path: Path) -> None:
    result = run_case(short_case(overrides=(STRONG_SIDEWAYS,)), tmp_path)
    assert (result.verdict, result.reason) == ("failed", "tracking_max_error"), result.message
    assert values(result)["tracking_max_error"] > 1.0  # type: ignore[operator]


def test_current_beyond_the_thrust_never_settles(tmp_path: Path) -> None:
    spec = short_case(overrides=(STRONG_SIDEWAYS,), criteria=without("tracking_max_error", "tracking_rms"))
    result = run_case(spec, tmp_path)
    assert result.reason == "time_to_reach" and values(result)["time_to_reach"] is None, result.message


@pytest.mark.parametrize(
    ("name", "threshold", "estimator"),
    [
        ("min_clearance", 8.0, "truth"),
        ("tracking_max_error", 0.002, "truth"),
        ("tracking_rms", 0.001, "truth"),
        ("ekf_position_error_max", 0.001, "ekf"),
    ],
)
def test_a_threshold_the_flight_misses_is_the_reason(
    tmp_path: Path, name: str, threshold: float, estimator: str
) -> None:
    criteria = dict(DEFAULT_THRESHOLDS, **{name: threshold})
    if name == "tracking_rms":
        criteria["tracking_max_error"] = 1.0
    spec = short_case(estimator=estimator, criteria=criteria, expect="fail", expect_reason=name)
    result = run_case(spec, tmp_path)
    assert (result.verdict, result.reason, result.as_expected) == ("failed", name, True), result.message
    missed = [c for c in result.criteria if not c.passed]
    assert [c.name for c in missed] == [name]  # the flight met every other criterion
    assert name in result.message


@pytest.mark.slow
def test_time_to_reach_counts_from_the_end_of_the_reference(tmp_path: Path) -> None:
    # a step of 2 m at t = 1 s: the reference ends there, the vehicle takes seconds to follow
    csv = tmp_path / "step.csv"
    csv.write_text("t,x,y,z,yaw\n0,-10,0,20,0\n0.9,-10,0,20,0\n1,-10,2,20,0\n")
    loose = without("tracking_max_error", "tracking_rms", "saturation_fraction", time_to_reach=30.0)
    spec = short_case(fly={"kind": "trajectory", "path": str(csv)}, criteria=loose, settle_time=12.0)
    result = run_case(spec, tmp_path)
    assert result.verdict == "passed", result.message
    reach = values(result)["time_to_reach"]
    assert reach is not None and 2.0 < reach < 12.0
    with np.load(tmp_path / SERIES_NAME) as series:
        held = np.linalg.norm(series["position"] - [-10.0, 2.0, 20.0], axis=1) <= 0.3
        t = series["t"]
        assert held[t >= 1.0 + reach - 1e-9].all() and not held[t < 1.0 + reach - 1e-9][-1]
    tight = run_case(replace(spec, criteria=dict(loose, time_to_reach=1.0)), tmp_path)
    assert tight.reason == "time_to_reach" and values(tight)["time_to_reach"] == reach
    assert values(run_case(short_case(), tmp_path))["time_to_reach"] == 0.0  # already there when the reference ends


def test_an_overconfident_ekf_misses_its_nees(tmp_path: Path) -> None:
    spec = short_case(estimator="ekf")
    told_ten_times_better = (
        "vehicle.estimator.visual_odometry.noise_std=[0.0004, 0.0004, 0.0004, 0.0003, 0.0003, 0.0003]",
        "vehicle.estimator.dvl.noise_std=[0.0015, 0.0015, 0.0008]",
        "vehicle.estimator.initial.position=0.005",
    )
    result = run_case(replace(spec, overrides=told_ten_times_better), tmp_path)
    # the consistency check misses; the tracking may miss too (the first named is the reason)
    assert result.verdict == "failed" and "ekf_nees_mean" in result.message, result.message
    assert values(result)["ekf_nees_mean"] > DEFAULT_THRESHOLDS["ekf_nees_mean"]  # type: ignore[operator]


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"fly": {"kind": "goals", "poses": [[0.0, 0.0, 20.0, 0.0]]}}, "planning:goal_in_collision"),
        ({"fly": {"kind": "goals", "poses": [[30.0, 0.0, 20.0, 0.0]]}}, "planning:goal_out_of_bounds"),
        (
            {
                "scenario": GRAVITY_BASE,
                "map": {"kind": "start_view"},
                "fly": {"kind": "goals", "poses": [[8.0, 0.0, 32.0, math.pi]]},
            },
            "planning:goal_in_unknown",
        ),
        (
            {
                "scenario": HARBOUR,
                "overrides": ("initial_pose.position=[3.0, 0.0, 4.0]", "initial_pose.rpy_deg=[0.0, 0.0, 180.0]"),
                "fly": {"kind": "waypoints", "poses": [[0.3, 0.0, 4.0, math.pi]]},
            },
            "trajectory:in_collision",
        ),
        (
            {
                "scenario": HARBOUR,
                "overrides": ("initial_pose.position=[3.0, 0.0, 4.0]",),
                "fly": {"kind": "waypoints", "poses": [[3.0, 0.0, 0.2, math.pi]]},
            },
            "trajectory:out_of_bounds",
        ),
        ({"overrides": ("initial_pose.position=[0.0, 0.0, 20.0]",)}, "config:scenario"),
        ({"overrides": ("vehicle.no_such_key=1",)}, "config:scenario"),
        ({"fly": {"kind": "trajectory", "path": "/nonexistent/path.csv"}}, "config:trajectory"),
    ],
    ids=[
        "in_structure",
        "out_of_bounds",
        "in_unknown",
        "into_wall",
        "above_bounds",
        "start_in_pile",
        "bad_set",
        "gone",
    ],
)
def test_a_case_that_cannot_run_fails_with_its_typed_reason(tmp_path: Path, changes: dict, reason: str) -> None:
    result = run_case(short_case(**changes, expect="fail", expect_reason=reason), tmp_path)
    assert (result.verdict, result.reason, result.as_expected) == ("failed", reason, True), result.message
    assert result.criteria == () and result.series is None
    assert result.message and "\n" not in result.message
    assert not (tmp_path / SERIES_NAME).exists()


def test_a_recorded_trajectory_is_flown_as_a_reference(tmp_path: Path) -> None:
    csv = tmp_path / "line.csv"
    csv.write_text("t,x,y,z,yaw_deg\n0,-10,0,20,0\n2,-10,0,20,0\n8,-10,1.5,20.5,10\n")
    spec = short_case(fly={"kind": "trajectory", "path": str(csv)})
    result = run_case(spec, tmp_path / "csv")
    assert result.verdict == "passed", result.message
    with np.load(tmp_path / "csv" / SERIES_NAME) as series:
        assert np.allclose(series["reference"][-1], [-10.0, 1.5, 20.5, math.radians(10.0)], atol=1e-6)
    # the recorded run's own series, flown again, is tracked as well
    again = run_case(replace(spec, fly={"kind": "trajectory", "path": str(tmp_path / "csv" / SERIES_NAME)}), tmp_path)
    assert again.verdict == "passed", again.message


@pytest.mark.slow
def test_mpc_on_the_ekf_passes_a_plain_flight_and_counts_its_solver_problems(tmp_path: Path) -> None:
    plain = run_case(short_case(controller="mpc", estimator="ekf"), tmp_path)
    assert plain.verdict == "passed", plain.message
    overrun = short_case(
        controller="mpc",
        overrides=("vehicle.mpc.deadline=1.0e-6",),
        criteria=without("tracking_max_error", "tracking_rms", "time_to_reach", "saturation_fraction"),
    )
    result = run_case(overrun, tmp_path)
    assert result.reason == "mpc_overruns" and values(result)["mpc_overruns"] > 10, result.message  # type: ignore[operator]
    failing = short_case(
        controller="mpc",
        overrides=(STRONG_SIDEWAYS,),
        criteria=without("tracking_max_error", "tracking_rms", "time_to_reach", "saturation_fraction"),
        settle_time=8.0,
    )
    result = run_case(failing, tmp_path)
    assert result.reason == "mpc_failures" and values(result)["mpc_failures"] > 0, result.message  # type: ignore[operator]


@pytest.mark.slow
def test_the_shipped_regression_suite_gives_every_expected_verdict(tmp_path: Path) -> None:
    from merrow.check.suite import load_suite

    suite = load_suite(LAUNCH_CONFIGS_DIR / "suites" / "regression.yaml")
    results = [run_case(spec, tmp_path / spec.case_id) for spec in suite.cases]
    wrong = [f"{r.case_id}: {r.verdict} {r.reason} ({r.message})" for r in results if not r.as_expected]
    assert not wrong, "\n".join(wrong)
    planted = [r for r in results if r.expect == "fail"]
    assert len({r.reason for r in planted}) == len(planted)  # each planted failure has its own reason


@pytest.mark.slow
def test_a_saved_map_is_planned_on_like_the_view_it_holds(tmp_path: Path) -> None:
    from merrow.check.flights import load_case_scenario, start_pose, view_map
    from merrow.sim.scene import Scene

    spec = short_case(scenario=GRAVITY_BASE, fly={"kind": "goals", "poses": [[8.0, 0.0, 32.0, math.pi]]})
    scenario = load_case_scenario(spec)
    saved = tmp_path / "start_view.bt"
    view_map(scenario, Scene.from_scenario(scenario), start_pose(scenario), spec.seed).save(saved)
    behind = run_case(replace(spec, map={"kind": "file", "path": str(saved)}), tmp_path)
    assert behind.reason == "planning:goal_in_unknown", behind.message
    # a turn on the spot stays in the water the vehicle's box is in: known free
    turn = {"kind": "goals", "poses": [[-8.0, 0.0, 32.0, math.pi / 2]]}
    seen = replace(spec, map={"kind": "file", "path": str(saved)}, fly=turn)
    result = run_case(seen, tmp_path)
    assert result.verdict == "passed", result.message
    gone = run_case(replace(spec, map={"kind": "file", "path": str(tmp_path / "none.bt")}), tmp_path)
    assert gone.reason == "config:map", gone.message
