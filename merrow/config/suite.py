"""The suite file (``kind: suite``): cases to fly offline and the criteria that judge them.

The keys are documented in :mod:`merrow.check.suite` (with the commented example
``launch_configs/suites/regression.yaml``); this module is their schema. Poses in a
suite file are ``[x, y, z, yaw_deg]``: NED metres and the heading in degrees, the unit
people write; the expanded cases hold radians.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, Union, get_args

from merrow import checks
from merrow.config.scenario import CurrentConfig

__all__ = [
    "CRITERION_NAMES",
    "VEHICLE_VARIANTS",
    "CaseConfig",
    "CaseDefaults",
    "CriterionName",
    "ExpectFail",
    "MapFile",
    "MatrixConfig",
    "SampleBox",
    "SampleConfig",
    "SuiteConfig",
]

CriterionName = Literal[
    "collisions",
    "min_clearance",
    "tracking_max_error",
    "tracking_rms",
    "time_to_reach",
    "saturation_fraction",
    "mpc_failures",
    "mpc_overruns",
    "ekf_position_error_max",
    "ekf_nees_mean",
]
CRITERION_NAMES: tuple[str, ...] = get_args(CriterionName)
"""Every criterion, in the fixed order a case's reason is picked in (safety, then the task, then the stack's health)."""

VEHICLE_VARIANTS: dict[str, str] = {
    "nominal": "none",
    "perturbed": "perturbed",
}
"""Vehicle variant of a case -> the scenario's ``truth.mismatch`` (:mod:`merrow.sim.truth`):
``nominal`` flies the vehicle file exactly, ``perturbed`` a vehicle drawn per seed from
the scenario's ``truth:`` spreads."""

Pose4 = tuple[float, float, float, float]
MapKind = Literal["surface", "start_view"]


@dataclass(frozen=True, kw_only=True)
class MapFile:
    """A saved OctoMap as the planner's map.

    Attributes:
        file: Path of the ``.bt`` file (relative to the suite file's folder).
    """

    file: str


MapChoice = Union[MapKind, MapFile]


@dataclass(frozen=True, kw_only=True)
class ExpectFail:
    """A case that must fail.

    Attributes:
        fail: The reason it must fail with (a criterion name such as ``tracking_rms``, or
            a typed reason such as ``planning:goal_in_collision``); null accepts any.
    """

    fail: str | None = None


def _check_expect(expect: Literal["pass"] | ExpectFail) -> None:
    # checked here, not in ExpectFail: a bad reason is then one problem, not one per member of the union
    reason = expect.fail if isinstance(expect, ExpectFail) else None
    if reason is not None:
        prefix, sep, _ = reason.partition(":")
        checks.require(
            reason in CRITERION_NAMES or (bool(sep) and prefix in ("planning", "trajectory", "config", "simulation")),
            "expect",
            f"fail: expected a criterion ({', '.join(CRITERION_NAMES)}) or planning:/trajectory:/config:/simulation:"
            "<reason>, "
            f"got {reason!r}",
        )


def _check_criteria(criteria: Mapping[Any, float | None]) -> None:
    for name, value in criteria.items():
        checks.require(value is None or value >= 0, "criteria", f"{name}: expected a number >= 0 or null, got {value}")


def _check_yaw_range(owner: object, name: str) -> None:
    low, high = getattr(owner, name)
    checks.require(low <= high, name, f"expected [low, high] with low <= high, got {[low, high]}")


@dataclass(frozen=True, kw_only=True)
class CaseDefaults:
    """What every case of the suite uses unless it says otherwise.

    Attributes:
        controller: ``pd`` or ``mpc``.
        estimator: ``truth`` or ``ekf``.
        vehicle: ``nominal`` or ``perturbed`` (:data:`VEHICLE_VARIANTS`).
        map: ``surface``, ``start_view`` or ``{file: MAP.bt}``.
        seeds: The seeds each case runs with (one case per seed).
        settle_time: Time (s) flown after the reference ends, holding its last pose.
        criteria: Thresholds by criterion name, over the built-in defaults
            (:data:`merrow.check.criteria.DEFAULT_THRESHOLDS`); null switches one off.
    """

    controller: Literal["pd", "mpc"] = "mpc"
    estimator: Literal["truth", "ekf"] = "ekf"
    vehicle: str = "nominal"
    map: MapChoice = "surface"
    seeds: tuple[int, ...] = (0,)
    settle_time: float = 10.0
    criteria: dict[CriterionName, float | None] = field(default_factory=dict)

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.one_of(self, "vehicle", list(VEHICLE_VARIANTS))
        checks.require(len(self.seeds) > 0, "seeds", "expected at least one seed")
        checks.non_negative(self, "seeds", "settle_time")
        _check_criteria(self.criteria)


@dataclass(frozen=True, kw_only=True)
class SampleBox:
    """A box random poses are drawn from (uniformly).

    Attributes:
        min: Lowest corner ``[x, y, z]`` (NED, m).
        max: Highest corner ``[x, y, z]`` (NED, m).
        yaw_deg: Range ``[low, high]`` of the heading (deg).
    """

    min: tuple[float, float, float]
    max: tuple[float, float, float]
    yaw_deg: tuple[float, float] = (-180.0, 180.0)

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.require(
            all(lo <= hi for lo, hi in zip(self.min, self.max, strict=True)),
            "min",
            f"expected min <= max per axis, got {list(self.min)} and {list(self.max)}",
        )
        _check_yaw_range(self, "yaw_deg")


@dataclass(frozen=True, kw_only=True)
class SampleConfig:
    """Random cases, drawn deterministically.

    Attributes:
        count: Number of cases drawn.
        seed: Seed of the draw (the cases are the same for the same seed).
        goal: Box of the random goal (one goal per case); None keeps the case's goals.
        start: Box of the random start; None keeps the case's start.
    """

    count: int
    seed: int = 0
    goal: SampleBox | None = None
    start: SampleBox | None = None

    def __post_init__(self) -> None:
        checks.in_range(self, "count", 1, 10000)
        checks.non_negative(self, "seed")
        checks.require(
            self.goal is not None or self.start is not None, "goal", "expected a goal box, a start box or both"
        )


@dataclass(frozen=True, kw_only=True)
class MatrixConfig:
    """Values a case is expanded over: one case per combination (a grid product).

    Every key is optional; a case with ``goal: [A, B]`` and ``current: [C, D, E]`` becomes
    six cases.

    Attributes:
        scenario: Scenario files.
        goal: Single goals ``[x, y, z, yaw_deg]`` (each case flies to one of them).
        start: Start poses ``[x, y, z, yaw_deg]``.
        current: Current models, as in scenario files.
        seed: Seeds (instead of the case's ``seeds``).
        vehicle: Vehicle variants.
        controller: Controllers.
        estimator: Estimators.
        map: Maps.
    """

    scenario: tuple[str, ...] | None = None
    goal: tuple[Pose4, ...] | None = None
    start: tuple[Pose4, ...] | None = None
    current: tuple[CurrentConfig, ...] | None = None
    seed: tuple[int, ...] | None = None
    vehicle: tuple[str, ...] | None = None
    controller: tuple[Literal["pd", "mpc"], ...] | None = None
    estimator: tuple[Literal["truth", "ekf"], ...] | None = None
    map: tuple[MapChoice, ...] | None = None

    def __post_init__(self) -> None:
        checks.finite(self)
        for name in ("scenario", "goal", "start", "current", "seed", "vehicle", "controller", "estimator", "map"):
            values = getattr(self, name)
            checks.require(values is None or len(values) > 0, name, "expected a list of at least one value")
        checks.non_negative(self, "seed")
        for variant in self.vehicle or ():
            checks.require(
                variant in VEHICLE_VARIANTS, "vehicle", f"expected one of {list(VEHICLE_VARIANTS)}, got {variant!r}"
            )

    def keys(self) -> list[str]:
        """The keys given, in the order of the fields (the order of the expansion)."""
        names = ("scenario", "goal", "start", "current", "vehicle", "controller", "estimator", "map", "seed")
        return [name for name in names if getattr(self, name) is not None]


@dataclass(frozen=True, kw_only=True)
class CaseConfig:
    """One entry of ``cases:`` (before expansion).

    Attributes:
        name: Name of the case; the expanded cases add their values to it.
        scenario: Scenario file (relative to the suite file, or a shipped one such as
            ``scenarios/monopile.yaml``); may come from ``matrix.scenario`` instead.
        map: The planner's map; None: the suite's default.
        start: Start pose ``[x, y, z, yaw_deg]``; None: the scenario's initial pose
            (or the trajectory's first row).
        goals: Goal poses ``[x, y, z, yaw_deg]`` planned to one after the other.
        waypoints: Poses ``[x, y, z, yaw_deg]`` flown through by ruckig (no planning).
        trajectory: A CSV file (``t,x,y,z,yaw`` or ``t,x,y,z,yaw_deg``) or a run's
            ``states.npz``, flown as a time-indexed reference.
        current: A current model as in scenario files, replacing the scenario's.
        vehicle: ``nominal`` or ``perturbed``; None: the suite's default.
        controller: ``pd`` or ``mpc``; None: the suite's default.
        estimator: ``truth`` or ``ekf``; None: the suite's default.
        seeds: Seeds (one case each); None: the suite's default.
        settle_time: Time (s) flown after the reference ends; None: the suite's default.
        criteria: Thresholds over the suite's; null switches one off.
        set: Further ``a.b=value`` overrides of the scenario, applied last.
        expect: ``pass`` or ``{fail: REASON}``.
        matrix: Values to expand the case over (grid product).
        sample: Random goals / starts to expand the case over.
    """

    name: str
    scenario: str | None = None
    map: MapChoice | None = None
    start: Pose4 | None = None
    goals: tuple[Pose4, ...] | None = None
    waypoints: tuple[Pose4, ...] | None = None
    trajectory: str | None = None
    current: CurrentConfig | None = None
    vehicle: str | None = None
    controller: Literal["pd", "mpc"] | None = None
    estimator: Literal["truth", "ekf"] | None = None
    seeds: tuple[int, ...] | None = None
    settle_time: float | None = None
    criteria: dict[CriterionName, float | None] = field(default_factory=dict)
    set: tuple[str, ...] = ()
    expect: Literal["pass"] | ExpectFail = "pass"
    matrix: MatrixConfig | None = None
    sample: SampleConfig | None = None

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.require(bool(self.name.strip()), "name", "expected a non-empty name")
        matrix = self.matrix or MatrixConfig()
        checks.require(
            self.scenario is not None or matrix.scenario is not None,
            "scenario",
            "required key is missing (or give matrix.scenario)",
        )
        sampled_goal = self.sample is not None and self.sample.goal is not None
        given = [
            name
            for name, present in (
                ("goals", self.goals is not None or matrix.goal is not None or sampled_goal),
                ("waypoints", self.waypoints is not None),
                ("trajectory", self.trajectory is not None),
            )
            if present
        ]
        checks.require(
            len(given) == 1,
            "goals",
            "expected exactly one of goals (or matrix.goal / sample.goal), waypoints, trajectory, got "
            + (", ".join(given) or "none"),
        )
        checks.require(
            sum(x is not None for x in (self.goals, matrix.goal)) + sampled_goal <= 1,
            "goals",
            "expected goals from one of goals, matrix.goal, sample.goal",
        )
        checks.require(
            not (self.seeds is not None and matrix.seed is not None), "seeds", "expected seeds or matrix.seed, not both"
        )
        checks.require(
            not (self.start is not None and (matrix.start is not None or (self.sample and self.sample.start))),
            "start",
            "expected the start from one of start, matrix.start, sample.start",
        )
        checks.require(
            self.current is None or matrix.current is None, "current", "expected current or matrix.current, not both"
        )
        for name in ("goals", "waypoints"):
            value = getattr(self, name)
            checks.require(value is None or len(value) > 0, name, "expected a list of at least one pose")
        checks.require(
            self.vehicle is None or self.vehicle in VEHICLE_VARIANTS,
            "vehicle",
            f"expected one of {list(VEHICLE_VARIANTS)}, got {self.vehicle!r}",
        )
        checks.require(self.seeds is None or len(self.seeds) > 0, "seeds", "expected at least one seed")
        checks.non_negative(self, "seeds", "settle_time")
        _check_criteria(self.criteria)
        _check_expect(self.expect)


@dataclass(frozen=True, kw_only=True)
class SuiteConfig:
    """A suite file.

    Attributes:
        kind: Always ``"suite"``.
        name: Short name of the suite.
        description: What the suite is for.
        defaults: What every case uses unless it says otherwise.
        cases: The cases, before expansion.
    """

    kind: Literal["suite"] = "suite"
    name: str
    description: str = ""
    defaults: CaseDefaults = field(default_factory=CaseDefaults)
    cases: tuple[CaseConfig, ...]

    def __post_init__(self) -> None:
        checks.one_of(self, "kind", ["suite"])
        checks.require(len(self.cases) > 0, "cases", "expected at least one case")
        seen: set[str] = set()
        for index, case in enumerate(self.cases):
            checks.require(
                case.name not in seen,
                f"cases[{index}].name",
                f"expected unique case names, {case.name!r} appears twice",
            )
            seen.add(case.name)
