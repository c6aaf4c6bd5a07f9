"""MPC: tracking, current compensation, limits, fallbacks, bad input."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from merrow.config import load_scenario
from merrow.control.mpc import HORIZON_RANGE, MPCController, MPCSettings, reduced_dynamics
from merrow.control.vehicle_model import VehicleModel
from merrow.estimation.ekf import ekf_at_start
from merrow.frames import Pose
from merrow.launch_configs import __file__ as _configs_init
from merrow.sim.references import HoldPose, Orbit
from merrow.sim.simulator import Simulator, SimulatorSettings
from merrow.types import ReferenceSample, VehicleState

SCENARIO = Path(_configs_init).parent / "scenarios" / "monopile.yaml"


@pytest.fixture(scope="module")
def model() -> VehicleModel:
    return VehicleModel(load_scenario(SCENARIO).vehicle)


@pytest.fixture(scope="module")
def rk4(model: VehicleModel):
    return model.casadi_rk4_step()


def _run(model, rk4, mpc, reference, duration, current=(0.0, 0.0, 0.0), told=1.0, x0=None, settle=0.0):
    """Truth closed loop at the MPC rate on the 6-DOF model (10 RK4 substeps per tick)."""
    current = np.asarray(current, dtype=float)
    x = np.zeros(12) if x0 is None else np.asarray(x0, dtype=float).copy()
    dt = mpc.settings.dt
    errors, thrusts = [], []
    for k in range(int(round(duration / dt))):
        t = k * dt
        state = VehicleState(t, x[:6].copy(), x[6:].copy(), current * told)
        thrust = mpc.step(t, state, reference.sample(t))
        thrusts.append(thrust)
        tau = model.thruster_matrix @ thrust
        for _ in range(10):
            x = np.asarray(rk4(x, tau, current, dt / 10)).ravel()
        if t + dt >= settle:
            errors.append(np.linalg.norm(x[:3] - reference.sample(t + dt).position[:3]))
    return x, np.array(errors), np.array(thrusts)


def _orbit(revolutions: float = 0.3) -> Orbit:
    return Orbit([0.0, 0.0], 8.0, 20.0, 0.3, start_angle=math.pi, revolutions=revolutions)


def _orbit_start() -> np.ndarray:
    x0 = np.zeros(12)
    x0[:3] = [-8.0, 0.0, 20.0]
    return x0


def test_reduced_model_is_the_shared_model_at_zero_roll_and_pitch(model: VehicleModel) -> None:
    f = reduced_dynamics(model)
    rng = np.random.default_rng(3)
    x8 = rng.normal(size=8) * 0.3
    thrust = rng.uniform(-20, 20, size=model.n_thrusters)
    current = np.array([0.3, -0.2, 0.05])
    full = np.zeros(12)
    full[[0, 1, 2, 5, 6, 7, 8, 11]] = x8
    expected = model.derivative(full, model.thruster_matrix @ thrust, current)[[0, 1, 2, 5, 6, 7, 8, 11]]
    assert np.allclose(np.asarray(f(x8, thrust, current)).ravel(), expected, atol=1e-12)


def test_tracks_a_step_in_position_and_yaw(model, rk4) -> None:
    mpc = MPCController(model)
    target = HoldPose(Pose([1.5, -1.0, 20.5], [0.0, 0.0, 0.8]))
    x0 = np.zeros(12)
    x0[2] = 20.0
    x, _, thrusts = _run(model, rk4, mpc, target, 15.0, x0=x0)
    assert np.linalg.norm(x[:3] - [1.5, -1.0, 20.5]) < 0.03
    assert abs(x[5] - 0.8) < 0.02
    assert abs(x[3]) < 0.05 and abs(x[4]) < 0.05  # roll and pitch stay small
    # an occasional QP failure is bridged by the shifted plan; it must stay rare
    assert mpc.status.failures <= 0.02 * mpc.status.solves and mpc.status.station_keeping_steps == 0
    assert mpc.status.mode == "mpc"


@pytest.mark.slow
def test_tracks_a_circle(model, rk4) -> None:
    orbit = _orbit()
    mpc = MPCController(model, trajectory=orbit)
    _, errors, _ = _run(model, rk4, mpc, orbit, 40.0, x0=_orbit_start(), settle=10.0)
    assert np.sqrt(np.mean(errors**2)) < 0.03


@pytest.mark.slow
def test_current_compensation_beats_ignoring_it(model, rk4) -> None:
    orbit = _orbit()
    current = (0.5, 0.0, 0.0)
    rms = {}
    for told in (1.0, 0.0):
        mpc = MPCController(model, MPCSettings(compensate_current=bool(told)), trajectory=orbit)
        _, errors, _ = _run(model, rk4, mpc, orbit, 40.0, current=current, x0=_orbit_start(), settle=15.0)
        rms[told] = float(np.sqrt(np.mean(errors**2)))
    assert rms[1.0] < 0.03
    assert rms[1.0] < 0.25 * rms[0.0]


@pytest.mark.slow
def test_closed_loop_with_the_current_estimated_by_the_ekf() -> None:
    """Simulator (6-DOF, IMU/VO/pressure) -> EKF -> MPC, current 0.5 m/s unknown at start.

    On the vehicle file, so that what is measured is the current's compensation; on the
    shipped drawn vehicle (seed 5) the compensated error is 0.31 of the uncompensated
    one instead of 0.24 (benchmarks/control.py measures the mismatch).
    """
    base = load_scenario(SCENARIO)
    scenario = replace(
        base,
        current=replace(base.current, velocity=(0.5, 0.0, 0.0)),
        initial_pose=replace(base.initial_pose, position=(-8.0, 0.0, 20.0)),
        truth=replace(base.truth, mismatch="none"),
    )
    model = VehicleModel(scenario.vehicle, scenario.water.density)
    orbit = _orbit()
    rms = {}
    for compensate in (True, False):
        mpc = MPCController(model, MPCSettings(compensate_current=compensate), trajectory=orbit)
        ekf = ekf_at_start(scenario.initial_pose.pose, model)
        sim = Simulator(
            scenario,
            mpc,
            ekf,
            seed=5,
            settings=SimulatorSettings(controller_rate=10.0, depth_camera=False, scene=False, contact=False),
        )
        sim.setup()
        control_errors = []
        for _ in range(4000):
            r = sim.step(orbit)
            if r.t >= 15.0:
                # the controller's own error: reference against the state it is given
                control_errors.append(np.linalg.norm(r.estimate.eta[:3] - orbit.sample(r.t).position[:3]))
        rms[compensate] = float(np.sqrt(np.mean(np.square(control_errors))))
        if compensate:
            assert np.linalg.norm(ekf.estimate(sim.t).current_ned - [0.5, 0.0, 0.0]) < 0.05
            assert np.all(np.abs(sim.log.states["thrust"]) <= 40.0 + 1e-9)
    assert rms[True] < 0.05
    assert rms[True] < 0.3 * rms[False]


def test_thruster_limits_are_never_exceeded_on_a_large_step(model, rk4) -> None:
    mpc = MPCController(model)
    target = HoldPose(Pose([10.0, 5.0, 25.0], [0.0, 0.0, 2.5]))
    x0 = np.zeros(12)
    x0[2] = 20.0
    _, _, thrusts = _run(model, rk4, mpc, target, 5.0, x0=x0)
    assert np.all(thrusts >= model.thrust_min - 1e-9) and np.all(thrusts <= model.thrust_max + 1e-9)
    # the step is large enough to saturate: the bounds are really active
    assert np.any(np.isclose(thrusts, model.thrust_max, atol=1e-3) | np.isclose(thrusts, model.thrust_min, atol=1e-3))


def _hover_state(t: float) -> VehicleState:
    return VehicleState(t, np.array([0.0, 0.0, 20.0, 0.0, 0.0, 0.0]), np.zeros(6), np.zeros(3))


def test_fallback_engages_on_injected_solver_failure(model) -> None:
    settings = MPCSettings(max_shifted_steps=3, deadline=None)  # only the injected failures count
    mpc = MPCController(model, settings)
    ref = ReferenceSample(0.0, np.array([1.0, 0.0, 20.0, 0.0]), np.zeros(4), np.zeros(4))
    mpc.step(0.0, _hover_state(0.0), ref)
    plan = mpc._plan.copy()
    good_solver = mpc._solver

    def broken(*_args):
        raise RuntimeError("injected failure")

    mpc._solver = broken
    first = mpc.step(0.1, _hover_state(0.1), ref)
    assert mpc.status.mode == "shifted" and mpc.status.failures == 1
    # the shifted plan is the previous solution one interval on (plus the tilt damper, zero here)
    assert np.allclose(first, np.clip(plan[1], model.thrust_min, model.thrust_max), atol=1e-9)
    for k in range(2, 6):
        thrust = mpc.step(0.1 * k, _hover_state(0.1 * k), ref)
        assert np.all(np.isfinite(thrust)) and np.all(thrust <= model.thrust_max) and np.all(thrust >= model.thrust_min)
    assert mpc.status.shifted_plan_steps == 3
    assert mpc.status.station_keeping_steps == 2 and mpc.status.mode == "station"
    assert mpc.status.failures == 5
    mpc._solver = good_solver
    mpc.step(0.6, _hover_state(0.6), ref)
    assert mpc.status.mode == "mpc"


def test_non_finite_result_and_overrun_count_as_failures(model) -> None:
    mpc = MPCController(model, MPCSettings(deadline=1e-9))
    ref = ReferenceSample(0.0, np.array([0.0, 0.0, 20.0, 0.0]), np.zeros(4), np.zeros(4))
    thrust = mpc.step(0.0, _hover_state(0.0), ref)
    assert mpc.status.overruns == 1 and mpc.status.mode == "station"
    assert np.all(np.isfinite(thrust))
    mpc = MPCController(model, MPCSettings(deadline=None))
    real = mpc._solver
    mpc._solver = lambda *a: (np.full_like(real(*a)[0], np.nan), True, 1e-4, "nan")
    mpc.step(0.0, _hover_state(0.0), ref)
    assert mpc.status.failures == 1 and mpc.status.mode == "station"


def test_nan_state_holds_station_on_the_last_good_estimate(model) -> None:
    mpc = MPCController(model)
    ref = ReferenceSample(0.0, np.array([5.0, 0.0, 20.0, 0.0]), np.zeros(4), np.zeros(4))
    mpc.step(0.0, _hover_state(0.0), ref)
    bad = VehicleState(0.1, np.array([np.nan, 0.0, 20.0, 0.0, 0.0, 0.0]), np.zeros(6), np.zeros(3))
    thrust = mpc.step(0.1, bad, ref)
    assert mpc.status.bad_state and mpc.status.bad_states == 1 and mpc.status.mode == "station"
    assert np.all(np.isfinite(thrust)) and np.all(thrust <= model.thrust_max) and np.all(thrust >= model.thrust_min)
    # holding the last good pose (at rest there): only the buoyancy is compensated, no push towards x = 5
    wrench = model.thruster_matrix @ thrust
    assert abs(wrench[0]) < 1e-6 and wrench[2] == pytest.approx(model.buoyancy - model.weight, abs=1e-6)
    mpc.step(0.2, _hover_state(0.2), ref)
    assert not mpc.status.bad_state


def test_ipopt_mode_agrees_with_rti_near_convergence(model) -> None:
    ref = ReferenceSample(0.0, np.array([0.3, 0.0, 20.0, 0.0]), np.zeros(4), np.zeros(4))
    rti = MPCController(model, MPCSettings(deadline=None))
    for _ in range(5):  # a few RTI iterations on the same problem converge
        thrust_rti = rti.step(0.0, _hover_state(0.0), ref)
        rti._last_thrust = np.zeros(model.n_thrusters)
    ipopt = MPCController(model, MPCSettings(solver="ipopt", deadline=None))
    thrust_ipopt = ipopt.step(0.0, _hover_state(0.0), ref)
    assert ipopt.status.failures == 0
    assert np.allclose(thrust_rti, thrust_ipopt, rtol=0.05, atol=0.1)
    assert np.abs(thrust_ipopt).max() > 5.0  # a real push, not a trivial agreement at zero


@pytest.mark.parametrize(
    "kwargs",
    [
        {"horizon": 1},
        {"horizon": 201},
        {"dt": -0.1},
        {"dt": 1.5},
        {"solver": "acados"},
        {"qp_solver": "osqp"},
        {"deadline": 0.0},
        {"position_weight": (1.0, 1.0, 1.0)},
        {"velocity_weight": (1.0, 1.0, -1.0, 1.0)},
        {"terminal_factor": math.nan},
        {"tilt_gains": (1.0,)},
        {"station_gains": (1.0, -2.0)},
        {"max_position_error": 0.0},
        {"max_shifted_steps": -1},
    ],
)
def test_bad_settings_are_rejected_naming_the_field(kwargs) -> None:
    (name,) = kwargs
    with pytest.raises(ValueError, match=f"^{name}: "):
        MPCSettings(**kwargs)


def test_horizon_bounds_are_inclusive() -> None:
    assert MPCSettings(horizon=HORIZON_RANGE[0]).horizon == 2
    assert MPCSettings(horizon=HORIZON_RANGE[1]).horizon == 200


@pytest.mark.slow  # compiles the solver with a C compiler
def test_compiled_solver_is_cached_on_disk_and_gives_the_same_commands(model, tmp_path) -> None:
    # no deadline: a slow tick on a busy machine must not swap in a fallback command
    settings = MPCSettings(horizon=3, jit=True, jit_cache_dir=str(tmp_path), deadline=None)
    ref = ReferenceSample(0.0, np.array([1.0, 0.5, 20.0, 0.2]), np.zeros(4), np.zeros(4))
    compiled = MPCController(model, settings)
    libraries = sorted(tmp_path.glob("*.so"))
    assert len(libraries) == 1
    stamp = libraries[0].stat().st_mtime_ns
    again = MPCController(model, settings)  # loads the cached library, no rebuild
    assert sorted(tmp_path.glob("*.so")) == libraries and libraries[0].stat().st_mtime_ns == stamp
    plain = MPCController(model, replace(settings, jit=False))
    for mpc in (compiled, again):
        assert np.allclose(mpc.step(0.0, _hover_state(0.0), ref), plain.step(0.0, _hover_state(0.0), ref), atol=1e-9)
        plain = MPCController(model, replace(settings, jit=False))


@pytest.mark.slow
def test_a_full_circle_in_half_a_metre_per_second_with_heading_freedom(model, rk4) -> None:
    """Facing the pile, the part of the circle run with the current needs about 140 N of
    sway (0.8 m/s sideways through the water) against 99 N available, and the vehicle is
    swept off (benchmarks/control.py shows it). With a low yaw weight the MPC turns its
    surge axis into the flow there and holds the path all the way round."""
    orbit = Orbit([0.0, 0.0], 8.0, 20.0, 0.3, start_angle=math.pi, revolutions=1.0)
    position_priority = MPCSettings(position_weight=(200.0, 200.0, 200.0, 0.5), velocity_weight=(10.0, 10.0, 10.0, 0.2))
    mpc = MPCController(model, position_priority, trajectory=orbit)
    _, errors, thrusts = _run(
        model, rk4, mpc, orbit, orbit.duration, current=(0.5, 0.0, 0.0), x0=_orbit_start(), settle=10.0
    )
    assert float(np.sqrt(np.mean(errors**2))) < 0.03
    assert np.isclose(thrusts, model.thrust_max, atol=1e-3).any()  # it does work at the limit


def test_mpc_and_ekf_are_wired_for_the_simulator() -> None:
    from merrow.estimation.ekf import NavigationEkf
    from merrow.wiring import make_controller, make_estimator

    scenario = load_scenario(SCENARIO)
    sim = Simulator(scenario, seed=2, settings=SimulatorSettings(depth_camera=False, scene=False, contact=False))
    sim.controller = make_controller("mpc", scenario, sim.model)
    sim.estimator = make_estimator("ekf", scenario, sim.model)
    assert isinstance(sim.controller, MPCController) and isinstance(sim.estimator, NavigationEkf)
    start = sim.state.eta.copy()
    sim.run(5.0)  # holds the initial pose, in the scenario's current, from the EKF's estimate
    assert np.linalg.norm(sim.state.eta[:3] - start[:3]) < 0.1
    assert sim.controller.status.solves > 0 and sim.estimator.status.accepted.get("visual_odometry", 0) > 0
