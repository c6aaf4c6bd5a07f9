"""Physics checks of the vehicle model and its integration in the simulator."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from merrow.config import ScenarioConfig, load_scenario
from merrow.control.allocation import ThrusterAllocator
from merrow.control.vehicle_model import GRAVITY, VehicleModel
from merrow.launch_configs import LAUNCH_CONFIGS_DIR
from merrow.sim.currents import ConstantCurrentSettings
from merrow.sim.simulator import Simulator, SimulatorSettings

SCENARIO = LAUNCH_CONFIGS_DIR / "scenarios" / "monopile.yaml"
OPEN_WATER = SimulatorSettings(depth_camera=False, contact=False, scene=False)


def neutral_scenario(current: tuple[float, float, float] = (0.0, 0.0, 0.0), cb_above_cg: bool = True) -> ScenarioConfig:
    """The BlueROV2 scenario with buoyancy equal to weight (and optionally CB at CG)."""
    scenario = load_scenario(SCENARIO)
    v = scenario.vehicle
    update = {"displaced_volume": v.mass / scenario.water.density}
    if not cb_above_cg:
        update["center_of_buoyancy"] = v.center_of_gravity
    vehicle = replace(v, **update)
    # the physics of the model itself: the simulator flies the file exactly
    truth = replace(scenario.truth, mismatch="none")
    return replace(scenario, vehicle=vehicle, current=ConstantCurrentSettings(velocity=current), truth=truth)


def integrate(
    model: VehicleModel, x0: np.ndarray, tau: np.ndarray, current: np.ndarray, dt: float, steps: int
) -> np.ndarray:
    step = model.casadi_rk4_step()
    out = np.empty((steps + 1, 12))
    out[0] = x0
    x = x0
    for i in range(steps):
        x = np.asarray(step(x, tau, current, dt)).ravel()
        out[i + 1] = x
    return out


def test_neutrally_buoyant_vehicle_at_rest_stays_at_rest() -> None:
    scenario = neutral_scenario()
    sim = Simulator(scenario, settings=OPEN_WATER)
    sim.setup()
    start = sim.state.eta.copy()
    sim.run(20.0)
    assert np.abs(sim.state.eta - start).max() < 1e-9
    assert np.abs(sim.state.nu).max() < 1e-9


def test_positively_buoyant_vehicle_rises() -> None:
    # The control case for the test above: the shipped BlueROV2 is 2.3 N buoyant.
    sim = Simulator(
        replace(load_scenario(SCENARIO), current=ConstantCurrentSettings(velocity=(0, 0, 0))), settings=OPEN_WATER
    )
    sim.setup()
    z0 = sim.state.eta[2]
    sim.run(5.0)
    assert sim.state.eta[2] < z0 - 0.05


def test_velocity_converges_to_uniform_current_without_thrust() -> None:
    current = np.array([0.3, -0.2, 0.05])
    sim = Simulator(neutral_scenario(tuple(current)), settings=OPEN_WATER)
    sim.setup()
    sim.set_state([0.0, 0.0, 20.0, 0.0, 0.0, np.radians(40.0)])
    sim.run(150.0)
    eta = sim.log.states["eta"]
    t = sim.log.states["t"]
    # World velocity from the last second of positions.
    last = t >= t[-1] - 1.0
    velocity = (eta[last][-1, :3] - eta[last][0, :3]) / (t[last][-1] - t[last][0])
    assert np.allclose(velocity, current, atol=2e-3), velocity
    # Recorded current is what the simulator applied.
    assert np.allclose(sim.log.states["current"], current)


def test_terminal_surge_speed_matches_thrust_damping_balance() -> None:
    scenario = neutral_scenario(cb_above_cg=False)
    model = VehicleModel(scenario.vehicle, scenario.water.density)
    surge_force = 25.0
    allocator = ThrusterAllocator(model.thruster_matrix, model.thrust_min, model.thrust_max)
    result = allocator.allocate([surge_force, 0, 0, 0, 0, 0])
    assert not result.any_saturated
    tau = model.wrench_from_thrust(result.thrust)
    assert np.allclose(tau, [surge_force, 0, 0, 0, 0, 0], atol=1e-9)
    states = integrate(model, np.zeros(12), tau, np.zeros(3), 0.01, 6000)
    d_lin = scenario.vehicle.linear_damping[0]
    d_quad = scenario.vehicle.quadratic_damping[0]
    analytic = (-d_lin + np.sqrt(d_lin**2 + 4.0 * d_quad * surge_force)) / (2.0 * d_quad)
    u = states[-1, 6]
    assert u == pytest.approx(analytic, rel=0.02)
    assert abs(u - analytic) / analytic < 1e-4  # RK4 at 100 Hz is far better than 2 %
    # No sway, heave or rotation appears; with purely quadratic sway/yaw damping a
    # 1e-10 N allocation residual still gives sqrt-sized 1e-5 velocities.
    assert np.abs(states[-1, 7:]).max() < 1e-4


def kinetic_energy(model: VehicleModel, nu: np.ndarray) -> np.ndarray:
    return 0.5 * np.einsum("ni,ij,nj->n", nu, model.mass_matrix, nu)


def test_energy_decays_with_damping_and_is_conserved_without() -> None:
    scenario = neutral_scenario(cb_above_cg=False)
    nu0 = np.array([0.5, 0.3, -0.2, 0.3, -0.2, 0.4])
    x0 = np.concatenate([[0, 0, 20, 0, 0, 0], nu0])
    model = VehicleModel(scenario.vehicle, scenario.water.density)
    damped = kinetic_energy(model, integrate(model, x0, np.zeros(6), np.zeros(3), 0.01, 3000)[:, 6:])
    assert np.all(np.diff(damped) <= 1e-12)
    assert damped[-1] < 0.01 * damped[0]
    free = replace(scenario.vehicle, linear_damping=(0.0,) * 6, quadratic_damping=(0.0,) * 6)
    free_model = VehicleModel(free, scenario.water.density)
    conserved = kinetic_energy(free_model, integrate(free_model, x0, np.zeros(6), np.zeros(3), 0.005, 1000)[:, 6:])
    # Coriolis and centripetal forces do no work: energy stays (RK4 error only).
    assert np.abs(conserved / conserved[0] - 1.0).max() < 1e-5
    assert np.abs(free_model.restoring(x0[:6])).max() < 1e-12


def test_numpy_and_casadi_models_agree() -> None:
    scenario = load_scenario(SCENARIO)
    model = VehicleModel(scenario.vehicle, scenario.water.density)
    derivative = model.casadi_derivative()
    step = model.casadi_rk4_step()
    rng = np.random.default_rng(7)
    for _ in range(20):
        x = np.concatenate([rng.uniform(-5, 5, 3), rng.uniform(-0.6, 0.6, 3), rng.uniform(-0.5, 0.5, 6)])
        tau = rng.uniform(-40, 40, 6)
        current = rng.uniform(-0.5, 0.5, 3)
        assert np.allclose(
            np.asarray(derivative(x, tau, current)).ravel(), model.derivative(x, tau, current), rtol=1e-10, atol=1e-10
        )
        assert np.allclose(
            np.asarray(step(x, tau, current, 0.01)).ravel(),
            model.rk4_step(x, tau, current, 0.01),
            rtol=1e-10,
            atol=1e-12,
        )


def test_restoring_force_is_net_buoyancy() -> None:
    scenario = load_scenario(SCENARIO)
    model = VehicleModel(scenario.vehicle, scenario.water.density)
    g = model.restoring(np.zeros(6))
    net = scenario.vehicle.mass * GRAVITY - scenario.water.density * GRAVITY * scenario.vehicle.displaced_volume
    assert g[2] == pytest.approx(-net)
    # Rolled 10 deg, buoyancy above gravity gives a moment back towards level.
    assert model.restoring(np.array([0, 0, 0, np.radians(10), 0, 0]))[3] > 0
