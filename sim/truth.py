"""The simulated vehicle as it really is: seeded departures from the nominal vehicle file.

The stack (MPC, EKF, planner) knows the vehicle only through its vehicle file. With
``mismatch: perturbed`` the simulator flies a different vehicle, drawn once per run:

* rigid-body mass and inertia (one factor; the net buoyancy is set apart, as a
  ballasted payload would leave it), added mass and linear and quadratic damping
  (one factor per axis), the centre of buoyancy (an offset in metres per axis) and the
  net buoyancy (an offset of the displaced volume, as a fraction of the weight);
* the thrusters: their first-order lag (the vehicle file's ``thruster_lag`` unless the
  truth sets one, with a spread), a deadband and separate forward and reverse gains per
  thruster (the MPC's model assumes the commanded force, instantly, both ways; the
  EKF's model update assumes the vehicle file's lag);
* optionally a tether: a drag force towards a point on the surface.

Relative spreads are drawn as factors ``1 + s * e`` with ``e`` uniform in [-1, 1] or
standard normal (clipped to [-2.5, 2.5]), per :attr:`TruthSettings.distribution`.
``mismatch: none`` makes the simulator fly exactly the vehicle file, its thruster lag
included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Literal, cast

import numpy as np

from merrow import checks
from merrow.control.vehicle_model import VehicleParameters
from merrow.frames import FloatArray

_CLIP = 2.5
_Three = tuple[float, float, float]
_Six = tuple[float, float, float, float, float, float]


@dataclass(frozen=True, kw_only=True)
class TetherSettings:
    """A tether to the surface, as one lumped drag force on the vehicle.

    The force acts at the body origin, towards ``anchor``, with magnitude
    ``tension + drag_per_metre * length * |v_perp|^2`` where ``length`` is the distance
    to the anchor and ``v_perp`` the water velocity relative to the vehicle across the
    tether line.

    Attributes:
        anchor: Where the tether leaves the surface (NED, m); z is usually 0.
        tension: Constant pull towards the anchor (N), e.g. the tether's weight in water
            taken up by the tender.
        drag_per_metre: ``0.5 * rho * Cd * diameter`` of the cable (N s^2/m^3): 0.5 *
            1025 * 1.2 * 0.0076 = 4.7 for a 7.6 mm cable; about half of the cable's drag
            reaches the vehicle, so 2.5 is typical.
    """

    anchor: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tension: float = 2.0
    drag_per_metre: float = 2.5

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.length(self, "anchor", 3)
        checks.non_negative(self, "tension", "drag_per_metre")


@dataclass(frozen=True, kw_only=True)
class TruthSettings:
    """How the simulated vehicle differs from the nominal vehicle file (a scenario's ``truth:``).

    Attributes:
        mismatch: ``none`` (the simulator flies the vehicle file exactly) or ``perturbed``
            (the parameters below are drawn once per run).
        seed: Seed of the draw; None draws from the simulator's seed (its own stream), so
            every run seed flies another vehicle.
        distribution: ``uniform`` (spread = half-width) or ``normal`` (spread = std,
            clipped at 2.5 std) for every relative spread.
        mass: Relative spread of the rigid-body mass and inertia (one factor).
        added_mass: Relative spread of each added-mass term.
        linear_damping: Relative spread of each linear damping term.
        quadratic_damping: Relative spread of each quadratic damping term.
        center_of_buoyancy: Spread of each component of the centre of buoyancy (m, FRD).
        buoyancy_offset: Spread of the net buoyancy as a fraction of the weight
            (positive: the vehicle is more buoyant than its file says).
        thruster_lag: Time constant of every thruster's first-order response (s);
            0 for instant thrust; None: the vehicle file's ``thruster_lag``.
        thruster_lag_spread: Relative spread of the time constant (one factor).
        thruster_deadband: Commanded force (N) below which a thruster gives nothing.
        thrust_gain: Relative spread of each thruster's forward and of its reverse gain,
            drawn apart (asymmetric thrust); the limits scale with the gains.
        tether: The tether, or None for none.
    """

    mismatch: Literal["none", "perturbed"] = "none"
    seed: int | None = None
    distribution: Literal["uniform", "normal"] = "uniform"
    mass: float = 0.03
    added_mass: float = 0.3
    linear_damping: float = 0.3
    quadratic_damping: float = 0.3
    center_of_buoyancy: float = 0.005
    buoyancy_offset: float = 0.01
    thruster_lag: float | None = None
    thruster_lag_spread: float = 0.3
    thruster_deadband: float = 0.3
    thrust_gain: float = 0.1
    tether: TetherSettings | None = None

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "mismatch", ["none", "perturbed"])
        checks.one_of(self, "distribution", ["uniform", "normal"])
        checks.non_negative(self, "seed", "center_of_buoyancy", "buoyancy_offset", "thruster_lag")
        checks.non_negative(self, "thruster_deadband")
        for name in ("mass", "added_mass", "linear_damping", "quadratic_damping", "thruster_lag_spread", "thrust_gain"):
            checks.in_range(self, name, 0.0, 0.9)


def nothing_perturbed() -> TruthSettings:
    """A perturbed truth with every spread, the lag, the deadband and the gains off.

    The plant as the perturbed vehicle steps it: the vehicle file's hydrodynamics with
    instant thrusters; the base for one departure at a time, e.g.
    ``replace(nothing_perturbed(), thruster_lag=0.08)``.
    """
    return TruthSettings(
        mismatch="perturbed",
        mass=0.0,
        added_mass=0.0,
        linear_damping=0.0,
        quadratic_damping=0.0,
        center_of_buoyancy=0.0,
        buoyancy_offset=0.0,
        thruster_lag=0.0,
        thruster_lag_spread=0.0,
        thruster_deadband=0.0,
        thrust_gain=0.0,
    )


def no_mismatch() -> TruthSettings:
    """The truth of a world that says nothing: the vehicle file, exactly."""
    return TruthSettings()


@dataclass(frozen=True)
class Truth:
    """The vehicle the simulator flies in one run.

    Attributes:
        vehicle: Its hydrodynamic parameters (thruster geometry as the nominal file's).
        thruster_lag: First-order time constant of the thrusters (s), 0 for none.
        deadband: Commanded force below which a thruster gives nothing (N).
        forward_gain: Force produced per commanded newton forward, per thruster.
        reverse_gain: The same in reverse.
        tether: The tether, or None.
        perturbed: False when this is the nominal vehicle unchanged.
        factors: The drawn values, JSON-ready, for the run's outputs.
    """

    vehicle: VehicleParameters
    thruster_lag: float = 0.0
    deadband: float = 0.0
    forward_gain: FloatArray = field(default_factory=lambda: np.ones(0))
    reverse_gain: FloatArray = field(default_factory=lambda: np.ones(0))
    tether: TetherSettings | None = None
    perturbed: bool = False
    factors: dict[str, Any] = field(default_factory=dict)

    @property
    def ideal_thrusters(self) -> bool:
        """True when the thrusters give exactly the commanded force, at once."""
        return self.thruster_lag == 0.0 and (
            not self.perturbed
            or (
                self.deadband == 0.0
                and bool(np.all(self.forward_gain == 1.0))
                and bool(np.all(self.reverse_gain == 1.0))
            )
        )

    def produced(self, command: FloatArray) -> FloatArray:
        """Steady force of each thruster for the commanded forces (deadband, gains; no lag)."""
        command = np.asarray(command, dtype=float)
        if self.ideal_thrusters:
            return command
        force = np.where(command >= 0.0, command * self.forward_gain, command * self.reverse_gain)
        return np.where(np.abs(command) <= self.deadband, 0.0, force)

    def thruster_forces(
        self, command: FloatArray, start: FloatArray, n: int, dt: float
    ) -> tuple[FloatArray, FloatArray]:
        """The thrusters' forces over ``n`` steps of ``dt`` (s) under a held command, from the forces ``start``.

        Returns:
            ``(mean, end)``, both ``(n, thrusters)``: the force averaged over each step (the
            first-order lag integrated exactly) and the force at the end of each step.
        """
        target = self.produced(command)
        if self.thruster_lag <= 0.0:
            rows = np.tile(target, (n, 1))
            return rows, rows.copy()
        decay = math.exp(-dt / self.thruster_lag)
        at_start = decay ** np.arange(n)
        mean = self.thruster_lag / dt * (1.0 - decay)  # mean of the decay over one step
        gap = np.asarray(start, dtype=float) - target
        return target + np.outer(at_start * mean, gap), target + np.outer(at_start * decay, gap)

    def summary(self) -> dict[str, Any]:
        """JSON-ready description of this truth (for metrics and truth files)."""
        return {"mismatch": "perturbed" if self.perturbed else "none", **self.factors}


def _draws(rng: np.random.Generator, distribution: str, n: int) -> FloatArray:
    if distribution == "normal":
        return np.clip(rng.standard_normal(n), -_CLIP, _CLIP)
    return rng.uniform(-1.0, 1.0, n)


def draw_truth(settings: TruthSettings, vehicle: VehicleParameters, water_density: float, seed: int) -> Truth:
    """The vehicle of one run.

    Args:
        settings: The scenario's ``truth:``.
        vehicle: The nominal vehicle (the file the stack uses).
        water_density: Density of the water (kg/m^3), for the buoyancy offset.
        seed: Seed used when ``settings.seed`` is None (>= 0).

    Returns:
        The nominal vehicle itself for ``mismatch: none``; else a drawn one.
    """
    n = len(vehicle.thrusters)
    if settings.mismatch == "none":
        return Truth(vehicle, vehicle.thruster_lag, forward_gain=np.ones(n), reverse_gain=np.ones(n))
    rng = np.random.default_rng(settings.seed if settings.seed is not None else seed)
    s = settings

    def factors(spread: float, count: int) -> FloatArray:
        # one draw per value even when the spread is 0, so the other draws do not move
        return 1.0 + spread * _draws(rng, s.distribution, count)

    mass_factor = float(factors(s.mass, 1)[0])
    added = factors(s.added_mass, 6)
    linear = factors(s.linear_damping, 6)
    quadratic = factors(s.quadratic_damping, 6)
    cob_offset = s.center_of_buoyancy * _draws(rng, s.distribution, 3)
    buoyancy = s.buoyancy_offset * float(_draws(rng, s.distribution, 1)[0])
    nominal_lag = vehicle.thruster_lag if s.thruster_lag is None else s.thruster_lag
    lag = nominal_lag * float(factors(s.thruster_lag_spread, 1)[0])
    forward = factors(s.thrust_gain, n)
    reverse = factors(s.thrust_gain, n)
    mass = vehicle.mass * mass_factor
    # the extra mass displaces as much water as it weighs; the net buoyancy moves only by the offset
    volume = vehicle.displaced_volume + (mass - vehicle.mass + buoyancy * vehicle.mass) / water_density
    thrusters = tuple(
        replace(t, max_forward=t.max_forward * float(f), max_reverse=t.max_reverse * float(r))
        for t, f, r in zip(vehicle.thrusters, forward, reverse, strict=True)
    )
    drawn = replace(
        vehicle,
        mass=mass,
        inertia=cast(_Three, tuple(float(v) * mass_factor for v in vehicle.inertia)),
        displaced_volume=volume,
        added_mass=cast(_Six, tuple(float(v) for v in np.asarray(vehicle.added_mass) * added)),
        linear_damping=cast(_Six, tuple(float(v) for v in np.asarray(vehicle.linear_damping) * linear)),
        quadratic_damping=cast(_Six, tuple(float(v) for v in np.asarray(vehicle.quadratic_damping) * quadratic)),
        center_of_buoyancy=cast(_Three, tuple(float(v) for v in np.asarray(vehicle.center_of_buoyancy) + cob_offset)),
        thrusters=thrusters,
    )
    summary: dict[str, Any] = {
        "seed": settings.seed if settings.seed is not None else int(seed),
        "distribution": s.distribution,
        "mass_factor": mass_factor,
        "mass_kg": mass,
        "added_mass_factors": added.tolist(),
        "linear_damping_factors": linear.tolist(),
        "quadratic_damping_factors": quadratic.tolist(),
        "center_of_buoyancy_m": list(drawn.center_of_buoyancy),
        "net_buoyancy_offset_fraction": buoyancy,
        "net_buoyancy_n": (water_density * volume - mass) * 9.81,
        "thruster_lag_s": lag,
        "thruster_deadband_n": s.thruster_deadband,
        "thrust_forward_gains": forward.tolist(),
        "thrust_reverse_gains": reverse.tolist(),
        "tether": None if s.tether is None else {"anchor": list(s.tether.anchor), "tension_n": s.tether.tension},
    }
    return Truth(drawn, lag, s.thruster_deadband, forward, reverse, s.tether, True, summary)


def tether_force(tether: TetherSettings, position: FloatArray, water_velocity_relative: FloatArray) -> FloatArray:
    """NED force (N) of the tether on a vehicle at ``position`` with the water moving past it.

    Args:
        tether: The tether.
        position: Vehicle position (NED, m).
        water_velocity_relative: Water velocity minus vehicle velocity (NED, m/s).
    """
    line = np.asarray(tether.anchor, dtype=float) - np.asarray(position, dtype=float)
    length = float(np.linalg.norm(line))
    if length < 1e-6:
        return np.zeros(3)
    unit = line / length
    across = water_velocity_relative - unit * float(unit @ water_velocity_relative)
    speed = float(np.linalg.norm(across))
    drag = tether.drag_per_metre * length * speed * across  # the cable is dragged with the water
    return tether.tension * unit + drag
