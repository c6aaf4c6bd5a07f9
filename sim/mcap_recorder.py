"""The MCAP log of a run (foxglove-sdk): Foxglove's schemas for the scene, JSON for the stack.

Foxglove opens the file as it is: ``/vehicle/pose``, ``/vehicle/pose_estimate`` and
``/vehicle/pose_reference`` (``PoseInFrame``), ``/tf`` (``FrameTransforms``, ``map`` ->
``base_link``), ``/camera/points`` (``PointCloud``, subsampled depth frames), ``/scene``
(``SceneUpdate`` with each structure as a ``TriangleListPrimitive``) and ``/events``
(``Log``); the raw sensors, the controller's inputs and outputs, the estimator and the
truth are JSON channels with JSON schemas (:mod:`merrow.sim.log_channels`). Viewers
expect z up: this module is the boundary where NED / FRD data are converted with
:func:`merrow.frames.ned_to_zup` into the frames ``map`` (x east, y north, z up) and
``base_link`` (x forward, y left, z up); the JSON channels stay NED / FRD.

Log times are wall-clock times: the run-start epoch (read once per run, or given) plus
the simulated time, with the epoch in the metadata record ``merrow.clock``. Two more
metadata records: ``merrow.run`` (:meth:`McapRecorder.attach`) and whatever the caller
writes with :meth:`McapRecorder.write_metadata`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import foxglove
import numpy as np
import trimesh
from foxglove.channels import (
    FrameTransformsChannel,
    LogChannel,
    PointCloudChannel,
    PoseInFrameChannel,
    SceneUpdateChannel,
)
from foxglove.mcap import MCAPWriteOptions
from foxglove.messages import (
    Color,
    FrameTransform,
    FrameTransforms,
    Log,
    LogLevel,
    PackedElementField,
    PackedElementFieldNumericType,
    Point3,
    PointCloud,
    PoseInFrame,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    Timestamp,
    TriangleListPrimitive,
    Vector3,
)
from foxglove.messages import Pose as FoxglovePose

from merrow import checks
from merrow.estimation.state import CURRENT as STATE_CURRENT
from merrow.estimation.state import POSE
from merrow.frames import FloatArray, ned_rotation_to_zup, ned_to_zup, rotation_matrix
from merrow.sim import log_channels
from merrow.sim.log_channels import (
    SENSOR_TOPICS,
    JsonChannels,
    SensorMessage,
    numbers,
    reference_payload,
    sensor_payload,
)
from merrow.sim.mcap_images import StereoImageWriter
from merrow.sim.sim_log import StepResult
from merrow.sim.simulator import Simulator
from merrow.types import DepthFrame, ReferenceSample

VIEWER_WORLD_FRAME = "map"
"""World frame of the recording (z up: x east, y north)."""
VIEWER_BODY_FRAME = "base_link"
"""Body frame of the recording (x forward, y left, z up)."""

_STRUCTURE_COLOR = (0.75, 0.72, 0.62, 1.0)
_SEABED_COLOR = (0.45, 0.38, 0.28, 1.0)


@dataclass(frozen=True)
class RecorderSettings:
    """What goes into the MCAP log, and how often it reaches the disk.

    The log is written in chunks of at most ``chunk_size`` bytes, each complete on disk
    once written; :meth:`McapRecorder.flush` ends the current chunk early. A process
    killed mid-run leaves every complete chunk readable (``merrow recover``). Raw sensor
    messages, the commanded wrench, the reference, the thrust and the controller status
    are written at their own rate (every message, every controller update): replaying
    them is exact. Only the states below are sampled.

    Attributes:
        pose_rate: Rate of the pose and transform messages (Hz).
        point_stride: Keep every ``point_stride``-th pixel along both image axes.
        chunk_size: Target uncompressed size of an MCAP chunk (bytes).
        flush_period: Simulated time between two flushes (s) ...
        flush_wall_period: ... and wall time between two flushes (s): a flush needs both
            to have passed, so a fast run does not flush on every step.
        estimate_rate: Rate of the estimator state, current and truth messages (Hz).
        covariance_rate: Rate of the full estimator covariance (Hz; 625 numbers each).
        image_rate: Largest rate of the stereo pairs written as JPEG images (Hz), with
            ``sensing: stereo`` (:mod:`merrow.sim.mcap_images`); 0 writes none.
    """

    pose_rate: float = 20.0
    point_stride: int = 4
    chunk_size: int = 256 * 1024
    flush_period: float = 2.0
    flush_wall_period: float = 2.0
    estimate_rate: float = 10.0
    covariance_rate: float = 1.0
    image_rate: float = 1.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(
            self, "pose_rate", "point_stride", "chunk_size", "flush_period", "estimate_rate", "covariance_rate"
        )
        checks.non_negative(self, "flush_wall_period", "image_rate")


CLOCK_METADATA = "merrow.clock"
"""MCAP metadata record of the time base: ``epoch_ns`` (the run-start epoch, Unix ns)."""
RUN_METADATA = "merrow.run"
"""MCAP metadata record of what ran (vehicle, estimator start, controller, thrusters, ...)."""


def run_epoch(epoch: float | None = None) -> float:
    """The run-start epoch (Unix s): ``epoch`` when given (checked), else the wall clock now.

    Read it once per run and give it to every recorder of the run (a fleet's vehicles
    share one).

    Raises:
        ValueError: for a negative or non-finite epoch.
    """
    if epoch is None:
        return time.time()
    epoch = float(epoch)
    if not (math.isfinite(epoch) and epoch >= 0.0):
        raise ValueError(f"epoch: expected a Unix time >= 0 s, got {epoch}")
    return epoch


def _stamp(ns: int) -> Timestamp:
    return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def viewer_pose(eta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """A NED / FRD pose ``eta`` as viewers want it.

    Returns the position in ``map`` (x east, y north, z up) and the ``base_link``
    (x forward, y left, z up) orientation as a quaternion ``[x, y, z, w]``.
    """
    position = ned_to_zup(eta[:3])
    return position, _quaternion(ned_rotation_to_zup(rotation_matrix(eta[3:6])))


def _quaternion(m: FloatArray) -> FloatArray:
    """``[x, y, z, w]`` of a rotation matrix (Shepperd's method; scipy's ``from_matrix`` costs 50x more)."""
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    quat = np.array(q)
    return quat / np.linalg.norm(quat)


def _zup_parts(eta: FloatArray) -> tuple[Vector3, Quaternion]:
    position, quat = viewer_pose(eta)
    return (
        Vector3(x=float(position[0]), y=float(position[1]), z=float(position[2])),
        Quaternion(x=float(quat[0]), y=float(quat[1]), z=float(quat[2]), w=float(quat[3])),
    )


def _zup_pose(eta: FloatArray) -> FoxglovePose:
    position, orientation = _zup_parts(eta)
    return FoxglovePose(position=position, orientation=orientation)


def _reference_eta(position: FloatArray) -> FloatArray:
    eta = np.zeros(6)
    eta[:3] = position[:3]
    eta[5] = position[3]
    return eta


class McapRecorder:
    """Writes a run into an MCAP file; use as a :class:`Simulator` listener.

    Args:
        path: The MCAP file (overwritten if it exists).
        settings: Rates and subsampling.
        epoch: The run-start epoch (Unix s, kept to the microsecond); None reads the
            wall clock once, now. Every log time (and Foxglove ``timestamp``) is
            ``epoch`` plus the simulated time, so Foxglove shows the run at the
            wall-clock time it started; the epoch is in the metadata record
            ``merrow.clock`` (``epoch_ns``), so a reader gets the simulated time back
            exactly as ``log_time - epoch_ns`` (ns), and every JSON message holds it as
            ``t`` too. A fixed epoch makes the messages of a deterministic run the same
            from run to run, apart from the wall-clock solve times on
            ``/control/status``.

    The recorder uses its own foxglove ``Context``, so several can be open at once.
    :meth:`attach` to a simulator adds the estimator's and controller's channels.
    """

    def __init__(self, path: str | Path, settings: RecorderSettings | None = None, epoch: float | None = None) -> None:
        self.path = Path(path)
        self.settings = settings or RecorderSettings()
        # to the microsecond: a float epoch of today holds no more (its ns would be float noise)
        self.epoch_ns = 1000 * (time.time_ns() // 1000 if epoch is None else round(run_epoch(epoch) * 1e6))
        self.epoch = self.epoch_ns / 1e9
        self._context = foxglove.Context()
        options = MCAPWriteOptions(chunk_size=self.settings.chunk_size)
        ctx = self._context
        self._writer = foxglove.open_mcap(str(self.path), allow_overwrite=True, context=ctx, writer_options=options)
        self._writer.write_metadata(
            CLOCK_METADATA,
            {
                "epoch_ns": str(self.epoch_ns),
                "epoch_utc": datetime.fromtimestamp(self.epoch, timezone.utc).isoformat(),
                "time_base": "simulated",
                "log_time": "epoch_ns + simulated time in ns",
            },
        )
        self._pose = PoseInFrameChannel("/vehicle/pose", context=ctx)
        self._estimate = PoseInFrameChannel("/vehicle/pose_estimate", context=ctx)
        self._reference_pose = PoseInFrameChannel("/vehicle/pose_reference", context=ctx)
        self._tf = FrameTransformsChannel("/tf", context=ctx)
        self._points = PointCloudChannel("/camera/points", context=ctx)
        self._scene = SceneUpdateChannel("/scene", context=ctx)
        self._events = LogChannel("/events", context=ctx)
        self._json = JsonChannels(ctx)
        rate = self.settings.image_rate
        self._images = StereoImageWriter(ctx, rate) if rate > 0 else None
        self._estimator: Any = None
        self._controller: Any = None
        self._thrust_limits: tuple[FloatArray, FloatArray] | None = None
        self._seq = 0
        self._next_pose = 0.0
        self._next_estimate = 0.0
        self._next_covariance = 0.0
        self._next_flush = self.settings.flush_period
        self._last_flush_wall = time.monotonic()
        self._closed = False
        self._messages = 0

    @property
    def messages_written(self) -> int:
        """Messages written so far."""
        return self._messages + self._json.messages_written

    def log_time(self, t: float) -> int:
        """The log time (ns) of simulated time ``t`` (s): the epoch plus ``t``."""
        return self.epoch_ns + max(int(round(t * 1e9)), 0)

    def write_metadata(self, name: str, values: dict[str, Any]) -> None:
        """Write an MCAP metadata record (values turned into strings, JSON for non-strings)."""
        self._writer.write_metadata(
            name, {k: v if isinstance(v, str) else json.dumps(v, default=float) for k, v in values.items()}
        )

    def attach(self, simulator: Simulator, run: dict[str, Any] | None = None) -> None:
        """Record the estimator and controller of ``simulator`` too, and what ran (``merrow.run``).

        Call before the first step. The metadata holds the vehicle, the thruster names and
        limits, the water density, the estimator's start (``estimator_t0``,
        ``estimator_initial_eta``, ``estimator_initial_current``: what a replay starts
        the filter from), the start pose and the entries of ``run`` (e.g. the controller's
        and estimator's names, ``controller`` and ``estimator``, which a replay builds).
        """
        self._estimator = simulator.estimator
        self._controller = simulator.controller
        model = simulator.model
        self._thrust_limits = (np.asarray(model.thrust_min, dtype=float), np.asarray(model.thrust_max, dtype=float))
        names = [th.name for th in simulator.scenario.vehicle.thrusters]
        self._json.metadata[log_channels.THRUST] = {"thrusters": ",".join(names)}
        info: dict[str, Any] = {
            "vehicle": simulator.scenario.vehicle.name,
            "scenario": simulator.scenario.name,
            "seed": simulator.seed,
            "water_density": float(simulator.scenario.water.density),
            "thrusters": names,
            "thrust_min": numbers(self._thrust_limits[0]),
            "thrust_max": numbers(self._thrust_limits[1]),
            "start_eta": numbers(simulator.state.eta),
            "controller_type": type(simulator.controller).__name__ if simulator.controller is not None else None,
            "estimator_type": type(simulator.estimator).__name__ if simulator.estimator is not None else None,
        }
        x = getattr(simulator.estimator, "x", None)
        if x is not None:
            info["estimator_t0"] = float(getattr(simulator.estimator, "t", 0.0))
            info["estimator_initial_eta"] = numbers(x[POSE])
            info["estimator_initial_current"] = numbers(x[STATE_CURRENT])
        info.update(run or {})
        self.write_metadata(RUN_METADATA, info)

    def write_scene(self, meshes: dict[str, trimesh.Trimesh], t: float = 0.0) -> None:
        """Log the structures (NED meshes) as one scene entity each."""
        entities = []
        ns = self.log_time(t)
        for name, mesh in meshes.items():
            vertices = ned_to_zup(np.asarray(mesh.vertices, dtype=float))
            rgba = _SEABED_COLOR if name == "seabed" else _STRUCTURE_COLOR
            primitive = TriangleListPrimitive(
                pose=FoxglovePose(
                    position=Vector3(x=0.0, y=0.0, z=0.0), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
                ),
                points=[Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in vertices],
                color=Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]),
                indices=[int(i) for i in np.asarray(mesh.faces).ravel()],
            )
            entities.append(
                SceneEntity(
                    timestamp=_stamp(ns), frame_id=VIEWER_WORLD_FRAME, id=name, frame_locked=True, triangles=[primitive]
                )
            )
        self._scene.log(SceneUpdate(entities=entities), log_time=ns)
        self._messages += 1

    def write_event(self, t: float, message: str, level: LogLevel = LogLevel.Info) -> None:
        """Log a text event at simulated time ``t`` (s)."""
        ns = self.log_time(t)
        self._events.log(Log(timestamp=_stamp(ns), level=level, message=message, name="merrow.sim"), log_time=ns)
        self._messages += 1

    def write_depth(self, frame: DepthFrame) -> None:
        """Log a depth frame as a subsampled point cloud in the z-up world frame."""
        stride = self.settings.point_stride
        if stride > 1:
            depth = np.full_like(frame.depth, np.nan)
            depth[::stride, ::stride] = frame.depth[::stride, ::stride]
            frame = dataclasses.replace(frame, depth=depth)
        points = ned_to_zup(frame.points_world()).astype(np.float32)
        fields = [
            PackedElementField(name=axis, offset=4 * i, type=PackedElementFieldNumericType.Float32)
            for i, axis in enumerate("xyz")
        ]
        ns = self.log_time(frame.t)
        cloud = PointCloud(
            timestamp=_stamp(ns),
            frame_id=VIEWER_WORLD_FRAME,
            pose=FoxglovePose(
                position=Vector3(x=0.0, y=0.0, z=0.0), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
            ),
            point_stride=12,
            fields=fields,
            data=points.tobytes(),
        )
        self._points.log(cloud, log_time=ns)
        self._messages += 1

    def write_pose(self, t: float, eta: FloatArray, eta_estimate: FloatArray) -> None:
        """Log the true and estimated pose (NED) and the map -> base_link transform."""
        ns = self.log_time(t)
        stamp = _stamp(ns)
        translation, rotation = _zup_parts(eta)
        true_pose = FoxglovePose(position=translation, orientation=rotation)
        self._pose.log(PoseInFrame(timestamp=stamp, frame_id=VIEWER_WORLD_FRAME, pose=true_pose), log_time=ns)
        self._estimate.log(
            PoseInFrame(timestamp=stamp, frame_id=VIEWER_WORLD_FRAME, pose=_zup_pose(eta_estimate)), log_time=ns
        )
        transform = FrameTransform(
            timestamp=stamp,
            parent_frame_id=VIEWER_WORLD_FRAME,
            child_frame_id=VIEWER_BODY_FRAME,
            translation=translation,
            rotation=rotation,
        )
        self._tf.log(FrameTransforms(transforms=[transform]), log_time=ns)
        self._messages += 3

    def write_sensor(self, message: SensorMessage) -> None:
        """Log a raw sensor message as the estimator receives it (next in the input order)."""
        payload = sensor_payload(message)
        payload["seq"] = self._seq
        self._seq += 1
        self._json.log(SENSOR_TOPICS[type(message)], payload, self.log_time(payload["t"]))

    def write_control(
        self,
        t: float,
        reference: ReferenceSample | None,
        wrench: FloatArray | None,
        thrust: FloatArray | None = None,
        to_estimator: bool = True,
    ) -> None:
        """Log one controller update: reference, commanded wrench, thrust and saturation, controller status.

        Args:
            t: Time of the update (s).
            reference: The reference the controller followed (None: none).
            wrench: The commanded body wrench (None: none sent).
            thrust: The thruster forces (N) behind the wrench.
            to_estimator: The wrench went to the estimator's model update (it gets a ``seq``).
        """
        ns = self.log_time(t)
        if reference is not None:
            self._json.log(log_channels.REFERENCE, {**reference_payload(reference), "t": float(t)}, ns)
            position = np.asarray(reference.position, dtype=float)
            pose = PoseInFrame(
                timestamp=_stamp(ns), frame_id=VIEWER_WORLD_FRAME, pose=_zup_pose(_reference_eta(position))
            )
            self._reference_pose.log(pose, log_time=ns)
            self._messages += 1
        if wrench is not None:
            payload: dict[str, Any] = {"t": float(t), "wrench": numbers(wrench)}
            if to_estimator:
                payload["seq"] = self._seq
                self._seq += 1
            self._json.log(log_channels.WRENCH, payload, ns)
        if thrust is not None:
            self._json.log(log_channels.THRUST, {"t": float(t), "thrust": numbers(thrust)}, ns)
            if self._thrust_limits is not None:
                low, high = self._thrust_limits
                tol = 0.01 * (high - low)  # solvers stop a little inside their bounds
                saturated = (thrust >= high - tol) | (thrust <= low + tol)
                count = int(np.count_nonzero(saturated))
                self._json.log(
                    log_channels.SATURATION,
                    {"t": float(t), "saturated": saturated.tolist(), "count": count, "fraction": count / len(thrust)},
                    ns,
                )
        if self._controller is not None:
            self._json.log(log_channels.CONTROL_STATUS, controller_status(t, self._controller), ns)

    def write_estimator(self, t: float, covariance: bool = False) -> None:
        """Log the attached estimator's state (and its whole covariance) now, stamped ``t``."""
        estimator = self._estimator
        x = getattr(estimator, "x", None)
        if x is None:
            return
        p = estimator.P
        ns = self.log_time(t)
        std = numbers(np.sqrt(np.clip(np.diag(p), 0.0, None)))
        self._json.log(
            log_channels.ESTIMATOR_STATE, {"t": float(t), "inputs": self._seq, "x": numbers(x), "std": std}, ns
        )
        if covariance:
            status = getattr(estimator, "status", None)
            self._json.log(
                log_channels.ESTIMATOR_COVARIANCE,
                {
                    "t": float(t),
                    "inputs": self._seq,
                    "n": len(x),
                    "covariance": numbers(p),
                    "status": dataclasses.asdict(status)
                    if dataclasses.is_dataclass(status) and not isinstance(status, type)
                    else {},
                },
                ns,
            )

    def __call__(self, result: StepResult) -> None:
        """Listener entry point: log what one simulator step produced."""
        t = result.t
        if t + 1e-9 >= self._next_pose:
            self.write_pose(t, result.eta, result.estimate.eta)
            self._next_pose += 1.0 / self.settings.pose_rate
        for message in result.messages:
            if isinstance(message, DepthFrame):
                self.write_depth(message)
            else:
                self.write_sensor(message)
        if result.images is not None and self._images is not None:
            self._messages += self._images.write(result.images, self.log_time(result.images.t))
        control = result.control
        if control is not None:
            self.write_control(
                control.t, control.reference, control.wrench, control.thrust, self._estimator is not None
            )
        if t + 1e-9 >= self._next_estimate:
            self._next_estimate += 1.0 / self.settings.estimate_rate
            self._write_states(result)
        if t + 1e-9 >= self._next_flush and time.monotonic() - self._last_flush_wall >= self.settings.flush_wall_period:
            self.flush()
            self._next_flush = t + self.settings.flush_period
        if result.collision is not None:
            c = result.collision
            self.write_event(
                t,
                f"collision with {c.what} at {np.round(c.position, 2).tolist()} (penetration {c.penetration:.3f} m)",
                LogLevel.Warning,
            )

    def _write_states(self, result: StepResult) -> None:
        t, ns = result.t, self.log_time(result.t)
        covariance = t + 1e-9 >= self._next_covariance
        if covariance:
            self._next_covariance += 1.0 / self.settings.covariance_rate
        self.write_estimator(t, covariance)
        # the filter's current now, with its deviation; without a filter what the controller saw
        x, p = getattr(self._estimator, "x", None), getattr(self._estimator, "P", None)
        current = result.estimate.current_ned if x is None else x[STATE_CURRENT]
        std = None if p is None else numbers(np.sqrt(np.clip(np.diag(p)[STATE_CURRENT], 0.0, None)))
        self._json.log(
            log_channels.CURRENT,
            {
                "t": t,
                "estimate": numbers(current),
                "std": std or [None] * 3,
                "truth": numbers(result.current),
            },
            ns,
        )
        self._json.log(
            log_channels.TRUTH,
            {"t": t, "eta": numbers(result.eta), "nu": numbers(result.nu), "current": numbers(result.current)},
            ns,
        )

    def flush(self) -> None:
        """End the current chunk and sync the file.

        What was logged so far survives a kill or a power loss.
        """
        if self._closed:
            return
        self._writer.flush()
        self._last_flush_wall = time.monotonic()
        try:
            fd = os.open(self.path, os.O_RDONLY)
        except OSError:
            return
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

    def close(self) -> None:
        """Finish the file (summary and footer); safe to call twice."""
        if not self._closed:
            self._writer.close()
            self._closed = True


def controller_status(t: float, controller: Any) -> dict[str, Any]:
    """The ``/control/status`` message of a controller: the MPC's status, or the PD's mode."""
    status = getattr(controller, "status", None)
    if status is None or not hasattr(status, "solves"):
        empty = dict.fromkeys(("solves", "failures", "overruns", "inexact", "shifted_plan_steps"), 0)
        return {
            "t": float(t),
            "controller": type(controller).__name__,
            "mode": "pd",
            "solve_time_ms": None,
            **empty,
            "station_keeping_steps": 0,
            "bad_states": 0,
        }
    return {
        "t": float(t),
        "controller": type(controller).__name__,
        "mode": str(status.mode),
        "solve_time_ms": 1e3 * float(status.last_solve_time),
        "solves": int(status.solves),
        "failures": int(status.failures),
        "overruns": int(status.overruns),
        "inexact": int(status.inexact),
        "shifted_plan_steps": int(status.shifted_plan_steps),
        "station_keeping_steps": int(status.station_keeping_steps),
        "bad_states": int(status.bad_states),
    }
