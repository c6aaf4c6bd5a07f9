"""The JSON channels of the MCAP log: what the stack received and what it did, exactly.

Every channel here is JSON-encoded with a JSON schema (``jsonschema``), which Foxglove
shows in its Raw Messages, Plot and State Transitions panels. Every message holds ``t``,
the simulated time (s): the MCAP log time is the run-start epoch plus ``t`` (see
:mod:`merrow.sim.mcap_recorder`). Numbers are written with Python's shortest round-trip
form, so a reader gets the exact float64 values back (a filter re-run on them repeats
the recorded one bit for bit); a non-finite number is written as ``null``.

Raw sensor messages and the commanded wrench carry ``seq``: their rank in the order the
estimator received them, across all those channels. Estimator states carry
``inputs``: how many of those had been received when the state was taken.

Topics (frames NED / FRD, SI units, radians):

* ``/sensors/imu``, ``/sensors/pressure``, ``/sensors/ahrs``,
  ``/sensors/visual_odometry``, ``/sensors/dvl``, ``/sensors/position_fix``: every
  message as the estimator received it (the :mod:`merrow.types` dataclasses and the
  EKF's DVL and fix samples; covariances row-major).
* ``/control/reference``: the reference sample ``[x, y, z, yaw]`` with its velocity and
  acceleration, per controller update; ``/control/wrench``: the body wrench passed to
  the estimator's model update; ``/control/thrust``: the thruster forces (channel
  metadata ``thrusters``: their names); ``/control/saturation``: the thrusters at a
  limit; ``/control/status``: the controller's mode, solve time and counters.
* ``/estimation/state``: the filter state (layout in the schema) and its standard
  deviations; ``/estimation/covariance``: the whole covariance with the filter's
  counters (heavy: a lower rate); ``/estimation/current``: the water current estimate
  and the true current at the vehicle.
* ``/sim/truth``: the simulator's true pose, body velocity and current.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from typing import Any

import foxglove
import numpy as np

from merrow.estimation.sensors import DvlSample, PositionFixSample
from merrow.estimation.state import STATE_LAYOUT
from merrow.frames import Pose
from merrow.types import AttitudeSample, ImuSample, PressureDepthSample, ReferenceSample, VisualOdometrySample

SensorMessage = ImuSample | PressureDepthSample | AttitudeSample | VisualOdometrySample | DvlSample | PositionFixSample
"""A raw sensor message the estimator takes."""

SENSOR_TOPICS: dict[type, str] = {
    ImuSample: "/sensors/imu",
    PressureDepthSample: "/sensors/pressure",
    AttitudeSample: "/sensors/ahrs",
    VisualOdometrySample: "/sensors/visual_odometry",
    DvlSample: "/sensors/dvl",
    PositionFixSample: "/sensors/position_fix",
}
"""Topic of each raw sensor message type."""

REFERENCE = "/control/reference"
WRENCH = "/control/wrench"
THRUST = "/control/thrust"
SATURATION = "/control/saturation"
CONTROL_STATUS = "/control/status"
ESTIMATOR_STATE = "/estimation/state"
ESTIMATOR_COVARIANCE = "/estimation/covariance"
CURRENT = "/estimation/current"
TRUTH = "/sim/truth"


def _array(n: int | None = None, items: str = "number", description: str = "") -> dict[str, Any]:
    schema: dict[str, Any] = {"type": "array", "items": {"type": [items, "null"]}}
    if n is not None:
        schema["minItems"] = schema["maxItems"] = n
    if description:
        schema["description"] = description
    return schema


_T = {"type": "number", "description": "simulated time (s); log time = epoch + t"}
_SEQ = {"type": "integer", "description": "rank in the order the estimator received its inputs"}
_NUMBER = {"type": ["number", "null"]}


def _schema(title: str, description: str, properties: dict[str, Any]) -> dict[str, Any]:
    return {
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": list(properties),
    }


_STATE_NAMES = ", ".join(f"{name} {s.start}:{s.stop}" for name, s in STATE_LAYOUT.items())

SCHEMAS: dict[str, dict[str, Any]] = {
    "/sensors/imu": _schema(
        "merrow.ImuSample",
        "IMU sample: FRD angular velocity (rad/s) and specific force (m/s^2)",
        {"t": _T, "seq": _SEQ, "angular_velocity": _array(3), "specific_force": _array(3)},
    ),
    "/sensors/pressure": _schema(
        "merrow.PressureDepthSample",
        "depth from pressure (m, down) and its variance (m^2)",
        {"t": _T, "seq": _SEQ, "depth": _NUMBER, "variance": _NUMBER},
    ),
    "/sensors/ahrs": _schema(
        "merrow.AttitudeSample",
        "AHRS attitude: roll, pitch, yaw (rad) and their 3x3 covariance, row-major",
        {"t": _T, "seq": _SEQ, "rpy": _array(3), "covariance": _array(9)},
    ),
    "/sensors/visual_odometry": _schema(
        "merrow.VisualOdometrySample",
        "relative pose of the camera body from t_previous to t (position m, rpy rad), 6x6 covariance row-major",
        {
            "t": _T,
            "seq": _SEQ,
            "t_previous": _NUMBER,
            "position": _array(3),
            "rpy": _array(3),
            "covariance": _array(36),
            "valid": {"type": "boolean"},
        },
    ),
    "/sensors/dvl": _schema(
        "merrow.DvlSample",
        "DVL velocity over ground, FRD (m/s), per-axis variance (m^2/s^2)",
        {"t": _T, "seq": _SEQ, "velocity": _array(3), "variance": _array(3)},
    ),
    "/sensors/position_fix": _schema(
        "merrow.PositionFixSample",
        "absolute position fix, NED (m), 3x3 covariance row-major",
        {"t": _T, "seq": _SEQ, "position": _array(3), "covariance": _array(9)},
    ),
    REFERENCE: _schema(
        "merrow.ReferenceSample",
        "controller reference [x, y, z, yaw] (NED m, rad), world-frame velocity and acceleration",
        {"t": _T, "position": _array(4), "velocity": _array(4), "acceleration": _array(4)},
    ),
    WRENCH: _schema(
        "merrow.Wrench",
        "commanded body wrench [X, Y, Z, K, M, N] (N, N m), FRD; the estimator's model input from t on",
        {"t": _T, "seq": _SEQ, "wrench": _array(6)},
    ),
    THRUST: _schema(
        "merrow.ThrusterForces",
        "commanded thruster forces (N), in the order of the channel metadata 'thrusters'",
        {"t": _T, "thrust": _array()},
    ),
    SATURATION: _schema(
        "merrow.Saturation",
        "thrusters at a force limit (within 1 % of the range) and their fraction",
        {"t": _T, "saturated": _array(items="boolean"), "count": {"type": "integer"}, "fraction": _NUMBER},
    ),
    CONTROL_STATUS: _schema(
        "merrow.ControlStatus",
        "controller status: mode (mpc, shifted, station or pd), latest solve time (ms, wall clock) and counters",
        {
            "t": _T,
            "controller": {"type": "string"},
            "mode": {"type": "string"},
            "solve_time_ms": _NUMBER,
            "solves": {"type": "integer"},
            "failures": {"type": "integer"},
            "overruns": {"type": "integer"},
            "inexact": {"type": "integer"},
            "shifted_plan_steps": {"type": "integer"},
            "station_keeping_steps": {"type": "integer"},
            "bad_states": {"type": "integer"},
        },
    ),
    ESTIMATOR_STATE: _schema(
        "merrow.EstimatorState",
        f"filter state x and its standard deviations (sqrt of the covariance diagonal); layout {_STATE_NAMES}",
        {"t": _T, "inputs": _SEQ, "x": _array(), "std": _array()},
    ),
    ESTIMATOR_COVARIANCE: _schema(
        "merrow.EstimatorCovariance",
        "filter covariance (n x n, row-major) and the filter's counters",
        {"t": _T, "inputs": _SEQ, "n": {"type": "integer"}, "covariance": _array(), "status": {"type": "object"}},
    ),
    CURRENT: _schema(
        "merrow.CurrentEstimate",
        "water current, NED (m/s): estimate, its standard deviation (null without a filter) and the truth",
        {"t": _T, "estimate": _array(3), "std": _array(3), "truth": _array(3)},
    ),
    TRUTH: _schema(
        "merrow.TrueState",
        "simulator truth: pose [x, y, z, roll, pitch, yaw] NED, body velocity FRD, current NED",
        {"t": _T, "eta": _array(6), "nu": _array(6), "current": _array(3)},
    ),
}
"""JSON schema of every topic of this module."""


def numbers(values: Any) -> list[float | None]:
    """A flat list of floats (``None`` for a non-finite value)."""
    return [v if math.isfinite(v) else None for v in np.asarray(values, dtype=float).ravel().tolist()]


def _number(value: float) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def sensor_payload(message: SensorMessage) -> dict[str, Any]:
    """The JSON fields of a raw sensor message (without ``seq``)."""
    t = float(message.t)
    if isinstance(message, ImuSample):
        return {
            "t": t,
            "angular_velocity": numbers(message.angular_velocity),
            "specific_force": numbers(message.specific_force),
        }
    if isinstance(message, PressureDepthSample):
        return {"t": t, "depth": _number(message.depth), "variance": _number(message.variance)}
    if isinstance(message, AttitudeSample):
        return {"t": t, "rpy": numbers(message.rpy), "covariance": numbers(message.covariance)}
    if isinstance(message, VisualOdometrySample):
        return {
            "t": t,
            "t_previous": _number(message.t_previous),
            "position": numbers(message.delta.position),
            "rpy": numbers(message.delta.rpy),
            "covariance": numbers(message.covariance),
            "valid": bool(message.valid),
        }
    if isinstance(message, DvlSample):
        return {"t": t, "velocity": numbers(message.velocity), "variance": numbers(message.variance)}
    return {"t": t, "position": numbers(message.position), "covariance": numbers(message.covariance)}


def _floats(values: Iterable[float | None], shape: tuple[int, ...] | None = None) -> np.ndarray:
    array = np.array([math.nan if v is None else v for v in values], dtype=float)
    return array.reshape(shape) if shape is not None else array


def sensor_message(topic: str, data: dict[str, Any]) -> SensorMessage:
    """The sensor message a raw sensor channel's decoded JSON stands for (inverse of :func:`sensor_payload`).

    Raises:
        KeyError: when a field is missing; ValueError for an unknown topic.
    """
    t = float(data["t"])
    if topic == "/sensors/imu":
        return ImuSample(t, _floats(data["angular_velocity"]), _floats(data["specific_force"]))
    if topic == "/sensors/pressure":
        return PressureDepthSample(t, float(data["depth"]), float(data["variance"]))
    if topic == "/sensors/ahrs":
        return AttitudeSample(t, _floats(data["rpy"]), _floats(data["covariance"], (3, 3)))
    if topic == "/sensors/visual_odometry":
        delta = Pose(_floats(data["position"]), _floats(data["rpy"]))
        t_previous = math.nan if data["t_previous"] is None else float(data["t_previous"])
        return VisualOdometrySample(t, t_previous, delta, _floats(data["covariance"], (6, 6)), bool(data["valid"]))
    if topic == "/sensors/dvl":
        return DvlSample(t, _floats(data["velocity"]), _floats(data["variance"]))
    if topic == "/sensors/position_fix":
        return PositionFixSample(t, _floats(data["position"]), _floats(data["covariance"], (3, 3)))
    raise ValueError(f"not a sensor topic: {topic}")


def reference_payload(sample: ReferenceSample) -> dict[str, Any]:
    """The JSON fields of a reference sample."""
    return {
        "t": float(sample.t),
        "position": numbers(sample.position),
        "velocity": numbers(sample.velocity),
        "acceleration": numbers(sample.acceleration),
    }


def reference_sample(data: dict[str, Any]) -> ReferenceSample:
    """The reference sample of a decoded ``/control/reference`` message."""
    return ReferenceSample(
        float(data["t"]), _floats(data["position"]), _floats(data["velocity"]), _floats(data["acceleration"])
    )


def encode(payload: dict[str, Any]) -> bytes:
    """Compact JSON (shortest round-trip numbers)."""
    return json.dumps(payload, separators=(",", ":"), allow_nan=False).encode()


class JsonChannels:
    """The JSON channels of one recording, created on first use.

    Args:
        context: The foxglove context of the recording's MCAP writer.

    Attributes:
        metadata: Channel metadata by topic (e.g. the thruster names of ``/control/thrust``),
            used when a channel is created (its first message).
    """

    def __init__(self, context: foxglove.Context) -> None:
        self._context = context
        self.metadata: dict[str, dict[str, str]] = {}
        self._channels: dict[str, foxglove.Channel] = {}
        self.messages_written = 0

    def log(self, topic: str, payload: dict[str, Any], log_time: int) -> None:
        """Write one message on ``topic`` (one of :data:`SCHEMAS`) at ``log_time`` (ns)."""
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._channels[topic] = foxglove.Channel(
                topic, schema=SCHEMAS[topic], context=self._context, metadata=self.metadata.get(topic)
            )
        channel.log(encode(payload), log_time=log_time)
        self.messages_written += 1
