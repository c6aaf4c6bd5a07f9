"""The records of a case check: what to run, what was measured, how it was judged.

A :class:`CaseSpec` is one fully expanded case of a suite (no lists left to expand): a
plain, picklable value, so a run is a pure function of it and can go to any worker
process or Dask worker. Running it gives a :class:`CaseResult`: one
:class:`Criterion` per judged quantity, the verdict, and the path of its time series
(:data:`SERIES_KEYS`, an ``.npz`` file beside the result). All of them round-trip
through JSON (:meth:`CaseResult.to_json`, :meth:`CaseResult.from_json`), which is how
results are stored for resuming and read by the reports.

Frames and units follow :mod:`merrow.frames`: NED world positions (m), yaw (rad).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

Verdict = Literal["passed", "failed"]
"""``passed``: every criterion met; ``failed``: a criterion missed or the case could not run."""

FlyKind = Literal["goals", "waypoints", "trajectory"]
"""What a case flies: goal poses planned to one after another (OMPL RRT* then ruckig), a
waypoint list (ruckig through them, no planning), or a recorded trajectory file."""

SERIES_KEYS: dict[str, str] = {
    "t": "simulated time (s), one row per controller tick",
    "position": "true position, NED (m), shape (n, 3)",
    "yaw": "true yaw (rad), shape (n,)",
    "reference": "reference pose [x, y, z, yaw] (NED m, rad), shape (n, 4)",
    "tracking_error": "distance from the true position to the reference position (m), shape (n,)",
    "estimate_error": "distance from the estimated to the true position (m), shape (n,); zero without estimator",
    "thrust": "commanded thruster forces (N), shape (n, thrusters)",
    "saturated": "True where any thruster is at its limit, shape (n,)",
    "clearance_t": "times (s) of the clearance samples, shape (k,)",
    "clearance": "distance from the vehicle box to the nearest structure (m), shape (k,)",
}
"""The arrays of a case's ``series.npz`` and what each holds (the reports plot them)."""


@dataclass(frozen=True)
class CaseSpec:
    """One case, fully expanded: everything a worker needs to run it.

    Attributes:
        case_id: Unique within the suite and safe as a folder name (``[A-Za-z0-9_.-]``).
        name: Human-readable name with the expanded values (``monopile_goals[goal=1,seed=3]``).
        scenario: Path of the scenario file (absolute, resolved by the suite loader).
        overrides: ``a.b=value`` overrides applied to the scenario (current, truth
            mismatch, vehicle settings), in order.
        map: How the planner's map is made: ``{"kind": "surface"}`` (the structures'
            surfaces, the rest known free), ``{"kind": "start_view"}`` (what the depth
            camera sees from the start pose; the rest unknown), ``{"kind": "file",
            "path": ...}`` (a saved OctoMap ``.bt``).
        start: Start pose ``[x, y, z, yaw]`` (NED m, rad); None: the scenario's initial pose.
        fly: What to fly: ``kind`` (:data:`FlyKind`) and its data (``poses`` for goals
            and waypoints, ``path`` for a trajectory file).
        controller: ``pd`` or ``mpc`` (:data:`merrow.wiring.CONTROLLERS`).
        estimator: ``truth`` or ``ekf`` (:data:`merrow.wiring.ESTIMATORS`).
        seed: Seed of every random source of the run.
        criteria: Threshold of each criterion by name (the suite's defaults merged with the case's).
        expect: ``pass`` or ``fail``.
        expect_reason: For ``expect="fail"``, the reason the case must fail with (a
            criterion name or a typed planning/trajectory reason); None accepts any.
        settle_time: Time (s) flown after the reference ends, holding its last pose.
    """

    case_id: str
    name: str
    scenario: str
    overrides: tuple[str, ...] = ()
    map: dict[str, Any] = field(default_factory=lambda: {"kind": "surface"})
    start: tuple[float, float, float, float] | None = None
    fly: dict[str, Any] = field(default_factory=dict)
    controller: str = "mpc"
    estimator: str = "ekf"
    seed: int = 0
    criteria: dict[str, float] = field(default_factory=dict)
    expect: Literal["pass", "fail"] = "pass"
    expect_reason: str | None = None
    settle_time: float = 10.0

    def digest(self) -> str:
        """A stable hash of the whole spec: a stored result is reused only for the same spec."""
        text = json.dumps(asdict(self), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Criterion:
    """One judged quantity of a case.

    Attributes:
        name: Criterion name (``collisions``, ``min_clearance``, ``tracking_rms`` ...).
        value: What was measured; None when it could not be (the case did not fly).
        threshold: The limit it was judged against.
        passed: Whether the value met the limit.
        unit: Unit of value and threshold (``m``, ``s``, ``1`` ...).
        sense: ``max`` (the value must not exceed the threshold) or ``min`` (must not fall below).
    """

    name: str
    value: float | None
    threshold: float
    passed: bool
    unit: str
    sense: Literal["max", "min"] = "max"


@dataclass(frozen=True)
class CaseResult:
    """The outcome of one case.

    Attributes:
        case_id: The spec's ``case_id``.
        name: The spec's ``name``.
        digest: The spec's :meth:`CaseSpec.digest` (to reuse a stored result only for the same case).
        verdict: ``passed`` or ``failed``.
        reason: Why it failed: the first missed criterion (``tracking_max_error``) or the
            typed reason it could not run (``planning:goal_in_collision``,
            ``trajectory:in_collision``, ``config:...``); None when it passed.
        message: One line for a person (what was measured against what, or the planner's message).
        criteria: Every criterion, in a fixed order.
        expect: The spec's ``expect``.
        expect_reason: The spec's ``expect_reason``.
        as_expected: Whether the verdict (and, for an expected failure, the reason) is what the spec expects.
        wall_time: Wall-clock time of the run (s).
        series: File name of the time series (:data:`SERIES_KEYS`) relative to the case folder; None if it did not fly.
        spec: The spec itself, as a mapping (for the reports).
    """

    case_id: str
    name: str
    digest: str
    verdict: Verdict
    reason: str | None
    message: str
    criteria: tuple[Criterion, ...]
    expect: Literal["pass", "fail"]
    expect_reason: str | None
    as_expected: bool
    wall_time: float
    series: str | None
    spec: dict[str, Any]

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready mapping."""
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> CaseResult:
        """The result back from :meth:`to_json`."""
        fields = dict(data)
        fields["criteria"] = tuple(Criterion(**item) for item in data["criteria"])
        return cls(**fields)


def as_expected(
    verdict: Verdict, reason: str | None, expect: Literal["pass", "fail"], expect_reason: str | None
) -> bool:
    """Whether an outcome is what the case expects (a failure must carry the expected reason, if one is named)."""
    if expect == "pass":
        return verdict == "passed"
    return verdict == "failed" and (expect_reason is None or reason == expect_reason)
