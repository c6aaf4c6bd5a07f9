"""Thruster allocation: feasible wrenches reproduced, infeasible ones saturate visibly."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from merrow.config import load_vehicle
from merrow.control.allocation import ThrusterAllocator
from merrow.control.vehicle_model import VehicleModel
from merrow.launch_configs import LAUNCH_CONFIGS_DIR


@pytest.fixture(scope="module", params=["bluerov2_heavy", "falcon"])
def model(request: pytest.FixtureRequest) -> VehicleModel:
    return VehicleModel(load_vehicle(LAUNCH_CONFIGS_DIR / "vehicles" / f"{request.param}.yaml"))


def allocator_for(model: VehicleModel) -> ThrusterAllocator:
    return ThrusterAllocator(model.thruster_matrix, model.thrust_min, model.thrust_max)


def test_feasible_wrench_is_reproduced_within_limits(model: VehicleModel) -> None:
    allocator = allocator_for(model)
    rng = np.random.default_rng(3)
    # Wrenches made from thrusts at 40 % of the limits are feasible by construction;
    # keep only the directions this thruster layout can produce (the Falcon has 5).
    for _ in range(20):
        thrust = 0.4 * rng.uniform(model.thrust_min, model.thrust_max)
        wrench = model.thruster_matrix @ thrust
        result = allocator.allocate(wrench)
        assert np.all(result.thrust >= model.thrust_min - 1e-9) and np.all(result.thrust <= model.thrust_max + 1e-9)
        assert np.allclose(result.achieved_wrench, wrench, atol=1e-6)
        assert not result.any_saturated


def test_infeasible_wrench_reports_saturation(model: VehicleModel) -> None:
    allocator = allocator_for(model)
    wrench = np.array([10.0 * model.thrust_max.sum(), 0, 0, 0, 0, 0])
    result = allocator.allocate(wrench)
    assert result.any_saturated
    assert np.all(result.thrust >= model.thrust_min - 1e-9) and np.all(result.thrust <= model.thrust_max + 1e-9)
    assert abs(result.wrench_error[0]) > 1.0
    # It still pushes nearly as hard as the thrusters can in the requested direction.
    best = linprog(
        -model.thruster_matrix[0],
        A_eq=model.thruster_matrix[1:],
        b_eq=np.zeros(5),
        bounds=list(zip(model.thrust_min, model.thrust_max, strict=True)),
    )
    assert best.success
    assert result.achieved_wrench[0] >= 0.8 * (-best.fun)


def test_heave_has_priority_over_surge_when_saturated() -> None:
    model = VehicleModel(load_vehicle(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml"))
    allocator = allocator_for(model)
    result = allocator.allocate([1000.0, 0.0, 40.0, 0.0, 0.0, 0.0])
    assert result.any_saturated
    assert result.achieved_wrench[2] == pytest.approx(40.0, abs=1.0)


def test_bad_wrench_is_rejected() -> None:
    model = VehicleModel(load_vehicle(LAUNCH_CONFIGS_DIR / "vehicles" / "bluerov2_heavy.yaml"))
    allocator = allocator_for(model)
    with pytest.raises(ValueError, match="wrench"):
        allocator.allocate([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="wrench"):
        allocator.allocate([np.nan, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="thruster matrix"):
        ThrusterAllocator(np.zeros((5, 8)), model.thrust_min, model.thrust_max)
