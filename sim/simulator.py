"""The closed-loop simulator: vehicle dynamics, current, sensors, contact, controller.

Lifecycle (py_trees style): ``Simulator(...)`` builds everything that needs no scene
(model, integrator, seeds); :meth:`Simulator.setup` connects the scene, the sensors and
the current; :meth:`Simulator.step` / :meth:`Simulator.run` advance time.

One step of length ``dt = scenario.simulation.dt`` at time ``t``:

1. contact of the vehicle box with the scene at ``settings.contact_rate`` (one
   :class:`CollisionEvent` per episode of touching, not per check);
2. every sensor whose time has come measures the true state (the IMU with the
   acceleration under the thrust held until now); messages go to the estimator. With
   ``sensors.sensing: stereo`` the depth frames and the odometry come from a rendered
   stereo pair through the vision front end (:mod:`merrow.sim.stereo_camera`), and the
   pair travels in :attr:`StepResult.images`;
3. at the start of each controller period (default 20 Hz) the current at the
   vehicle, ``current.velocity(t, position)`` (NED), is sampled and the controller
   gets the estimate (or the true state without an estimator) and the reference at
   ``t`` and returns thruster forces; both are held over the period;
4. RK4 over ``dt`` (CasADi-compiled :meth:`VehicleModel.casadi_rk4_step`, the steps
   of one period evaluated in one call, compiled to C when a compiler is at hand), the
   current entering through the relative velocity ``nu_r = nu - nu_c``.

The vehicle integrated is :attr:`Simulator.plant`, drawn from the scenario's ``truth:``
(:mod:`merrow.sim.truth`); :attr:`Simulator.model` is the nominal vehicle file, the
model the stack is given. With a perturbed truth the commanded thrust goes through the
thrusters' deadband, forward/reverse gains and first-order lag (the force of each
step is the lag's mean over the step) and a tether's pull is added, held over the
period like the current; with ``mismatch: none`` the plant is the nominal model and
the thrust is applied as commanded, as before.

Each sensor fires at the first step on or after each multiple of its period (a
sensor faster than ``1 / dt`` fires every step). All randomness comes from one seed
(the scenario's, or the ``seed`` argument), split into independent streams per
sensor, so a run is reproducible.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any, Callable

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from merrow.control.vehicle_model import VehicleModel
from merrow.frames import FloatArray, Pose, rotation_matrix
from merrow.sim.ahrs import Ahrs
from merrow.sim.currents import CurrentModel, current_model
from merrow.sim.dvl import Dvl
from merrow.sim.dynamics_block import DynamicsBlock, Schedule, compiled_or_none
from merrow.sim.imu import Imu
from merrow.sim.pressure import PressureSensor
from merrow.sim.references import HoldPose
from merrow.sim.sim_log import ControlTick, Message, SimulationLog, StepResult
from merrow.sim.truth import Truth, draw_truth, tether_force
from merrow.sim.visual_odometry import VisualOdometry
from merrow.sim.world import World
from merrow.types import (
    CollisionEvent,
    Controller,
    DepthFrame,
    Estimator,
    ReferenceSample,
    StereoPair,
    Trajectory,
    VehicleState,
    VisualOdometrySample,
)

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SimulatorSettings:
    """Options of the simulator beyond the scenario.

    Attributes:
        controller_rate: Rate at which the controller runs (Hz), rounded to a whole
            number of integration steps per period; its thrust is held between
            updates, and so is the water current, sampled at the vehicle at the start
            of each period (currents change over seconds to hours, a period is 50 ms).
        depth_camera: Render stereo depth frames (the costliest sensor; VO then skips
            its view checks when off).
        contact: Check vehicle-scene contact.
        contact_rate: Rate of the contact check (Hz); None checks every step. At ROV
            speeds (< 1 m/s) the vehicle moves less than 5 cm between checks at the
            default 20 Hz, far less than its smallest size, so no contact is missed;
            a check costs about as much as three integration steps.
        clearance_rate: Rate (Hz) at which the distance from the vehicle box to the
            structures is measured for :attr:`Simulator.min_clearance`, at the contact
            checks (so at most ``contact_rate``); None measures at every contact check.
            A measurement is a coal distance query (about 25 us), skipped when bounding
            boxes or an earlier distance already prove the vehicle farther than the
            record. At the default 5 Hz an ROV (< 0.5 m/s) moves under 10 cm between
            measurements.
        scene: Build the scene in :meth:`Simulator.setup` (needed by the depth camera
            and the contact check); off for pure dynamics in open water.
        compiled_dynamics: Compile the integration of a controller period to C (once
            per machine, about 1 s with gcc, kept in ``compile_cache_dir``): the same
            operations in the same order (no FMA contraction), so the same results bit
            for bit as CasADi's virtual machine, which is used when no C compiler is
            found or compiling fails, for partial periods and for a perturbed plant
            (:mod:`merrow.sim.truth`), which is new in every run.
        compile_cache_dir: Directory of the compiled integrators, keyed by a hash of
            their code; None uses ``~/.cache/merrow/sim``.
    """

    controller_rate: float = 20.0
    depth_camera: bool = True
    contact: bool = True
    contact_rate: float | None = 20.0
    clearance_rate: float | None = 5.0
    scene: bool = True
    compiled_dynamics: bool = True
    compile_cache_dir: str | None = None

    def __post_init__(self) -> None:
        if not self.controller_rate > 0:
            raise ValueError(f"SimulatorSettings.controller_rate: expected a rate > 0 Hz, got {self.controller_rate}")
        if self.contact_rate is not None and not self.contact_rate > 0:
            raise ValueError(f"SimulatorSettings.contact_rate: expected a rate > 0 Hz or None, got {self.contact_rate}")
        if self.clearance_rate is not None and not self.clearance_rate > 0:
            raise ValueError(
                f"SimulatorSettings.clearance_rate: expected a rate > 0 Hz or None, got {self.clearance_rate}"
            )


class Simulator:
    """Closed-loop simulation of one scenario.

    Args:
        scenario: The scenario (vehicle, water, structures, current, sensors).
        controller: Turns state and reference into thrust; None applies the thrust set
            with :meth:`set_thrust` (zero by default).
        estimator: Consumes the sensor messages and gives the controller its state;
            None gives the controller the true state.
        seed: Seed of every random source; None uses ``scenario.seed``.
        settings: Options (controller rate, which parts run).
    """

    def __init__(
        self,
        scenario: World,
        controller: Controller | None = None,
        estimator: Estimator | None = None,
        seed: int | None = None,
        settings: SimulatorSettings | None = None,
    ) -> None:
        self.scenario = scenario
        self.controller = controller
        self.estimator = estimator
        self.seed = int(scenario.seed if seed is None else seed)
        if self.seed < 0:
            raise ValueError(f"seed: expected an integer >= 0, got {self.seed}")
        self.settings = settings or SimulatorSettings()
        self.dt = float(scenario.simulation.dt)
        self.model = VehicleModel(scenario.vehicle, scenario.water.density)
        # streams 0-4: the sensors (setup); 5: the truth; 6: the DVL
        truth_seed = int(np.random.SeedSequence(self.seed).spawn(7)[5].generate_state(1)[0])
        self.truth: Truth = draw_truth(scenario.truth, scenario.vehicle, scenario.water.density, truth_seed)
        self.plant = VehicleModel(self.truth.vehicle, scenario.water.density) if self.truth.perturbed else self.model
        self._ideal_plant = self.truth.ideal_thrusters and self.truth.tether is None
        self._force = np.zeros(self.model.n_thrusters)
        self._block_force = np.zeros((0, self.model.n_thrusters))
        self._step_fn = self._build_step_function()
        self._blocks: dict[int, DynamicsBlock] = {}
        self._u = np.zeros(10)
        self._u[9] = self.dt
        self._period_steps = max(1, int(round(1.0 / (self.settings.controller_rate * self.dt))))
        self._block_x = np.zeros((0, 12))
        self._block_xdot = np.zeros((0, 12))
        self._block_current = np.zeros(3)
        self._block_n = 0
        self._block_i = 0
        start = scenario.initial_pose
        self._x = np.zeros(12)
        self._x[:3] = start.position
        self._x[3:6] = np.radians(start.rpy_deg)
        self._thrust = np.zeros(self.model.n_thrusters)
        self._tau = np.zeros(6)
        self._xdot = np.zeros(12)
        self._k = 0
        self._estimate = VehicleState(0.0, self._x[:6].copy(), self._x[6:].copy(), np.zeros(3))
        self._in_contact = False
        self._min_clearance = math.inf
        self._ready = False
        self.log = SimulationLog.empty(self.model.n_thrusters)
        self.scene: Any = None
        self.current: CurrentModel | None = None
        self.imu: Imu | None = None
        self.pressure: PressureSensor | None = None
        self.ahrs: Ahrs | None = None
        self.visual_odometry: VisualOdometry | None = None
        self.dvl: Dvl | None = None
        self.depth_camera: Any = None
        self.stereo_camera: Any = None
        self._last_depth: DepthFrame | None = None
        self._images: StereoPair | None = None
        self._schedules: dict[str, Schedule] = {}
        self._control_tick: ControlTick | None = None
        self._contact_schedule = Schedule(self.settings.contact_rate or 1.0 / self.dt, self.dt)
        self._clearance_schedule = Schedule(self.settings.clearance_rate or 1.0 / self.dt, self.dt)
        self._vehicle_size = np.asarray(scenario.vehicle.size, dtype=float)
        self._default_reference = HoldPose(Pose.from_eta(self._x[:6]))

    def _build_step_function(self) -> ca.Function:
        # step(x, u = [tau, current, dt]) -> (x_next, x_dot at x_next under the same
        # held input: what the IMU feels at the start of the next step).
        step = self.plant.casadi_rk4_step()
        derivative = self.plant.casadi_derivative()
        x = ca.SX.sym("x", 12)
        u = ca.SX.sym("u", 10)
        tau, current, dt = u[0:6], u[6:9], u[9]
        x_next = step(x, tau, current, dt)
        return ca.Function("sim_step", [x, u], [x_next, derivative(x_next, tau, current)])

    def _block(self, n: int) -> DynamicsBlock:
        block = self._blocks.get(n)
        if block is None:
            function = self._step_fn.mapaccum(f"sim_block_{n}", n)
            # the common case is worth compiling; a drawn plant is new every run seed and
            # compiling it (about 7 s) would cost more than the VM's extra 25 % over a run
            if n == self._period_steps and self.settings.compiled_dynamics and not self.truth.perturbed:
                function = compiled_or_none(function.expand(), self.settings.compile_cache_dir) or function
            block = self._blocks[n] = DynamicsBlock(function, n)
        return block

    def _plant_inputs(self, n: int, current: FloatArray) -> FloatArray:
        """Per-step inputs ``(n, 10)`` of the plant: lagged thruster forces, the tether, the current."""
        truth = self.truth
        rows, self._block_force = truth.thruster_forces(self._thrust, self._force, n, self.dt)
        inputs = np.empty((n, 10))
        inputs[:, 0:6] = rows @ self.plant.thruster_matrix.T
        if truth.tether is not None:
            eta, nu = self._x[:6], self._x[6:]
            rotation = rotation_matrix(eta[3:6])
            relative = np.asarray(current, dtype=float) - rotation @ nu[:3]
            inputs[:, 0:3] += rotation.T @ tether_force(truth.tether, eta[:3], relative)
        inputs[:, 6:9] = current
        inputs[:, 9] = self.dt
        return inputs

    def _plant_wrench(self) -> FloatArray:
        """The wrench the thrusters give the plant now."""
        return self._tau if self._ideal_plant else self.plant.thruster_matrix @ self._force

    def _integrate_block(self, n: int, current: FloatArray) -> None:
        if self._ideal_plant:
            self._u[0:6] = self._tau
            self._u[6:9] = current
            inputs = self._u
        else:
            inputs = self._plant_inputs(n, current)
        self._block_x, self._block_xdot = self._block(n).evaluate(self._x, inputs)
        if not np.isfinite(self._block_x).all():
            raise FloatingPointError(
                f"vehicle state became non-finite after t={self.t:.3f} s (from {self._x.tolist()})"
            )
        self._block_current = np.asarray(current, dtype=float).copy()
        self._block_n = n
        self._block_i = 0

    def setup(self, scene: Any = None) -> None:
        """Connect the scene, the sensors and the current.

        Args:
            scene: A ready :class:`merrow.sim.scene.Scene`; None builds one from the
                scenario (unless ``settings.scene`` is off).
        """
        # a fifth stream for the AHRS leaves the first four (and older runs) unchanged;
        # 5: the truth, 6: the DVL, 7: the stereo images
        seeds = np.random.SeedSequence(self.seed).spawn(8)
        rngs = [np.random.default_rng(s) for s in seeds]
        sensors = self.scenario.sensors
        if scene is None and self.settings.scene:
            from merrow.sim.scene import Scene

            scene = Scene.from_scenario(self.scenario)
        self.scene = scene
        self.current = current_model(self.scenario.current, self.seed)
        self.imu = Imu(sensors.imu, rngs[0])
        self.pressure = PressureSensor(sensors.pressure, rngs[1])
        self.visual_odometry = VisualOdometry(sensors.visual_odometry, rngs[2])
        self.ahrs = Ahrs(sensors.ahrs, rngs[4])
        if sensors.dvl is not None:
            water = self.scenario.water
            self.dvl = Dvl(sensors.dvl, water.depth if water.seabed else None, rngs[6])
        if self.settings.depth_camera and scene is not None:
            from merrow.sim.depth_camera import DepthCamera

            self.depth_camera = DepthCamera(
                sensors.depth_camera,
                scene,
                int(seeds[3].generate_state(1)[0]),
                visibility=self.scenario.water.visibility,
            )
        if sensors.sensing == "stereo":
            if self.depth_camera is None:
                raise ValueError(
                    "sensors.sensing: 'stereo' renders the depth camera's view: it needs the scene and the "
                    "depth camera (SimulatorSettings.scene and depth_camera on)"
                )
            from merrow.sim.stereo_camera import StereoCamera

            self.stereo_camera = StereoCamera(
                sensors.stereo,
                self.depth_camera,
                scene,
                int(seeds[7].generate_state(1)[0]),
                visibility=self.scenario.water.visibility,
            )
        self._schedules = {
            "imu": Schedule(sensors.imu.rate, self.dt),
            "pressure": Schedule(sensors.pressure.rate, self.dt),
            "ahrs": Schedule(sensors.ahrs.rate, self.dt),
            "depth": Schedule(sensors.depth_camera.rate, self.dt),
            "vo": Schedule(sensors.visual_odometry.rate, self.dt),
            "stereo": Schedule(sensors.stereo.rate, self.dt),
        }
        if sensors.dvl is not None:
            self._schedules["dvl"] = Schedule(sensors.dvl.rate, self.dt)
        self._xdot = np.asarray(
            self.plant.derivative(self._x, self._plant_wrench(), self.current.velocity(0.0, self._x[:3])), dtype=float
        )
        self._ready = True

    @property
    def ready(self) -> bool:
        """True once :meth:`setup` has run."""
        return self._ready

    @property
    def t(self) -> float:
        """Simulated time (s) of the next step."""
        return self._k * self.dt

    @property
    def state(self) -> VehicleState:
        """The true state now (with the current at the vehicle)."""
        current = self.current.velocity(self.t, self._x[:3]) if self.current is not None else np.zeros(3)
        return VehicleState(self.t, self._x[:6].copy(), self._x[6:].copy(), current)

    def set_state(self, eta: ArrayLike, nu: ArrayLike | None = None) -> None:
        """Place the vehicle (pose NED, body velocity FRD) before or between steps."""
        self._x[:6] = np.asarray(eta, dtype=float).reshape(6)
        self._x[6:] = 0.0 if nu is None else np.asarray(nu, dtype=float).reshape(6)
        self._block_n = 0  # integrate afresh from here
        if self.current is not None:
            self._xdot = np.asarray(
                self.plant.derivative(self._x, self._plant_wrench(), self.current.velocity(self.t, self._x[:3])),
                dtype=float,
            )

    def set_thrust(self, thrust: ArrayLike) -> None:
        """Thruster forces (N) applied while no controller is attached (clipped to limits)."""
        thrust = np.asarray(thrust, dtype=float)
        if thrust.shape != (self.model.n_thrusters,):
            raise ValueError(f"expected {self.model.n_thrusters} thruster forces, got shape {thrust.shape}")
        self._thrust = np.clip(thrust, self.model.thrust_min, self.model.thrust_max)
        self._tau = self.model.thruster_matrix @ self._thrust
        self._block_n = 0  # integrate afresh from here

    @property
    def min_clearance(self) -> float | None:
        """Smallest distance (m) between the vehicle box and any structure so far.

        Measured at the contact checks, at ``settings.clearance_rate``, with coal's
        box-to-mesh distance (:meth:`merrow.sim.scene.Scene.vehicle_clearance`); the
        seabed does not count, a box touching or inside a structure counts 0. None
        before the first check or without contact checks.
        """
        return self._min_clearance if math.isfinite(self._min_clearance) else None

    def _check_contact(self, t: float, eta: FloatArray) -> CollisionEvent | None:
        pose = Pose.from_eta(eta)
        contact = self.scene.vehicle_contact(t, pose, self._vehicle_size)
        if self._clearance_schedule.due(self._k):
            # The scene only measures structures that could beat the record.
            self._min_clearance = min(
                self._min_clearance, self.scene.vehicle_clearance(pose, self._vehicle_size, limit=self._min_clearance)
            )
        touching = contact is not None
        event = None
        if touching and not self._in_contact:
            event = contact
            self.log.collisions.append(event)
            logger.info("contact with %s at t=%.2f s (penetration %.3f m)", event.what, t, event.penetration)
        self._in_contact = touching
        return event

    def _sense(self, t: float, eta: FloatArray, nu: FloatArray) -> list[Message]:
        messages: list[Message] = []
        self._images = None
        s = self._schedules
        k = self._k
        assert (
            self.imu is not None
            and self.pressure is not None
            and self.ahrs is not None
            and self.visual_odometry is not None
        )  # setup() made them
        if s["imu"].due(k):
            sample = self.imu.measure(t, eta, nu, self._xdot[6:])
            self.log.imu.append(t, sample.angular_velocity, sample.specific_force)
            messages.append(sample)
        if s["pressure"].due(k):
            reading = self.pressure.measure(t, eta)
            self.log.pressure.append(t, reading.depth)
            messages.append(reading)
        if s["ahrs"].due(k):
            attitude = self.ahrs.measure(t, eta)
            self.log.ahrs.append(t, attitude.rpy)
            messages.append(attitude)
        if self.stereo_camera is not None:
            if s["stereo"].due(k):
                messages.extend(self._sense_stereo(t, eta))
        elif self.depth_camera is not None and s["depth"].due(k):
            messages += self._record_depth(t, self.depth_camera.capture(t, Pose.from_eta(eta)))
        if self.stereo_camera is None and s["vo"].due(k):
            messages += self._record_odometry(self.visual_odometry.measure(t, eta, self._last_depth))
        if self.dvl is not None and s["dvl"].due(k):
            velocity = self.dvl.measure(t, eta, nu)
            self.log.dvl.append(t, np.full(3, np.nan) if velocity is None else velocity.velocity, velocity is not None)
            if velocity is not None:
                messages.append(velocity)
        if self.estimator is not None:
            for message in messages:
                # DVL samples too: the protocol's types (merrow.types) cannot name the EKF's DvlSample
                self.estimator.process(message)  # type: ignore[arg-type]
        return messages

    def _sense_stereo(self, t: float, eta: FloatArray) -> list[Message]:
        """One rendered pair through the vision front end: its depth frame and odometry sample."""
        frame, odometry = self.stereo_camera.capture(t, Pose.from_eta(eta))
        self._images = self.stereo_camera.last_pair
        return self._record_depth(t, frame) + self._record_odometry(odometry)

    def _record_depth(self, t: float, frame: DepthFrame | None) -> list[Message]:
        """Log a depth frame's view statistics and keep it for the odometry's view checks."""
        if frame is None:
            return []
        assert self.visual_odometry is not None  # setup() made it
        fraction, median = self.visual_odometry.view_statistics(frame)
        self.log.depth.append(t, fraction, median)
        self._last_depth = frame
        return [frame]

    def _record_odometry(self, odometry: VisualOdometrySample | None) -> list[Message]:
        """Log an odometry sample (the first keyframe gives none)."""
        if odometry is None:
            return []
        self.log.visual_odometry.append(odometry.t, odometry.t_previous, odometry.delta.eta, odometry.valid)
        return [odometry]

    def _control(
        self,
        t: float,
        eta: FloatArray,
        nu: FloatArray,
        current: FloatArray,
        reference: ReferenceSample | Trajectory | None,
    ) -> None:
        if self.estimator is None:
            self._estimate = VehicleState(t, eta, nu, current)
        else:
            self._estimate = self.estimator.estimate(t)
        if reference is None:
            ref = self._default_reference.sample(t)
        elif isinstance(reference, ReferenceSample):
            ref = reference
        else:
            ref = reference.sample(t)
        assert self.controller is not None  # step() controls only with a controller
        self._thrust = np.clip(
            np.asarray(self.controller.step(t, self._estimate, ref), dtype=float),
            self.model.thrust_min,
            self.model.thrust_max,
        )
        self._tau = self.model.thruster_matrix @ self._thrust
        self._control_tick = ControlTick(t, ref, self._thrust.copy(), self._tau.copy())
        if self.estimator is not None:
            self.estimator.control_input(t, self._tau.copy())

    def step(self, reference: ReferenceSample | Trajectory | None = None) -> StepResult:
        """Advance one integration step.

        Args:
            reference: Reference for the controller: a sample, or a trajectory sampled
                when the controller runs; None holds the initial pose.

        Returns:
            The step's record (the state at its start time).

        Raises:
            RuntimeError: if :meth:`setup` was not called.
        """
        if not self._ready:
            raise RuntimeError("Simulator.step: call setup() first")
        k = self._k
        t = k * self.dt
        eta, nu = self._x[:6].copy(), self._x[6:].copy()
        collision = None
        self._control_tick = None
        if self.settings.contact and self.scene is not None and self._contact_schedule.due(k):
            collision = self._check_contact(t, eta)
        messages = self._sense(t, eta, nu)
        period_start = k % self._period_steps == 0
        if period_start or self._block_i >= self._block_n:
            assert self.current is not None  # setup() made it
            current = self.current.velocity(t, eta[:3])
            if self.controller is not None and period_start:
                self._control(t, eta, nu, current, reference)
            elif self.estimator is not None and period_start:
                self._estimate = self.estimator.estimate(t)
            self._integrate_block(self._period_steps - k % self._period_steps, current)
        current = self._block_current
        if self.controller is None and self.estimator is None:
            self._estimate = VehicleState(t, eta, nu, current)
        self.log.states.append(
            t, eta, nu, self._estimate.eta, self._estimate.nu, self._thrust, current, self._in_contact
        )
        i = self._block_i
        self._x = self._block_x[i]
        self._xdot = self._block_xdot[i]
        if not self._ideal_plant:
            self._force = self._block_force[i]
        self._block_i = i + 1
        self._k = k + 1
        return StepResult(
            t,
            eta,
            nu,
            self._estimate,
            self._thrust.copy(),
            current,
            tuple(messages),
            collision,
            self._control_tick,
            self._images,
        )

    def run(
        self,
        duration: float,
        reference: Trajectory | None = None,
        progress: Callable[[float], None] | None = None,
        listener: Callable[[StepResult], None] | None = None,
    ) -> SimulationLog:
        """Run for ``duration`` simulated seconds from the current time.

        Args:
            duration: Simulated time to advance (s), >= 0.
            reference: Trajectory sampled at every controller update; None holds the
                initial pose.
            progress: Called with the simulated time about every 1 % of the run.
            listener: Called with every :class:`StepResult` (e.g. an MCAP recorder).

        Returns:
            The log (also kept in :attr:`log`); an exception or Ctrl-C leaves the steps
            done so far in :attr:`log`.
        """
        if duration < 0 or not math.isfinite(duration):
            raise ValueError(f"expected a finite duration >= 0 s, got {duration}")
        if not self._ready:
            self.setup()
        n_steps = int(round(duration / self.dt))
        self.log.states.reserve(self.log.states.size + n_steps)
        self.log.imu.reserve(self.log.imu.size + int(n_steps * self.dt * self.scenario.sensors.imu.rate) + 2)
        report_every = max(n_steps // 100, 1)
        for i in range(n_steps):
            result = self.step(reference)
            if listener is not None:
                listener(result)
            if progress is not None and (i + 1) % report_every == 0:
                progress(self.t)
        if progress is not None:
            progress(self.t)
        return self.log
