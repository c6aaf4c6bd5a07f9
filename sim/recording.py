"""Outputs of a simulation run: MCAP log (foxglove-sdk), states array file, summary, plot.

* ``log.mcap`` is written through foxglove-sdk with its standard schemas, so Foxglove
  opens it as it is: ``/vehicle/pose`` and ``/vehicle/pose_estimate``
  (``PoseInFrame``), ``/tf`` (``FrameTransforms``, ``map`` -> ``base_link``),
  ``/camera/points`` (``PointCloud``, subsampled depth frames), ``/scene``
  (``SceneUpdate`` with each structure as a ``TriangleListPrimitive``) and ``/events``
  (``Log``). Viewers expect z up: this module is the boundary where NED / FRD data
  are converted with :func:`merrow.frames.ned_to_zup` into the frames ``map`` (x east,
  y north, z up) and ``base_link`` (x forward, y left, z up). Log times are the
  simulated time in nanoseconds.
* ``states.npz``: the :class:`~merrow.sim.sim_log.SimulationLog` columns.
* ``summary.json``: duration, distance, collisions, ``min_clearance`` (the smallest
  distance in m between the vehicle box and a structure, the seabed not counted, see
  :attr:`~merrow.sim.simulator.Simulator.min_clearance`), realtime factor, config names.
* ``trajectory.png``: top view and depth profile with the structure outline
  (:mod:`merrow.sim.plotting`).

:func:`record_run` runs a simulator into these outputs and, whatever happens (Ctrl-C,
an exception), closes the MCAP file properly and writes the other outputs of what was
simulated up to then, marked ``interrupted``.
"""

from __future__ import annotations

import json
import logging
import math
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Callable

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
from scipy.spatial.transform import Rotation

from merrow import checks
from merrow.frames import FloatArray, ned_rotation_to_zup, ned_to_zup, rotation_matrix
from merrow.sim.plotting import plot_trajectory
from merrow.sim.sim_log import SimulationLog, StepResult
from merrow.sim.simulator import Simulator
from merrow.sim.structures import seabed_mesh
from merrow.types import DepthFrame, Trajectory

logger = logging.getLogger(__name__)

VIEWER_WORLD_FRAME = "map"
"""World frame of the recording (z up: x east, y north)."""
VIEWER_BODY_FRAME = "base_link"
"""Body frame of the recording (x forward, y left, z up)."""

MCAP_NAME = "log.mcap"
STATES_NAME = "states.npz"
SUMMARY_NAME = "summary.json"
PLOT_NAME = "trajectory.png"

_STRUCTURE_COLOR = (0.75, 0.72, 0.62, 1.0)
_SEABED_COLOR = (0.45, 0.38, 0.28, 1.0)


@dataclass(frozen=True)
class RecorderSettings:
    """What goes into the MCAP log, and how often it reaches the disk.

    The log is written in chunks of at most ``chunk_size`` bytes, each complete on disk
    once written; :meth:`McapRecorder.flush` ends the current chunk early. A process
    killed mid-run leaves every complete chunk readable (``merrow recover``).

    Attributes:
        pose_rate: Rate of the pose and transform messages (Hz).
        point_stride: Keep every ``point_stride``-th pixel along both image axes.
        chunk_size: Target uncompressed size of an MCAP chunk (bytes).
        flush_period: Simulated time between two flushes (s) ...
        flush_wall_period: ... and wall time between two flushes (s): a flush needs both
            to have passed, so a fast run does not flush on every step.
    """

    pose_rate: float = 20.0
    point_stride: int = 4
    chunk_size: int = 256 * 1024
    flush_period: float = 2.0
    flush_wall_period: float = 2.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "pose_rate", "point_stride", "chunk_size", "flush_period")
        checks.non_negative(self, "flush_wall_period")


@dataclass(frozen=True)
class SnapshotSettings:
    """How often a run rewrites its outputs while it goes, so a killed run leaves them.

    Every snapshot is written atomically (a temporary file in the same folder, synced,
    then renamed over the output), so a reader sees the previous snapshot or the new one.

    Attributes:
        metrics_period: Simulated time between two snapshots of the metrics or summary (s).
        map_period: Simulated time between two snapshots of the map (s).
        states_period: Simulated time between two snapshots of the state log (s).
    """

    metrics_period: float = 10.0
    map_period: float = 30.0
    states_period: float = 30.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "metrics_period", "map_period", "states_period")


class Periodic:
    """True once every ``period`` of simulated time: ``due(t)`` after each step."""

    def __init__(self, period: float, start: float = 0.0) -> None:
        self.period = period
        self._next = start + period

    def due(self, t: float) -> bool:
        """True (once) when ``t`` reached the next multiple of the period."""
        if t + 1e-9 < self._next:
            return False
        while self._next <= t + 1e-9:
            self._next += self.period
        return True


def file_mode() -> int:
    """Permissions of a new output file under the process umask (0644 under umask 022)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def fix_mode(path: str | Path) -> None:
    """Give an output written through a ``tempfile`` (mode 0600) the mode of any new file."""
    os.chmod(path, file_mode())


def atomic_write(path: str | Path, write: Callable[[BinaryIO], object]) -> None:
    """Write a file atomically.

    ``write`` fills a temporary file in the same folder, which is synced to disk and
    renamed over ``path`` (a reader never sees a partial file); what it returns is ignored.
    """
    target = Path(path)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fchmod(fh.fileno(), file_mode())
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    sync_folder(target.parent)


def sync_folder(folder: str | Path) -> None:
    """Sync a folder's entries (a rename in it survives a power loss)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # some file systems cannot sync a folder
        pass
    finally:
        os.close(fd)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write a text file (UTF-8) atomically (see :func:`atomic_write`)."""
    atomic_write(path, lambda fh: fh.write(text.encode()))


def _stamp(t: float) -> Timestamp:
    sec = math.floor(t)
    return Timestamp(int(sec), int(round((t - sec) * 1e9)) % 1_000_000_000)


def _nanoseconds(t: float) -> int:
    return max(int(round(t * 1e9)), 0)


def viewer_pose(eta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """A NED / FRD pose ``eta`` as viewers want it.

    Returns the position in ``map`` (x east, y north, z up) and the ``base_link``
    (x forward, y left, z up) orientation as a quaternion ``[x, y, z, w]``.
    """
    position = ned_to_zup(eta[:3])
    quat = Rotation.from_matrix(ned_rotation_to_zup(rotation_matrix(eta[3:6]))).as_quat()
    return position, quat


def _zup_parts(eta: FloatArray) -> tuple[Vector3, Quaternion]:
    position, quat = viewer_pose(eta)
    return (
        Vector3(x=float(position[0]), y=float(position[1]), z=float(position[2])),
        Quaternion(x=float(quat[0]), y=float(quat[1]), z=float(quat[2]), w=float(quat[3])),
    )


def _zup_pose(eta: FloatArray) -> FoxglovePose:
    position, orientation = _zup_parts(eta)
    return FoxglovePose(position=position, orientation=orientation)


class McapRecorder:
    """Writes a run into an MCAP file; use as a :class:`Simulator` listener.

    Args:
        path: The MCAP file (overwritten if it exists).
        settings: Rates and subsampling.

    The recorder uses its own foxglove ``Context``, so several can be open at once.
    """

    def __init__(self, path: str | Path, settings: RecorderSettings | None = None) -> None:
        self.path = Path(path)
        self.settings = settings or RecorderSettings()
        self._context = foxglove.Context()
        options = MCAPWriteOptions(chunk_size=self.settings.chunk_size)
        ctx = self._context
        self._writer = foxglove.open_mcap(str(self.path), allow_overwrite=True, context=ctx, writer_options=options)
        self._pose = PoseInFrameChannel("/vehicle/pose", context=ctx)
        self._estimate = PoseInFrameChannel("/vehicle/pose_estimate", context=ctx)
        self._tf = FrameTransformsChannel("/tf", context=ctx)
        self._points = PointCloudChannel("/camera/points", context=ctx)
        self._scene = SceneUpdateChannel("/scene", context=ctx)
        self._events = LogChannel("/events", context=ctx)
        self._next_pose = 0.0
        self._next_flush = self.settings.flush_period
        self._last_flush_wall = time.monotonic()
        self._closed = False
        self.messages_written = 0

    def write_scene(self, meshes: dict[str, trimesh.Trimesh], t: float = 0.0) -> None:
        """Log the structures (NED meshes) as one scene entity each."""
        entities = []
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
                    timestamp=_stamp(t), frame_id=VIEWER_WORLD_FRAME, id=name, frame_locked=True, triangles=[primitive]
                )
            )
        self._scene.log(SceneUpdate(entities=entities), log_time=_nanoseconds(t))
        self.messages_written += 1

    def write_event(self, t: float, message: str, level: LogLevel = LogLevel.Info) -> None:
        """Log a text event at simulated time ``t`` (s)."""
        self._events.log(
            Log(timestamp=_stamp(t), level=level, message=message, name="merrow.sim"), log_time=_nanoseconds(t)
        )
        self.messages_written += 1

    def write_depth(self, frame: DepthFrame) -> None:
        """Log a depth frame as a subsampled point cloud in the z-up world frame."""
        stride = self.settings.point_stride
        if stride > 1:
            k = frame.intrinsics
            depth = np.full_like(frame.depth, np.nan)
            depth[::stride, ::stride] = frame.depth[::stride, ::stride]
            frame = DepthFrame(frame.t, frame.camera_pose, k, depth, frame.max_range)
        points = ned_to_zup(frame.points_world()).astype(np.float32)
        fields = [
            PackedElementField(name=axis, offset=4 * i, type=PackedElementFieldNumericType.Float32)
            for i, axis in enumerate("xyz")
        ]
        cloud = PointCloud(
            timestamp=_stamp(frame.t),
            frame_id=VIEWER_WORLD_FRAME,
            pose=FoxglovePose(
                position=Vector3(x=0.0, y=0.0, z=0.0), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
            ),
            point_stride=12,
            fields=fields,
            data=points.tobytes(),
        )
        self._points.log(cloud, log_time=_nanoseconds(frame.t))
        self.messages_written += 1

    def write_pose(self, t: float, eta: FloatArray, eta_estimate: FloatArray) -> None:
        """Log the true and estimated pose (NED) and the map -> base_link transform."""
        stamp, ns = _stamp(t), _nanoseconds(t)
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
        self.messages_written += 3

    def __call__(self, result: StepResult) -> None:
        """Listener entry point: log what one simulator step produced."""
        t = result.t
        if t + 1e-9 >= self._next_pose:
            self.write_pose(t, result.eta, result.estimate.eta)
            self._next_pose += 1.0 / self.settings.pose_rate
        for message in result.messages:
            if isinstance(message, DepthFrame):
                self.write_depth(message)
        if result.collision is not None:
            c = result.collision
            self.write_event(
                t,
                f"collision with {c.what} at {np.round(c.position, 2).tolist()} (penetration {c.penetration:.3f} m)",
                LogLevel.Warning,
            )
        if t + 1e-9 >= self._next_flush and time.monotonic() - self._last_flush_wall >= self.settings.flush_wall_period:
            self.flush()
            self._next_flush = t + self.settings.flush_period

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


def save_states(path: str | Path, log: SimulationLog, thruster_names: list[str] | None = None) -> None:
    """Write the log's columns into a compressed ``.npz`` file (see :meth:`SimulationLog.arrays`)."""
    # Any: numpy's stub types every keyword of savez_compressed as an array or its
    # allow_pickle flag; the column names never collide with that flag.
    arrays: dict[str, Any] = log.arrays()
    if thruster_names is not None:
        arrays["thruster_names"] = np.array(thruster_names, dtype=str)
    atomic_write(path, lambda fh: np.savez_compressed(fh, **arrays))


def travelled_distance(eta: FloatArray) -> float:
    """Length of the path (m) through the positions of a pose array (N, 6)."""
    if len(eta) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(eta[:, :3], axis=0), axis=1).sum())


def write_summary(path: str | Path, summary: dict[str, Any]) -> None:
    """Write the summary dictionary as indented JSON (atomically)."""
    atomic_write_text(path, json.dumps(summary, indent=2, default=float) + "\n")


@dataclass(frozen=True)
class RunOutcome:
    """What :func:`record_run` did.

    Attributes:
        summary: The summary written to ``summary.json``.
        interrupted: True when Ctrl-C or an exception stopped the run early.
        error: The exception that stopped it, if any (KeyboardInterrupt included).
    """

    summary: dict[str, Any]
    interrupted: bool
    error: BaseException | None


def record_run(
    simulator: Simulator,
    duration: float,
    out_dir: str | Path,
    reference: Trajectory | None = None,
    progress: Callable[[float], None] | None = None,
    names: dict[str, str] | None = None,
    settings: RecorderSettings | None = None,
    snapshots: SnapshotSettings | None = None,
    after_step: Callable[[], None] | None = None,
    before_outputs: Callable[[], None] | None = None,
) -> RunOutcome:
    """Run a simulator and write the four outputs into ``out_dir``.

    Ctrl-C (KeyboardInterrupt, SIGTERM included) and exceptions raised during the run
    are caught: the MCAP file is closed properly, ``states.npz``, ``summary.json`` (with
    ``"interrupted": true`` and the error) and the plot hold what was simulated up to
    then, and the exception is returned in the outcome for the caller to report. While
    the run goes, ``summary.json`` (``"complete": false``) and ``states.npz`` are
    rewritten atomically every few simulated seconds, so a killed run leaves them too.

    Args:
        simulator: A simulator (set up here if it is not yet).
        duration: Simulated time (s).
        out_dir: Output folder (created).
        reference: Trajectory for the controller.
        progress: Called with the simulated time as the run advances.
        names: Extra names for the summary (scenario file, controller, estimator, ...).
        settings: MCAP recording settings.
        snapshots: How often the summary and the states are rewritten during the run.
        after_step: Called after every simulator step; may raise KeyboardInterrupt to stop
            the run between two steps (e.g. on a stop signal).
        before_outputs: Called when the run ended, before the final outputs are written
            (e.g. to stop signals from interrupting those).

    Returns:
        The outcome.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not simulator.ready:
        simulator.setup()
    meshes: dict[str, trimesh.Trimesh] = {}
    if simulator.scene is not None:
        meshes = simulator.scene.structure_meshes()
    recorder = McapRecorder(out / MCAP_NAME, settings)
    snapshots = snapshots or SnapshotSettings()
    thrusters = [th.name for th in simulator.scenario.vehicle.thrusters]
    error: BaseException | None = None
    wall_start = time.perf_counter()

    def summary_now(error: BaseException | None, complete: bool) -> dict[str, Any]:
        wall = time.perf_counter() - wall_start
        log = simulator.log
        simulated = float(log.states["t"][-1] + simulator.dt) if log.states.size else 0.0
        return {
            "scenario": simulator.scenario.name,
            "vehicle": simulator.scenario.vehicle.name,
            "seed": simulator.seed,
            "requested_duration": float(duration),
            "duration": simulated,
            "steps": int(log.states.size),
            "distance": travelled_distance(log.states["eta"]),
            "collisions": len(log.collisions),
            "collision_details": [
                {"t": c.t, "what": c.what, "penetration": c.penetration, "position": [float(v) for v in c.position]}
                for c in log.collisions
            ],
            # m, vehicle box to the nearest structure; null without contact checks
            "min_clearance": simulator.min_clearance,
            "wall_time": wall,
            "realtime_factor": simulated / wall if wall > 0 else None,
            "complete": complete,
            "interrupted": error is not None,
            "error": None if error is None else f"{type(error).__name__}: {error}",
            **(names or {}),
        }

    summary_due = Periodic(snapshots.metrics_period, simulator.t)
    states_due = Periodic(snapshots.states_period, simulator.t)

    def listener(result: StepResult) -> None:
        recorder(result)
        if summary_due.due(result.t):
            write_summary(out / SUMMARY_NAME, summary_now(None, complete=False))
        if states_due.due(result.t):
            save_states(out / STATES_NAME, simulator.log, thrusters)
        if after_step is not None:
            after_step()

    try:
        scene_meshes = dict(meshes)
        if simulator.scene is not None and simulator.scene.seabed_depth is not None:
            scene_meshes["seabed"] = seabed_mesh(simulator.scene.seabed_depth, simulator.scenario.bounds)
        recorder.write_scene(scene_meshes, simulator.t)
        recorder.write_event(simulator.t, f"simulation of {simulator.scenario.name} started (seed {simulator.seed})")
        simulator.run(duration, reference, progress=progress, listener=listener)
        recorder.write_event(simulator.t, "simulation finished")
    except (KeyboardInterrupt, Exception) as exc:  # leave readable outputs whatever stopped the run
        error = exc
        if isinstance(exc, KeyboardInterrupt):
            reason = f"interrupted ({exc.args[0] if exc.args and exc.args[0] != 'SIGINT' else 'Ctrl-C'})"
        else:
            reason = f"stopped by {type(exc).__name__}: {exc}"
        logger.info("simulation %s at t=%.2f s", reason, simulator.t)
        try:
            recorder.write_event(simulator.t, f"simulation {reason}", LogLevel.Error)
        except Exception:  # the recorder itself may be what failed
            logger.exception("could not log the interruption")
    finally:
        if before_outputs is not None:
            before_outputs()
        recorder.close()
        summary = summary_now(error, complete=True)
        log = simulator.log
        save_states(out / STATES_NAME, log, thrusters)
        write_summary(out / SUMMARY_NAME, summary)
        try:
            seabed = simulator.scene.seabed_depth if simulator.scene is not None else None
            title = f"{simulator.scenario.name}: {summary['duration']:.1f} s"
            plot_trajectory(out / PLOT_NAME, log, meshes, reference, title=title, seabed_depth=seabed)
        except Exception:  # a plot must never hide the run's data
            logger.exception("could not draw the trajectory plot")
    return RunOutcome(summary=summary, interrupted=error is not None, error=error)
