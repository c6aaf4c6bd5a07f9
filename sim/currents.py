"""Water-current models: NED velocity fields with explicit time and seeded randomness.

Every model answers ``velocity(t, position) -> (3,)``: the water velocity (m/s, NED)
at time ``t`` (s) and NED ``position`` (m). The hydrodynamics use it through the
relative velocity ``nu_r = nu - nu_c`` (see :mod:`merrow.control.vehicle_model`).
Build one from its settings (the scenario's ``current`` entry, one of
:data:`CurrentSettings`) with :func:`current_model`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Protocol, Union, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike
from scipy.signal import lfilter

from merrow import checks
from merrow.frames import FloatArray

MAX_CURRENT_SPEED = 5.0
"""Fastest water speed a current may have anywhere (m/s): above the strongest tidal races
(about 4-5 m/s); any ROV would be swept away long before, so a larger value is a typo."""


def _speed_ok(settings: object, name: str, speed: float) -> None:
    checks.require(
        speed <= MAX_CURRENT_SPEED,
        name,
        f"expected a water speed of at most {MAX_CURRENT_SPEED} m/s, got {speed:.3g} m/s",
    )


def _norm(v: tuple[float, ...]) -> float:
    return math.sqrt(sum(c * c for c in v))


@dataclass(frozen=True, kw_only=True)
class ConstantCurrentSettings:
    """Uniform, steady current.

    Attributes:
        type: ``"constant"``.
        velocity: Water velocity ``[north, east, down]`` (m/s).
    """

    type: Literal["constant"] = "constant"
    velocity: tuple[float, float, float]

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "type", ["constant"])
        checks.length(self, "velocity", 3)
        _speed_ok(self, "velocity", _norm(self.velocity))


@dataclass(frozen=True, kw_only=True)
class DepthProfileCurrentSettings:
    """Current varying with depth, linearly interpolated, held beyond the ends.

    Attributes:
        type: ``"depth_profile"``.
        depths: Strictly increasing depths (m), at least two.
        velocities: Water velocity ``[n, e, d]`` at each depth (m/s).
    """

    type: Literal["depth_profile"] = "depth_profile"
    depths: tuple[float, ...]
    velocities: tuple[tuple[float, float, float], ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "depths", tuple(self.depths))
        object.__setattr__(self, "velocities", tuple(tuple(v) for v in self.velocities))
        checks.finite(self)
        checks.one_of(self, "type", ["depth_profile"])
        checks.require(len(self.depths) >= 2, "depths", f"expected at least 2 depths, got {len(self.depths)}")
        checks.require(
            len(self.depths) == len(self.velocities),
            "velocities",
            f"expected as many velocities as depths, got {len(self.velocities)} and {len(self.depths)}",
        )
        checks.require(
            all(len(v) == 3 for v in self.velocities), "velocities", "expected 3 values [n, e, d] per velocity"
        )
        checks.require(
            all(b > a for a, b in zip(self.depths, self.depths[1:], strict=False)),
            "depths",
            f"expected strictly increasing depths, got {list(self.depths)}",
        )
        _speed_ok(self, "velocities", max(_norm(v) for v in self.velocities))


@dataclass(frozen=True, kw_only=True)
class TidalCurrentSettings:
    """A tidal current: speed varies sinusoidally, direction may rotate (tidal ellipse).

    Attributes:
        type: ``"tidal"``.
        max_speed: Speed along the major axis at peak flow (m/s).
        minor_axis_ratio: Minor/major axis of the tidal ellipse, in [0, 1]; 0 for a rectilinear tide.
        direction_deg: Heading of the major axis (flood direction), degrees.
        period: Tidal period (s); 44712 for the M2 constituent.
        phase_deg: Phase at t = 0, degrees (90 starts at peak flow).
    """

    type: Literal["tidal"] = "tidal"
    max_speed: float
    minor_axis_ratio: float = 0.0
    direction_deg: float = 0.0
    period: float = 44712.0
    phase_deg: float = 90.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "type", ["tidal"])
        checks.non_negative(self, "max_speed")
        checks.in_range(self, "minor_axis_ratio", 0.0, 1.0)
        _speed_ok(self, "max_speed", self.max_speed)
        checks.positive(self, "period")


@dataclass(frozen=True, kw_only=True)
class GustCurrentSettings:
    """A mean current with seeded random gusts (Ornstein-Uhlenbeck per axis).

    Attributes:
        type: ``"gusts"``.
        mean: Mean water velocity ``[n, e, d]`` (m/s).
        std: Stationary standard deviation of the gusts, per horizontal axis (m/s);
            the vertical component uses a quarter of it.
        time_constant: Correlation time of the gusts (s).
        seed: Seed of the random process.
    """

    type: Literal["gusts"] = "gusts"
    mean: tuple[float, float, float]
    std: float
    time_constant: float = 20.0
    seed: int = 0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "type", ["gusts"])
        checks.length(self, "mean", 3)
        checks.non_negative(self, "std", "seed")
        checks.positive(self, "time_constant")
        _speed_ok(self, "mean", _norm(self.mean) + 3.0 * self.std)  # the gusts stay under it 99.7 % of the time


CurrentSettings = Union[ConstantCurrentSettings, DepthProfileCurrentSettings, TidalCurrentSettings, GustCurrentSettings]
"""Any current; its ``type`` tells which."""


def still_water() -> ConstantCurrentSettings:
    """No current: the default of a scenario's ``current``."""
    return ConstantCurrentSettings(velocity=(0.0, 0.0, 0.0))


@runtime_checkable
class CurrentModel(Protocol):
    """A water-current field."""

    def velocity(self, t: float, position: ArrayLike) -> FloatArray:
        """Water velocity ``[n, e, d]`` (m/s) at time ``t`` (s) and NED ``position`` (m)."""
        ...


class ConstantCurrent:
    """A uniform, steady current.

    Args:
        velocity: Water velocity ``[n, e, d]`` (m/s).
    """

    def __init__(self, velocity: ArrayLike) -> None:
        self._velocity = np.asarray(velocity, dtype=float).reshape(3)

    def velocity(self, t: float, position: ArrayLike) -> FloatArray:
        """The constant velocity (m/s, NED), whatever ``t`` and ``position``."""
        return self._velocity.copy()


class DepthProfileCurrent:
    """A steady current that varies with depth, linearly interpolated and held beyond the ends.

    Args:
        depths: Strictly increasing depths (m).
        velocities: ``(len(depths), 3)`` water velocities ``[n, e, d]`` (m/s).
    """

    def __init__(self, depths: ArrayLike, velocities: ArrayLike) -> None:
        self._depths = np.asarray(depths, dtype=float)
        self._velocities = np.asarray(velocities, dtype=float)
        if self._depths.ndim != 1 or self._velocities.shape != (self._depths.size, 3):
            raise ValueError(
                f"expected n depths and (n, 3) velocities, got {self._depths.shape} and {self._velocities.shape}"
            )
        if self._depths.size < 2 or np.any(np.diff(self._depths) <= 0):
            raise ValueError(f"expected at least two strictly increasing depths, got {self._depths.tolist()}")

    def velocity(self, t: float, position: ArrayLike) -> FloatArray:
        """Velocity (m/s, NED) at the depth ``position[2]`` (m)."""
        z = float(np.asarray(position, dtype=float)[2])
        return np.array([np.interp(z, self._depths, self._velocities[:, i]) for i in range(3)])


class TidalCurrent:
    """A horizontal tidal current tracing an ellipse over one period.

    ``v(t) = U sin(w t + phi) e_major + r U cos(w t + phi) e_minor`` with
    ``w = 2 pi / period``: the speed varies sinusoidally along the major axis and the
    flow direction rotates slowly when ``minor_axis_ratio`` ``r`` > 0.

    Args:
        max_speed: Peak speed along the major axis ``U`` (m/s).
        minor_axis_ratio: ``r`` in [0, 1]; 0 is a rectilinear tide.
        direction: Heading of the major axis (rad, 0 = north, pi/2 = east).
        period: Tidal period (s).
        phase: Phase ``phi`` at t = 0 (rad); pi/2 starts at peak flood.
    """

    def __init__(
        self, max_speed: float, minor_axis_ratio: float, direction: float, period: float, phase: float
    ) -> None:
        if period <= 0:
            raise ValueError(f"expected a tidal period > 0 s, got {period}")
        self.max_speed = float(max_speed)
        self.minor_axis_ratio = float(minor_axis_ratio)
        self.period = float(period)
        self.phase = float(phase)
        self._omega = 2.0 * math.pi / self.period
        self._major = np.array([math.cos(direction), math.sin(direction), 0.0])
        self._minor = np.array([-math.sin(direction), math.cos(direction), 0.0])

    def velocity(self, t: float, position: ArrayLike) -> FloatArray:
        """Velocity (m/s, NED) at time ``t`` (s); uniform in space."""
        angle = self._omega * t + self.phase
        return self.max_speed * (math.sin(angle) * self._major + self.minor_axis_ratio * math.cos(angle) * self._minor)


class GustCurrent:
    """A mean current plus gusts: an Ornstein-Uhlenbeck process per axis.

    The process is advanced on a fixed time grid (``time_constant / 50``) with its
    exact discretisation and linearly interpolated between grid points, so its values
    depend only on the seed, never on when or how often it is queried. Times before
    0 read the value at 0.

    Args:
        mean: Mean water velocity ``[n, e, d]`` (m/s).
        std: Stationary standard deviation of the horizontal gusts (m/s); the vertical
            axis uses a quarter of it.
        time_constant: Correlation time ``tau`` (s).
        rng: The generator driving the process (consumed in fixed-size blocks).
    """

    _BLOCK = 1024

    def __init__(self, mean: ArrayLike, std: float, time_constant: float, rng: np.random.Generator) -> None:
        if time_constant <= 0:
            raise ValueError(f"expected a gust time_constant > 0 s, got {time_constant}")
        if std < 0:
            raise ValueError(f"expected a gust std >= 0 m/s, got {std}")
        self.mean = np.asarray(mean, dtype=float).reshape(3)
        self.sigma = float(std) * np.array([1.0, 1.0, 0.25])
        self.time_constant = float(time_constant)
        self.grid_step = self.time_constant / 50.0
        self._decay = math.exp(-self.grid_step / self.time_constant)
        self._innovation = math.sqrt(1.0 - self._decay**2)
        self._rng = rng
        self._values = np.empty((0, 3))
        self._last = self.sigma * rng.standard_normal(3)  # start in the stationary distribution

    def _extend(self, count: int) -> None:
        while self._values.shape[0] < count:
            noise = self._innovation * self.sigma * self._rng.standard_normal((self._BLOCK, 3))
            # state[i] = decay * state[i-1] + noise[i-1], starting from the last state.
            driven = np.vstack([self._last[None, :], noise[:-1]])
            block, _ = lfilter([1.0], [1.0, -self._decay], driven, axis=0, zi=np.zeros((1, 3)))
            self._last = self._decay * block[-1] + noise[-1]
            self._values = np.concatenate([self._values, block])

    def velocity(self, t: float, position: ArrayLike) -> FloatArray:
        """Velocity (m/s, NED) at time ``t`` (s); uniform in space."""
        s = max(float(t), 0.0) / self.grid_step
        k = int(s)
        self._extend(k + 2)
        frac = s - k
        return self.mean + (1.0 - frac) * self._values[k] + frac * self._values[k + 1]


def current_model(config: CurrentSettings, seed: int | None = None) -> CurrentModel:
    """Build the current model described by a scenario's ``current`` entry.

    Args:
        config: One of the current settings (:data:`CurrentSettings`).
        seed: Extra seed mixed with the config's own ``seed`` (gusts only), so one
            scenario can be run with several seeds; None uses the config's seed alone.

    Returns:
        The model.

    Raises:
        TypeError: for an unknown config type.
    """
    if isinstance(config, ConstantCurrentSettings):
        return ConstantCurrent(config.velocity)
    if isinstance(config, DepthProfileCurrentSettings):
        return DepthProfileCurrent(config.depths, config.velocities)
    if isinstance(config, TidalCurrentSettings):
        return TidalCurrent(
            config.max_speed,
            config.minor_axis_ratio,
            math.radians(config.direction_deg),
            config.period,
            math.radians(config.phase_deg),
        )
    if isinstance(config, GustCurrentSettings):
        entropy = [config.seed] if seed is None else [config.seed, seed]
        return GustCurrent(
            config.mean, config.std, config.time_constant, np.random.default_rng(np.random.SeedSequence(entropy))
        )
    raise TypeError(f"expected a constant, depth_profile, tidal or gusts current config, got {type(config).__name__}")
