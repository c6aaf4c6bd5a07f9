"""The utility of eq. (1)-(2) against hand-computed values, and current feasibility."""

import numpy as np
import pytest

from merrow.config import LAUNCH_CONFIGS_DIR, load_vehicle
from merrow.control.vehicle_model import VehicleModel
from merrow.planner.utility import UtilitySettings, UtilityWeights, current_feasibility, score_viewpoints


def test_utility_matches_hand_computation() -> None:
    settings = UtilitySettings(
        weights=UtilityWeights(2.0, 1.0, 1.0, 0.0, 1.0),
        optimal_range=3.0,
        sensing_range=6.0,
        travel_scale=10.0,
        novelty_scale=2.0,
    )
    positions = np.array([[10.0, 0.0, 30.0], [0.0, 5.0, 30.0]])
    result = score_viewpoints(
        settings,
        positions,
        frontier_seen=[40, 10],
        occupied_seen=[0, 50],
        closest_occupied=[4.5, np.nan],
        vehicle_position=[0.0, 0.0, 30.0],
        visited_positions=[[0.0, 3.0, 30.0]],
    )
    w = np.array([2.0, 1.0, 1.0, 0.0, 1.0]) / 5.0
    # Viewpoint 0: frontier 40/40, occupied 0/50, travel 10 m, range (6 - 4.5) / (6 - 3) = 0.5.
    u0 = np.array([1.0, 0.0, np.exp(-1.0), 1 - np.exp(-np.hypot(10, 3) / 2), 0.5])
    # Viewpoint 1: frontier 10/40, occupied 50/50, travel 5 m, 2 m from visited, nothing in view.
    u1 = np.array([0.25, 1.0, np.exp(-0.5), 1 - np.exp(-1.0), 0.0])
    np.testing.assert_allclose(result.scores, [u0, u1])
    np.testing.assert_allclose(result.utility, [u0 @ w, u1 @ w])
    assert result.row(1)["occupied"] == 1.0 and result.row(0)["feasibility"] == 1.0
    assert np.isclose(result.weights.sum(), 1.0)


def test_utility_is_in_unit_range_and_zero_counts_are_safe() -> None:
    rng = np.random.default_rng(3)
    n = 200
    result = score_viewpoints(
        UtilitySettings(),
        rng.uniform(-20, 20, (n, 3)),
        np.zeros(n),
        rng.integers(0, 100, n),
        rng.uniform(0, 12, n),
        [0.0, 0.0, 0.0],
        np.empty((0, 3)),
        feasibility=rng.uniform(0, 1, n),
    )
    assert np.all(result.scores[:, 0] == 0) and np.all((result.utility >= 0) & (result.utility <= 1))


def test_range_score_rises_to_the_optimal_range_and_falls_to_zero_at_the_sensing_distance() -> None:
    settings = UtilitySettings(optimal_range=2.0, sensing_range=10.0)
    closest = np.array([0.0, 1.0, 2.0, 6.0, 10.0, 12.0, np.inf])
    n = len(closest)
    result = score_viewpoints(settings, np.zeros((n, 3)), np.ones(n), np.ones(n), closest, [0.0, 0.0, 0.0], [])
    np.testing.assert_allclose(result.scores[:, 4], [0.0, 0.5, 1.0, 0.5, 0.0, 0.0, 0.0])


def test_weights_must_be_valid() -> None:
    with pytest.raises(ValueError, match="frontier: expected numbers >= 0"):
        UtilityWeights(-1.0, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="optimal_range"):
        UtilitySettings(optimal_range=0.0)
    with pytest.raises(ValueError, match="optimal_range: expected a range below sensing_range"):
        UtilitySettings(optimal_range=4.0, sensing_range=4.0)


def test_current_feasibility_follows_thrust_margin() -> None:
    model = VehicleModel(load_vehicle(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml"), 1025.0)
    still = current_feasibility(model, [0.0], [0.0, 0.0, 0.0])
    into, beam = current_feasibility(model, [0.0, np.pi / 2], [[0.65, 0.0, 0.0], [0.65, 0.0, 0.0]])
    impossible = current_feasibility(model, [0.0], [2.5, 0.0, 0.0])
    assert still[0] == 1.0
    assert impossible[0] == 0.0
    # Sway damping exceeds surge damping: beam-on to the current is harder to hold.
    assert 0.0 <= beam < into <= 1.0
