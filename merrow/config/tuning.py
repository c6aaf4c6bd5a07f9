"""The tuning file (``kind: tuning``): which settings of a vehicle file to search, over which suites, for what.

The keys are documented here and in the commented shipped examples
``launch_configs/tuning/bluerov2_mpc.yaml`` and ``bluerov2_pd.yaml``; :mod:`merrow.tune`
runs the study. A parameter names keys of the vehicle file by their dotted path, as
``--set`` does (``mpc.thrust_weight``, one element of a vector by its index:
``mpc.position_weight.0``); the cases of both suites fly that vehicle with the trial's
values applied last, over whatever the case sets itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, get_args

from merrow import checks
from merrow.config.suite import CriterionName

__all__ = [
    "METRIC_NAMES",
    "Aggregate",
    "ConstraintConfig",
    "ObjectiveConfig",
    "ParameterConfig",
    "SearchConfig",
    "TuningConfig",
]

MetricName = Literal[CriterionName, "thrust_effort", "yaw_rms"]
METRIC_NAMES: tuple[str, ...] = get_args(MetricName)
"""What a case is scored on: every criterion of :mod:`merrow.check.criteria`,
``thrust_effort`` (the RMS of the commanded thruster forces over the flight, N) and
``yaw_rms`` (the RMS of the heading error to the reference, rad; ``tracking_rms`` is of
the position only)."""

Aggregate = Literal["mean", "max", "min", "quantile"]
"""How one metric of every case becomes one number of the suite."""


@dataclass(frozen=True, kw_only=True)
class ParameterConfig:
    """One searched value, set on one or several keys of the vehicle file.

    Attributes:
        key: The vehicle-file key (``mpc.thrust_weight``, ``mpc.position_weight.0``).
        keys: Several keys that take the same value (e.g. the x and y weights); give
            ``key`` or ``keys``.
        name: Name shown in the study and the report; default: the first key.
        low: Lowest value searched (inclusive).
        high: Highest value searched (inclusive).
        scale: ``linear`` or ``log`` (searched uniformly in the logarithm; low > 0).
        integer: Search whole numbers only (``mpc.horizon``).
    """

    key: str | None = None
    keys: tuple[str, ...] | None = None
    name: str | None = None
    low: float
    high: float
    scale: Literal["linear", "log"] = "linear"
    integer: bool = False

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.require(
            (self.key is None) != (self.keys is None), "key", "expected key (one vehicle-file key) or keys (a list)"
        )
        for key in self.all_keys:
            parts = key.split(".")
            checks.require(
                bool(key.strip()) and all(part.strip() for part in parts) and "=" not in key,
                "key",
                f"expected a dotted vehicle-file key such as mpc.thrust_weight, got {key!r}",
            )
        checks.require(len(set(self.all_keys)) == len(self.all_keys), "keys", "expected each key once")
        checks.require(self.low < self.high, "low", f"expected low < high, got {self.low} and {self.high}")
        checks.require(self.scale != "log" or self.low > 0, "low", f"expected low > 0 with scale: log, got {self.low}")
        if self.integer:
            checks.require(
                float(self.low).is_integer() and float(self.high).is_integer(),
                "low",
                f"expected whole numbers with integer: true, got {self.low} and {self.high}",
            )

    @property
    def all_keys(self) -> tuple[str, ...]:
        """Every vehicle-file key this value is set on."""
        return (self.key,) if self.key is not None else tuple(self.keys or ())

    @property
    def label(self) -> str:
        """The name shown in the study (``name``, else the first key)."""
        return self.name or self.all_keys[0]


@dataclass(frozen=True, kw_only=True)
class ObjectiveConfig:
    """One number a trial is judged on: a metric of every training case, aggregated.

    Attributes:
        metric: The case metric (:data:`METRIC_NAMES`).
        aggregate: ``mean``, ``max`` (the worst case of a metric to minimise), ``min``
            or ``quantile`` over the cases.
        quantile: The quantile (0..1) with ``aggregate: quantile``.
        direction: ``minimize`` or ``maximize``.
    """

    metric: MetricName
    aggregate: Aggregate = "mean"
    quantile: float = 0.9
    direction: Literal["minimize", "maximize"] = "minimize"

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.in_range(self, "quantile", 0.0, 1.0)

    @property
    def label(self) -> str:
        """``mean tracking_rms``, ``q0.9 tracking_max_error``."""
        how = f"q{self.quantile:g}" if self.aggregate == "quantile" else self.aggregate
        return f"{how} {self.metric}"


@dataclass(frozen=True, kw_only=True)
class ConstraintConfig:
    """A limit every accepted trial meets; a trial that misses a limit that cannot be met any more is pruned.

    Attributes:
        metric: A case metric (:data:`METRIC_NAMES`) or ``failing_cases`` (the number of
            cases whose verdict is not what their suite expects; ``aggregate`` is ignored).
        aggregate: As for an objective; None: the worst case, i.e. ``max`` with a ``max``
            limit and ``min`` with a ``min`` limit. Such limits are known missed at the
            first case that misses them, so the trial stops there.
        quantile: The quantile (0..1) with ``aggregate: quantile``.
        max: The aggregate must not exceed this.
        min: The aggregate must not fall below this (give ``max`` or ``min``).
    """

    metric: Literal[MetricName, "failing_cases"]
    aggregate: Aggregate | None = None
    quantile: float = 0.9
    max: float | None = None
    min: float | None = None

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.in_range(self, "quantile", 0.0, 1.0)
        checks.require((self.max is None) != (self.min is None), "max", "expected max or min (one limit)")

    @property
    def how(self) -> str:
        """The aggregate used: the one given, else the worst case for the limit."""
        if self.aggregate is not None:
            return self.aggregate
        return "max" if self.max is not None else "min"

    @property
    def label(self) -> str:
        """``max collisions <= 0``, ``failing_cases <= 0``."""
        limit = f"<= {self.max:g}" if self.max is not None else f">= {self.min:g}"
        if self.metric == "failing_cases":
            return f"failing_cases {limit}"
        how = f"q{self.quantile:g}" if self.how == "quantile" else self.how
        return f"{how} {self.metric} {limit}"


@dataclass(frozen=True, kw_only=True)
class SearchConfig:
    """How Optuna searches.

    Attributes:
        trials: Trials of the study in all (a resumed study runs up to this many).
        seed: Seed of the sampler: the same file and seed give the same study.
        batch: Trials asked for at once and run in parallel; the study depends on it,
            not on the number of workers (a batch is told back in trial order).
        sampler: ``auto`` (TPE for one objective, NSGA-II for several), ``tpe``
            (multi-objective TPE for several), ``nsga2`` or ``random``.
        startup_trials: Random trials before TPE models the results (TPE's
            ``n_startup_trials``); NSGA-II's population size for ``nsga2``.
        baseline: Run the vehicle file's own values as the first trial (when they lie
            inside every range), so the study starts from what flies today.
    """

    trials: int = 40
    seed: int = 0
    batch: int = 2
    sampler: Literal["auto", "tpe", "nsga2", "random"] = "auto"
    startup_trials: int = 10
    baseline: bool = True

    def __post_init__(self) -> None:
        checks.in_range(self, "trials", 1, 100000)
        checks.non_negative(self, "seed")
        checks.in_range(self, "batch", 1, 1024)
        checks.in_range(self, "startup_trials", 2, 100000)


@dataclass(frozen=True, kw_only=True)
class TuningConfig:
    """A tuning file.

    Attributes:
        kind: Always ``"tuning"``.
        name: Name of the study (also its name in the study's database).
        description: What is tuned, and why these suites.
        vehicle: The vehicle file whose settings are tuned (relative to the tuning file,
            or a shipped one such as ``vehicles/bluerov2_heavy.yaml``); every case of both
            suites must fly a vehicle of its name.
        parameters: The values searched.
        training: The suite file the trials are scored on.
        heldout: The suite file the chosen trial and the vehicle file's own values are
            compared on afterwards (other currents, seeds, vehicles: never searched on).
        objectives: What is optimised, one or several (a Pareto front).
        constraints: Limits every accepted trial meets.
        search: How Optuna searches.
    """

    kind: Literal["tuning"] = "tuning"
    name: str
    description: str = ""
    vehicle: str
    parameters: tuple[ParameterConfig, ...]
    training: str
    heldout: str
    objectives: tuple[ObjectiveConfig, ...]
    constraints: tuple[ConstraintConfig, ...] = ()
    search: SearchConfig = field(default_factory=SearchConfig)

    def __post_init__(self) -> None:
        checks.one_of(self, "kind", ["tuning"])
        checks.require(bool(self.name.strip()), "name", "expected a non-empty name")
        checks.require(len(self.parameters) > 0, "parameters", "expected at least one parameter")
        checks.require(len(self.objectives) > 0, "objectives", "expected at least one objective")
        labels = [parameter.label for parameter in self.parameters]
        for index, label in enumerate(labels):
            checks.require(
                label not in labels[:index], f"parameters[{index}].name", f"expected unique names, {label!r} is twice"
            )
        seen: dict[str, int] = {}
        for index, parameter in enumerate(self.parameters):
            for key in parameter.all_keys:
                checks.require(
                    key not in seen,
                    f"parameters[{index}].key",
                    f"{key} is searched by parameters[{seen.get(key)}] already",
                )
                seen[key] = index
        objectives = [objective.label for objective in self.objectives]
        checks.require(len(set(objectives)) == len(objectives), "objectives", "expected each objective once")
        constraints = [constraint.label for constraint in self.constraints]
        checks.require(len(set(constraints)) == len(constraints), "constraints", "expected each constraint once")
