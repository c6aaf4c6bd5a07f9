"""``merrow replay``: re-run the estimator (and the controller) on a recorded run's inputs.

A run's ``log.mcap`` holds every sensor message the estimator received and every wrench
its model update was given, in the order it got them (``seq``, see
:mod:`merrow.sim.log_channels`), and the filter state every ``1 / estimate_rate`` s
(``inputs``: how many of those it had received). :func:`replay_log` builds a new
:class:`merrow.estimation.ekf.NavigationEkf` from the vehicle settings of the run (its
``config.resolved.yaml``, beside the log or one folder up for a fleet vehicle) or from
another vehicle file, starts it where the recorded one started (metadata
``merrow.run``), feeds it the same inputs in the same order, and compares its state with
the recorded one at every recorded state. With the run's own vehicle the replay is the
same computation on the same float64 values, so the difference is zero up to numerical
noise; another vehicle file shows what that change would have done on the same data.
A log cut off by a kill is read up to its last whole chunk and replayed that far.

With ``controller`` the run's controller (metadata ``controller``: ``pd`` or ``mpc``) is
stepped on the replayed estimate and the recorded reference at every recorded controller
update, and its thrust is compared with the recorded thrust. That is open loop: the
vehicle, the sensors and the reference are the recorded ones, whatever the replayed
controller commands.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from merrow.config import ConfigError, MissionConfig, RuntimeConfig, ScenarioConfig, load_config, load_vehicle
from merrow.config.vehicle import VehicleConfig
from merrow.frames import FloatArray, wrap_angle
from merrow.recover import MCAP_MAGIC

__all__ = ["ReplayError", "ReplayResult", "replay_log", "write_replay"]

RUN_CONFIG = "config.resolved.yaml"
_SENSOR_TOPICS = (
    "/sensors/imu",
    "/sensors/pressure",
    "/sensors/ahrs",
    "/sensors/visual_odometry",
    "/sensors/dvl",
    "/sensors/position_fix",
)


class ReplayError(ValueError):
    """The log or the vehicle file cannot be replayed; the message names the file and what was expected."""


@dataclass(frozen=True)
class ReplayResult:
    """How the replayed estimate (and thrust) differ from the recorded ones.

    Attributes:
        log: The log replayed.
        vehicle_source: The file the vehicle settings came from.
        inputs: Sensor messages and wrenches fed to the filter.
        states_compared: Recorded filter states compared.
        duration_s: Simulated time spanned by the compared states (s).
        max_position_diff_m: Largest position difference, replayed - recorded (m).
        rms_position_diff_m: RMS of the position difference (m).
        final_position_diff_m: Position difference at the last recorded state (m).
        max_yaw_diff_rad: Largest yaw difference (rad, wrapped).
        max_current_diff_mps: Largest difference of the water-current estimate (m/s).
        rms_current_diff_mps: RMS of the current difference (m/s).
        recorded_position_error_rms_m: RMS distance of the recorded estimate to the
            simulator's true position (m); None without a ``/sim/truth`` channel.
        replayed_position_error_rms_m: The same for the replayed estimate (m).
        controller: The controller replayed (None without ``controller``).
        controller_ticks: Controller updates compared.
        max_thrust_diff_n: Largest thruster force difference, replayed - recorded (N).
        rms_thrust_diff_n: RMS of the thruster force differences (N).
        log_cut: Why reading stopped before the end of a cut-off log (a killed run: its
            last chunk is lost, everything before it is replayed); None for a whole log.
    """

    log: Path
    vehicle_source: Path
    inputs: int
    states_compared: int
    duration_s: float
    max_position_diff_m: float
    rms_position_diff_m: float
    final_position_diff_m: float
    max_yaw_diff_rad: float
    max_current_diff_mps: float
    rms_current_diff_mps: float
    recorded_position_error_rms_m: float | None = None
    replayed_position_error_rms_m: float | None = None
    controller: str | None = None
    controller_ticks: int = 0
    max_thrust_diff_n: float | None = None
    rms_thrust_diff_n: float | None = None
    log_cut: str | None = None

    def summary(self) -> dict[str, Any]:
        """The result as a JSON-ready dictionary."""
        data = dataclasses.asdict(self)
        data["log"], data["vehicle_source"] = str(self.log), str(self.vehicle_source)
        return data


@dataclass
class _Log:
    metadata: dict[str, dict[str, str]]
    inputs: list[tuple[int, str, dict[str, Any]]]
    states: list[dict[str, Any]]
    truth: dict[float, list[float]]
    references: dict[float, dict[str, Any]]
    thrusts: dict[float, list[float]]
    cut: str | None = None


def _add(log: _Log, topic: str, data: dict[str, Any]) -> None:
    if topic in _SENSOR_TOPICS or (topic == "/control/wrench" and "seq" in data):
        log.inputs.append((int(data["seq"]), topic, data))
    elif topic == "/estimation/state":
        log.states.append(data)
    elif topic == "/sim/truth":
        log.truth[data["t"]] = data["eta"]
    elif topic == "/control/reference":
        log.references[data["t"]] = data
    elif topic == "/control/thrust":
        log.thrusts[data["t"]] = data["thrust"]


def _read(path: Path) -> _Log:
    from mcap.records import Channel, Message, Metadata
    from mcap.stream_reader import StreamReader

    try:
        with open(path, "rb") as fh:
            head = fh.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise ReplayError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if head != MCAP_MAGIC:
        raise ReplayError(f"{path}: not an MCAP file (expected a log.mcap written by merrow)")
    log = _Log({}, [], [], {}, {}, {})
    channels: dict[int, str] = {}
    try:
        with open(path, "rb") as fh:
            # record by record: a log cut off by a kill replays up to its last whole chunk
            for record in StreamReader(fh, validate_crcs=True).records:
                if isinstance(record, Metadata):
                    log.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Channel) and record.message_encoding == "json":
                    channels[record.id] = record.topic
                elif isinstance(record, Message) and record.channel_id in channels:
                    _add(log, channels[record.channel_id], json.loads(record.data))
    except (ValueError, KeyError, TypeError) as exc:  # JSON that is not what merrow writes
        raise ReplayError(f"{path}: a message is not a merrow log message ({type(exc).__name__}: {exc})") from None
    except Exception as exc:  # the cut (or damage): what was read before it is replayed
        log.cut = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    if not any(topic in _SENSOR_TOPICS for _, topic, _ in log.inputs):
        raise ReplayError(f"{path}: no raw sensor channels ({', '.join(_SENSOR_TOPICS)}): nothing to replay")
    if not log.states:
        raise ReplayError(f"{path}: no recorded estimator state (/estimation/state): the run did not use the EKF")
    log.inputs.sort(key=lambda item: item[0])
    log.states.sort(key=lambda item: item["inputs"])
    return log


def _run_settings(path: Path, run: dict[str, str]) -> tuple[Path, ScenarioConfig] | None:
    """The run's scenario (its vehicle being the vehicle this log's filter used), from ``config.resolved.yaml``."""
    for folder in (path.parent, path.parent.parent):
        candidate = folder / RUN_CONFIG
        if not candidate.exists():
            continue
        try:
            config = load_config(candidate)
        except ConfigError as exc:
            raise ReplayError(f"{candidate}: the run's config does not load: {'; '.join(exc.problems)}") from None
        if isinstance(config, RuntimeConfig):
            config = config.mission
        if isinstance(config, MissionConfig):
            scenario = config.scenario
            name = _text(run, "fleet_vehicle")
            if config.fleet is not None and name is not None:
                for member in config.fleet.vehicles:
                    if member.name == name:
                        scenario = dataclasses.replace(
                            scenario, vehicle=member.vehicle or scenario.vehicle, initial_pose=member.initial_pose
                        )
            return candidate, scenario
        if isinstance(config, ScenarioConfig):
            return candidate, config
        raise ReplayError(f"{candidate}: expected a scenario, mission or runtime config, got a {config.kind} file")
    return None


def _text(run: dict[str, str], key: str) -> str | None:
    value = run.get(key)
    return None if value in (None, "", "null") else value


def _vector(run: dict[str, str], key: str, path: Path) -> FloatArray:
    try:
        return np.array(json.loads(run[key]), dtype=float)
    except (KeyError, ValueError, TypeError):
        raise ReplayError(f"{path}: metadata merrow.run has no {key} (expected a log written by merrow 0.1+)") from None


def replay_log(
    path: Path, vehicle: Path | None = None, controller: bool = False, out: Path | None = None
) -> ReplayResult:
    """Re-run the EKF (and the controller) on a log's recorded inputs; see the module docstring.

    Args:
        path: The run's ``log.mcap``.
        vehicle: A vehicle file to use instead of the run's vehicle.
        controller: Also step the run's controller on the replayed estimate (open loop).
        out: A folder for ``replay.json`` and ``replay.png`` (None writes nothing).

    Raises:
        ReplayError: the log is not a readable merrow MCAP with sensor channels and
            estimator states, or the vehicle file (or the run's config) does not load.
    """
    from merrow.control.vehicle_model import VehicleModel
    from merrow.estimation.ekf import NavigationEkf
    from merrow.estimation.state import CURRENT, POSITION
    from merrow.sim.log_channels import reference_sample, sensor_message

    path = Path(path)
    log = _read(path)
    run = log.metadata.get("merrow.run", {})
    found = _run_settings(path, run)
    vehicle_config: VehicleConfig
    if vehicle is not None:
        try:
            vehicle_config = load_vehicle(vehicle)
        except ConfigError as exc:
            raise ReplayError(f"{vehicle}: expected a vehicle file: {'; '.join(exc.problems)}") from None
        source = Path(vehicle)
    elif found is not None:
        source, vehicle_config = found[0], found[1].vehicle
    else:
        raise ReplayError(f"{path}: no {RUN_CONFIG} beside the log (or one folder up); give the vehicle with --vehicle")
    density = float(found[1].water.density) if found is not None else float(_vector(run, "water_density", path))
    model = VehicleModel(vehicle_config, density)
    from merrow.wiring import estimator_settings

    # the run's sensing decides whose VO covariance is fused (merrow.wiring.estimator_settings)
    settings = (
        vehicle_config.estimator
        if found is None
        else estimator_settings(dataclasses.replace(found[1], vehicle=vehicle_config))
    )
    ekf = NavigationEkf(
        model,
        settings,
        initial_eta=_vector(run, "estimator_initial_eta", path),
        t0=float(_vector(run, "estimator_t0", path)),
        initial_current=_vector(run, "estimator_initial_current", path),
    )
    stepper = None
    controller_name = None
    if controller:
        from merrow.wiring import make_controller

        controller_name = _text(run, "controller")
        if found is None or controller_name is None:
            raise ReplayError(f"{path}: --controller needs the run's {RUN_CONFIG} and its controller name in the log")
        try:
            stepper = make_controller(controller_name, dataclasses.replace(found[1], vehicle=vehicle_config), model)
        except ValueError as exc:
            raise ReplayError(f"{path}: {exc}") from None
    thrust_diffs: list[FloatArray] = []
    rows: list[tuple[float, float, float, float, float | None, float | None]] = []
    index = 0

    def feed(until: float) -> None:
        nonlocal index
        while index < len(log.inputs) and log.inputs[index][0] < until:
            _, topic, data = log.inputs[index]
            index += 1
            if topic != "/control/wrench":
                ekf.process(sensor_message(topic, data))
                continue
            t = float(data["t"])
            if stepper is not None and t in log.references and t in log.thrusts:
                reference = reference_sample(log.references[t])
                thrust = np.clip(
                    np.asarray(stepper.step(t, ekf.estimate(t), reference), dtype=float),
                    model.thrust_min,
                    model.thrust_max,
                )
                thrust_diffs.append(thrust - np.asarray(log.thrusts[t], dtype=float))
            ekf.control_input(t, np.asarray(data["wrench"], dtype=float))

    for state in log.states:
        feed(state["inputs"])
        recorded = np.array([math.nan if v is None else v for v in state["x"]], dtype=float)
        x = ekf.x
        position = float(np.linalg.norm(x[POSITION] - recorded[POSITION]))
        yaw = abs(float(wrap_angle(x[5] - recorded[5])))
        current = float(np.linalg.norm(x[CURRENT] - recorded[CURRENT]))
        truth = log.truth.get(state["t"])
        recorded_error = replayed_error = None
        if truth is not None:
            true_position = np.asarray(truth[:3], dtype=float)
            recorded_error = float(np.linalg.norm(recorded[POSITION] - true_position))
            replayed_error = float(np.linalg.norm(x[POSITION] - true_position))
        rows.append((float(state["t"]), position, yaw, current, recorded_error, replayed_error))
    if stepper is not None:
        feed(math.inf)  # the controller updates after the last recorded state
    table = np.array([r[:4] for r in rows], dtype=float)

    def rms(values: Any) -> float:
        return float(np.sqrt(np.mean(np.square(values))))

    errors = [(r[4], r[5]) for r in rows if r[4] is not None and r[5] is not None]
    thrusts = np.array(thrust_diffs).reshape(-1, model.n_thrusters)
    result = ReplayResult(
        log=path,
        vehicle_source=source,
        inputs=index,
        states_compared=len(rows),
        duration_s=float(table[-1, 0] - table[0, 0]),
        max_position_diff_m=float(table[:, 1].max()),
        rms_position_diff_m=rms(table[:, 1]),
        final_position_diff_m=float(table[-1, 1]),
        max_yaw_diff_rad=float(table[:, 2].max()),
        max_current_diff_mps=float(table[:, 3].max()),
        rms_current_diff_mps=rms(table[:, 3]),
        recorded_position_error_rms_m=rms([e[0] for e in errors]) if errors else None,
        replayed_position_error_rms_m=rms([e[1] for e in errors]) if errors else None,
        controller=controller_name if controller else None,
        controller_ticks=len(thrusts),
        max_thrust_diff_n=float(np.abs(thrusts).max()) if len(thrusts) else None,
        rms_thrust_diff_n=rms(thrusts) if len(thrusts) else None,
        log_cut=log.cut,
    )
    if out is not None:
        write_replay(result, table, out)
    return result


def write_replay(result: ReplayResult, table: FloatArray, out: Path) -> None:
    """Write ``replay.json`` and ``replay.png`` (differences over time) into ``out``."""
    from merrow.sim.recording import atomic_write_text

    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "replay.json", json.dumps(result.summary(), indent=2) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for axis, column, label in zip(
        axes, (1, 2, 3), ("position difference (m)", "yaw difference (rad)", "current difference (m/s)"), strict=True
    ):
        axis.plot(table[:, 0], table[:, column], color="tab:blue")
        axis.set_ylabel(label)
    axes[-1].set_xlabel("simulated time (s)")
    axes[0].set_title(f"replay of {result.log.name} with {result.vehicle_source.name}")
    fig.tight_layout()
    fig.savefig(out / "replay.png", dpi=100)
    plt.close(fig)
