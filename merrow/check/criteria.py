"""The criteria a flown case is judged on: what each measures, its default threshold, how it is judged.

Every value comes from what happened in the simulator (the true state, the commanded
thrust, the simulator's contact and clearance measurements, the controller's and the
estimator's own counters), sampled at the controller ticks (20 Hz for PD, 10 Hz for the
MPC) over the whole flight: the reference plus the settle time.

======================== ===== ===== ========= =============================================
name                     unit  sense default   what it measures
======================== ===== ===== ========= =============================================
collisions               1     max   0         contact episodes of the vehicle box with a
                                               structure (the simulator's contact events)
min_clearance            m     min   0.3       smallest distance from the vehicle box to a
                                               structure (coal box-to-mesh, the seabed
                                               excluded; the planner keeps 0.6 m)
tracking_max_error       m     max   0.5       largest distance from the true position to
                                               the reference position
tracking_rms             m     max   0.2       RMS of that distance
time_to_reach            s     max   5.0       time after the reference's end until the
                                               vehicle is within 0.3 m and 0.2 rad of the
                                               final pose and stays there to the end of the
                                               flight (0 if it already is at the end;
                                               failed, with no value, if it never settles)
saturation_fraction      1     max   0.3       fraction of ticks with any thruster at its
                                               force limit (the MPC uses the full thrust
                                               by design: 0.2 on a 0.6 m/s sway leg
                                               against a 0.15 m/s current)
mpc_failures             1     max   0         MPC solves that failed (0 for PD)
mpc_overruns             1     max   0         MPC solves over the vehicle's deadline (0 for
                                               PD; only counted with ``mpc.deadline`` set)
ekf_position_error_max   m     max   0.5       largest distance from the EKF's position to
                                               the true one (not judged with ``truth``;
                                               the EKF drifts about 1 % of the distance:
                                               for flights up to about 50 m)
ekf_nees_mean            1     max   9.0       mean normalised estimation error squared of
                                               the EKF's position (3 degrees of freedom: 3 for
                                               a consistent filter; not judged with ``truth``)
======================== ===== ===== ========= =============================================

A case's reason is the first missed criterion in this order: safety first, then the
task, then the health of the stack (a failing solver usually also misses the tracking;
the message lists every missed criterion).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from merrow.check.case import Criterion
from merrow.config.suite import CRITERION_NAMES
from merrow.frames import FloatArray, wrap_angle

__all__ = [
    "CRITERIA",
    "DEFAULT_THRESHOLDS",
    "REACH_POSITION_TOLERANCE",
    "REACH_YAW_TOLERANCE",
    "CriterionInfo",
    "FlightRecord",
    "judge",
    "measure",
]

REACH_POSITION_TOLERANCE = 0.3
"""Distance (m) from the final reference position within which the goal counts as reached."""
REACH_YAW_TOLERANCE = 0.2
"""Heading error (rad) within which the goal counts as reached."""


@dataclass(frozen=True)
class CriterionInfo:
    """One criterion's unit, sense and default threshold.

    Attributes:
        unit: Unit of the value (``m``, ``s``, ``1``).
        sense: ``max`` (must not exceed the threshold) or ``min`` (must not fall below).
        default: Default threshold.
        needs: ``mpc`` or ``ekf`` when the criterion is judged only with that part, else None.
    """

    unit: str
    sense: Literal["max", "min"]
    default: float
    needs: str | None = None


CRITERIA: dict[str, CriterionInfo] = {
    "collisions": CriterionInfo("1", "max", 0.0),
    "min_clearance": CriterionInfo("m", "min", 0.3),
    "tracking_max_error": CriterionInfo("m", "max", 0.5),
    "tracking_rms": CriterionInfo("m", "max", 0.2),
    "time_to_reach": CriterionInfo("s", "max", 5.0),
    "saturation_fraction": CriterionInfo("1", "max", 0.3),
    "mpc_failures": CriterionInfo("1", "max", 0.0),
    "mpc_overruns": CriterionInfo("1", "max", 0.0),
    "ekf_position_error_max": CriterionInfo("m", "max", 0.5, needs="ekf"),
    "ekf_nees_mean": CriterionInfo("1", "max", 9.0, needs="ekf"),
}
"""Every criterion by name, in :data:`merrow.config.suite.CRITERION_NAMES` order."""
assert tuple(CRITERIA) == CRITERION_NAMES

DEFAULT_THRESHOLDS: dict[str, float] = {name: info.default for name, info in CRITERIA.items()}
"""The built-in thresholds (a suite's ``defaults.criteria`` and a case's ``criteria`` replace them)."""


@dataclass(frozen=True)
class FlightRecord:
    """What a flight recorded at the controller ticks, and the simulator's own measurements.

    Attributes:
        t: Tick times (s), shape (n,).
        position: True positions (NED m), (n, 3).
        yaw: True yaw (rad), (n,).
        reference: Reference poses ``[x, y, z, yaw]`` (NED m, rad), (n, 4).
        estimate: Estimated positions the controller saw (NED m), (n, 3); the truth without an estimator.
        covariance: Their position covariances (m^2), (n, 3, 3); None without an estimator.
        thrust: Commanded thruster forces (N), (n, thrusters).
        saturated: Whether any thruster was at its limit, (n,).
        clearance_t: Times (s) of the clearance samples, (k,).
        clearance: Distance (m) from the vehicle box to the nearest structure at those times, (k,).
        collisions: Contact episodes.
        min_clearance: The simulator's smallest clearance (m), None if it measured none.
        mpc_failures: Failed MPC solves (0 for PD).
        mpc_overruns: MPC solves over the deadline (0 for PD).
        reference_end: Time (s) the reference ends at.
        final_pose: The reference's last pose ``[x, y, z, yaw]``.
    """

    t: FloatArray
    position: FloatArray
    yaw: FloatArray
    reference: FloatArray
    estimate: FloatArray
    covariance: FloatArray | None
    thrust: FloatArray
    saturated: np.ndarray
    clearance_t: FloatArray
    clearance: FloatArray
    collisions: int
    min_clearance: float | None
    mpc_failures: int
    mpc_overruns: int
    reference_end: float
    final_pose: FloatArray

    @property
    def tracking_error(self) -> FloatArray:
        """Distance from the true to the reference position (m), (n,)."""
        return np.asarray(np.linalg.norm(self.position - self.reference[:, :3], axis=1))

    @property
    def estimate_error(self) -> FloatArray:
        """Distance from the estimated to the true position (m), (n,)."""
        return np.asarray(np.linalg.norm(self.estimate - self.position, axis=1))


def _time_to_reach(record: FlightRecord) -> float | None:
    distance = np.linalg.norm(record.position - record.final_pose[:3], axis=1)
    heading = np.abs(wrap_angle(record.yaw - record.final_pose[3]))
    inside = (distance <= REACH_POSITION_TOLERANCE) & (heading <= REACH_YAW_TOLERANCE)
    if not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    first = 0 if outside.size == 0 else int(outside[-1]) + 1
    return max(0.0, float(record.t[first]) - record.reference_end)


def _nees(record: FlightRecord) -> float:
    assert record.covariance is not None
    error = record.estimate - record.position
    values = [float(e @ np.linalg.solve(p, e)) for e, p in zip(error, record.covariance, strict=True)]
    return float(np.mean(values))


def measure(record: FlightRecord, estimator: str) -> dict[str, float | None]:
    """Every applicable criterion's value (None: it could not be measured, e.g. the goal was never held)."""
    error = record.tracking_error
    clearances = [c for c in (record.min_clearance, *record.clearance.tolist()) if c is not None]
    values: dict[str, float | None] = {
        "collisions": float(record.collisions),
        "min_clearance": min(clearances) if clearances else None,
        "tracking_max_error": float(np.max(error)),
        "tracking_rms": float(np.sqrt(np.mean(np.square(error)))),
        "time_to_reach": _time_to_reach(record),
        "saturation_fraction": float(np.mean(record.saturated)),
        "mpc_failures": float(record.mpc_failures),
        "mpc_overruns": float(record.mpc_overruns),
    }
    if estimator != "truth" and record.covariance is not None:
        values["ekf_position_error_max"] = float(np.max(record.estimate_error))
        values["ekf_nees_mean"] = _nees(record)
    return values


def _passes(value: float | None, threshold: float, sense: str) -> bool:
    if value is None or not math.isfinite(value):
        return False
    return value <= threshold if sense == "max" else value >= threshold


def judge(
    values: dict[str, float | None], thresholds: dict[str, float]
) -> tuple[tuple[Criterion, ...], str | None, str]:
    """Judge the measured values against the thresholds.

    Only criteria with a threshold and a measured (or unmeasurable) value are judged.

    Returns:
        The criteria in the fixed order, the first missed one's name (None if all
        passed) and a one-line message listing every missed criterion.
    """
    judged: list[Criterion] = []
    missed: list[str] = []
    for name, info in CRITERIA.items():
        if name not in thresholds or name not in values:
            continue
        value, threshold = values[name], float(thresholds[name])
        passed = _passes(value, threshold, info.sense)
        judged.append(Criterion(name, value, threshold, passed, info.unit, info.sense))
        if not passed:
            shown = "never" if value is None else f"{value:.3g}"
            relation = "<=" if info.sense == "max" else ">="
            missed.append(f"{name} {shown} (expected {relation} {threshold:g} {info.unit})".replace(" 1)", ")"))
    if not missed:
        return tuple(judged), None, f"all {len(judged)} criteria met"
    return tuple(judged), missed[0].split(" ", 1)[0], "missed: " + "; ".join(missed)
