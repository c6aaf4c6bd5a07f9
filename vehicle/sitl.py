"""Start and stop ArduPilot's ArduSub SITL for tests and benchmarks.

The SITL build lives in ``shared/ardusub/`` beside the repository (``../shared/ardusub``
from the checkout; ``MERROW_ARDUSUB_DIR`` overrides). Each :class:`ArduSubSitl` runs
in its own temporary folder (SITL writes ``eeprom.bin`` and ``logs/`` where it runs)
with its own ``-I`` instance (TCP port 5760 + 10 I), and is stopped by its own PID.
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from merrow import checks
from merrow.control.vehicle_model import VehicleModel
from merrow.estimation.ekf import NavigationEkf
from merrow.estimation.sensors import DvlSample, PositionFixSample
from merrow.estimation.settings import EkfSettings
from merrow.frames import Pose
from merrow.types import Trajectory, VehicleState
from merrow.vehicle import mavlink_conversions as conv
from merrow.vehicle.ardusub import ArduSubVehicle
from merrow.vehicle.interface import SensorMessage, SetpointCommand

__all__ = [
    "HOME",
    "ArduSubSitl",
    "SitlUnavailableError",
    "EkfNavigation",
    "NavigationSource",
    "TrackingResult",
    "TruthNavigation",
    "find_ardusub",
    "fly_reference",
    "truth_state",
]

HOME = (-35.363261, 149.165230, 0.0)
"""SITL's home (lat, lon in degrees, altitude m): ArduPilot's usual test site."""


class SitlUnavailableError(RuntimeError):
    """The ArduSub SITL build is missing or does not run here."""


def find_ardusub() -> Path:
    """The folder holding ``ardusub`` and ``sub.parm``; raises :class:`SitlUnavailableError` with the reason."""
    override = os.environ.get("MERROW_ARDUSUB_DIR")
    repo = Path(__file__).resolve().parents[1]
    folder = Path(override) if override else repo.parent / "shared" / "ardusub"
    binary = folder / "ardusub"
    if not binary.is_file() or not (folder / "sub.parm").is_file():
        raise SitlUnavailableError(f"no ArduSub SITL build at {folder} (expected ardusub and sub.parm there)")
    if not os.access(binary, os.X_OK) and not os.access(binary, os.R_OK):
        raise SitlUnavailableError(f"{binary} is not readable")
    return folder


class ArduSubSitl:
    """One ArduSub SITL process.

    Args:
        instance: SITL instance number ``-I`` (its MAVLink TCP port is 5760 + 10 instance).
        speedup: Simulation speed relative to real time.
        parameters: Extra default parameters ``(name, value)`` written to a defaults
            file loaded after ``sub.parm`` (for those that need a reboot to take effect).
        folder: The SITL build folder (found with :func:`find_ardusub` when None).
        model: SITL's physics: ``vectored`` (its own submarine model) or ``JSON``
            (an external simulator answering on UDP :attr:`json_port`, e.g.
            :mod:`merrow.sim.ardupilot_json`; start it first: SITL's frames go there).
    """

    def __init__(
        self,
        instance: int,
        speedup: float = 1.0,
        parameters: tuple[tuple[str, float], ...] = (),
        folder: Path | None = None,
        model: str = "vectored",
    ) -> None:
        checks.require(model in ("vectored", "JSON"), "model", f"expected vectored or JSON, got {model!r}")
        self.instance = instance
        self.speedup = speedup
        self.parameters = parameters
        self.model = model
        self.folder = folder if folder is not None else find_ardusub()
        self.workdir: Path | None = None
        self.process: subprocess.Popen[bytes] | None = None

    @property
    def port(self) -> int:
        """MAVLink TCP port of SERIAL0."""
        return 5760 + 10 * self.instance

    @property
    def json_port(self) -> int:
        """UDP port the JSON model sends its servo packets to (9002 + 10 instance)."""
        return 9002 + 10 * self.instance

    @property
    def connection(self) -> str:
        """The pymavlink connection string of SERIAL0."""
        return f"tcp:127.0.0.1:{self.port}"

    def start(self, timeout: float = 20.0) -> ArduSubSitl:
        """Start SITL and wait until its TCP port listens."""
        if _port_open(self.port):
            raise SitlUnavailableError(f"TCP port {self.port} is already in use: another SITL with -I{self.instance}?")
        self.workdir = Path(tempfile.mkdtemp(prefix=f"ardusub-I{self.instance}-"))
        shutil.copy(self.folder / "sub.parm", self.workdir / "sub.parm")
        defaults = "sub.parm"
        if self.parameters:
            (self.workdir / "extra.parm").write_text("".join(f"{n} {v}\n" for n, v in self.parameters))
            defaults += ",extra.parm"
        binary = self.folder / "ardusub"
        if not os.access(binary, os.X_OK):  # shared/ may be copied without execute bits
            shutil.copy(binary, self.workdir / "ardusub")
            (self.workdir / "ardusub").chmod(0o755)
            binary = self.workdir / "ardusub"
        lat, lon, alt = HOME
        args = [
            str(binary),
            "-w",
            "--model",
            "JSON:127.0.0.1" if self.model == "JSON" else self.model,
            "--speedup",
            str(self.speedup),
            f"-I{self.instance}",
            "--home",
            f"{lat},{lon},{alt},0",
            "--defaults",
            defaults,
            "--sim-address=127.0.0.1",
        ]
        log = open(self.workdir / "sitl.log", "wb")  # noqa: SIM115 - owned by the process
        self.process = subprocess.Popen(args, cwd=self.workdir, stdout=log, stderr=subprocess.STDOUT)
        log.close()
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.process.poll() is not None:
                raise SitlUnavailableError(f"ArduSub SITL exited with {self.process.returncode}: {self.log_tail()}")
            if _port_open(self.port):
                return self
            time.sleep(0.05)
        self.stop()
        raise SitlUnavailableError(f"ArduSub SITL did not open TCP port {self.port} within {timeout} s")

    def log_tail(self, lines: int = 20) -> str:
        """The end of SITL's console output."""
        if self.workdir is None or not (self.workdir / "sitl.log").exists():
            return ""
        return "\n".join((self.workdir / "sitl.log").read_text(errors="replace").splitlines()[-lines:])

    def stop(self) -> None:
        """SIGTERM to this SITL's PID (SIGKILL after 5 s), then remove its folder."""
        if self.process is not None and self.process.poll() is None:
            os.kill(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(5)
            except subprocess.TimeoutExpired:
                os.kill(self.process.pid, signal.SIGKILL)
                self.process.wait(5)
        if self.workdir is not None:
            shutil.rmtree(self.workdir, ignore_errors=True)
            self.workdir = None

    def __enter__(self) -> ArduSubSitl:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _port_open(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def truth_state(arrival: float, msg: Any, position_variance: float = 0.01) -> VehicleState:
    """SITL's own physics state (``SIM_STATE``) as a :class:`VehicleState` at ``arrival`` (runtime clock).

    SITL has no external positioning sensor, so this stands in for one: position from
    ``lat_int``/``lon_int``/``alt`` relative to :data:`HOME`, attitude, body velocity from
    ``vn``/``ve``/``vd`` and the gyro rates, with ``position_variance`` (m^2) as its
    stated accuracy. It is SITL's truth, not ArduSub's EKF output, so feeding it back as
    external navigation does not close a loop on ArduSub's own estimate.
    """
    pos = conv.ned_from_geodetic(msg.lat_int * 1e-7, msg.lon_int * 1e-7, msg.alt, HOME)
    eta = np.r_[pos, [msg.roll, msg.pitch, msg.yaw]]
    rotation = Pose.from_eta(eta).rotation
    nu = np.r_[rotation.T @ np.array([msg.vn, msg.ve, msg.vd]), [msg.xgyro, msg.ygyro, msg.zgyro]]
    return VehicleState(t=arrival, eta=eta, nu=nu, position_covariance=np.eye(3) * position_variance)


@dataclass
class TrackingResult:
    """How ArduSub followed a reference flown through GUIDED position targets.

    Attributes:
        times: Runtime times of the ``LOCAL_POSITION_NED`` samples (s).
        errors: Distance (m) between ArduSub's position and the reference at each time.
        truth_errors: Distance (m) between SITL's true position and the reference.
        setpoints_sent: Position targets sent.
        navigation_sent: External-navigation estimates sent.
        duration: Wall time of the flight (s).
    """

    times: list[float] = field(default_factory=list)
    errors: list[float] = field(default_factory=list)
    truth_errors: list[float] = field(default_factory=list)
    setpoints_sent: int = 0
    navigation_sent: int = 0
    duration: float = 0.0

    @property
    def rms(self) -> float:
        """RMS of :attr:`errors` (m)."""
        return float(np.sqrt(np.mean(np.square(self.errors)))) if self.errors else math.inf

    @property
    def truth_rms(self) -> float:
        """RMS of :attr:`truth_errors` (m)."""
        return float(np.sqrt(np.mean(np.square(self.truth_errors)))) if self.truth_errors else math.inf


def feed_navigation(vehicle: ArduSubVehicle, last_sent: float, rate_hz: float) -> float:
    """Send SITL's truth as external navigation when due; returns the time of the last send."""
    now = time.monotonic()
    latest = vehicle.latest("SIM_STATE")
    if latest is None or now - last_sent < 1.0 / rate_hz:
        return last_sent
    vehicle.send_navigation(truth_state(latest[0], latest[1]))
    return now


class NavigationSource(Protocol):
    """What :func:`fly_reference` feeds ArduSub as external navigation."""

    def step(self, now: float, messages: list[SensorMessage]) -> VehicleState | None:
        """Take the sensor messages of one poll; the estimate to send now, or None when none is due."""
        ...


class TruthNavigation:
    """SITL's physics state (:func:`truth_state`) at ``rate_hz``: a perfect external positioning sensor."""

    name = "sitl_truth"

    def __init__(self, vehicle: ArduSubVehicle, rate_hz: float = 20.0) -> None:
        self.vehicle = vehicle
        self.period = 1.0 / rate_hz
        self._last = -math.inf

    def step(self, now: float, messages: list[SensorMessage]) -> VehicleState | None:
        """SITL's latest SIM_STATE when due."""
        latest = self.vehicle.latest("SIM_STATE")
        if latest is None or now - self._last < self.period:
            return None
        self._last = now
        return truth_state(latest[0], latest[1])


class EkfNavigation:
    """merrow's navigation EKF on ArduSub's sensor streams plus aiding made from SITL's truth.

    The EKF takes ArduSub's IMU, ATTITUDE and pressure depth as they arrive (converted by
    the adapter), and, because SITL has no such sensors, a position fix and a DVL reading
    made from SIM_STATE with seeded Gaussian noise (``fix_std`` m, ``dvl_std`` m/s) at
    ``aiding_rate_hz``. Its estimate is what is sent, at ``rate_hz``.

    Args:
        vehicle: The adapter (for SIM_STATE).
        model: The vehicle model the EKF is built with (its model update is off: the
            thrust ArduSub commands is not known here).
        initial: The state to start from (SITL's truth at the start).
        rate_hz: Rate of the estimates sent (Hz).
        aiding_rate_hz: Rate of the position fixes and DVL readings (Hz).
        fix_std: Standard deviation of the position fix (m).
        dvl_std: Standard deviation of the DVL reading (m/s).
        seed: Seed of the aiding noise.
    """

    name = "merrow_ekf"

    def __init__(
        self,
        vehicle: ArduSubVehicle,
        model: VehicleModel,
        initial: VehicleState,
        rate_hz: float = 20.0,
        aiding_rate_hz: float = 5.0,
        fix_std: float = 0.05,
        dvl_std: float = 0.02,
        seed: int = 0,
    ) -> None:
        self.vehicle = vehicle
        self.ekf = NavigationEkf(model, EkfSettings(use_model=False), initial_eta=initial.eta, t0=initial.t)
        self.period = 1.0 / rate_hz
        self.aiding_period = 1.0 / aiding_rate_hz
        self.fix_std = fix_std
        self.dvl_std = dvl_std
        self._rng = np.random.default_rng(seed)
        self._last = -math.inf
        self._last_aiding = -math.inf
        self.errors: list[float] = []
        """Distance (m) between the estimate sent and SITL's truth, at each send."""

    def step(self, now: float, messages: list[SensorMessage]) -> VehicleState | None:
        """Fuse the messages (and an aiding pair when due); the estimate when due."""
        for m in messages:
            self.ekf.process(m)
        latest = self.vehicle.latest("SIM_STATE")
        if latest is not None and now - self._last_aiding >= self.aiding_period:
            self._last_aiding = now
            # SIM_STATE carries no time: the aiding is stamped with the latest IMU time, which
            # is within one IMU period of it, so it never moves the filter ahead of the IMU.
            t = self.ekf.t
            truth = truth_state(latest[0], latest[1])
            fix = truth.eta[:3] + self._rng.normal(0.0, self.fix_std, 3)
            self.ekf.process(PositionFixSample(t, fix, np.eye(3) * self.fix_std**2))
            dvl = np.asarray(truth.nu[:3]) + self._rng.normal(0.0, self.dvl_std, 3)
            self.ekf.process(DvlSample(t, dvl, np.full(3, self.dvl_std**2)))
        if now - self._last < self.period:
            return None
        self._last = now
        estimate = self.ekf.estimate(self.ekf.t)
        if latest is not None:
            self.errors.append(float(np.linalg.norm(truth_state(latest[0], latest[1]).eta[:3] - estimate.eta[:3])))
        return estimate


def fly_reference(
    vehicle: ArduSubVehicle,
    trajectory: Trajectory,
    navigation: NavigationSource,
    setpoint_rate_hz: float = 10.0,
    settle_s: float = 2.0,
) -> TrackingResult:
    """Fly ``trajectory`` (runtime clock) through GUIDED targets while feeding ``navigation``'s estimates.

    Every ``LOCAL_POSITION_NED`` that arrives during the flight is compared with the
    reference at the message's own time (the autopilot's clock mapped to the runtime's).
    """
    result = TrackingResult()
    end = trajectory.start_time + trajectory.duration + settle_s
    last_sp = -math.inf
    seen_lp: int | None = None
    started = time.monotonic()
    while (now := time.monotonic()) < end:
        estimate = navigation.step(now, vehicle.poll(now))
        if estimate is not None:
            vehicle.send_navigation(estimate)
            result.navigation_sent += 1
        if now - last_sp >= 1.0 / setpoint_rate_hz:
            last_sp = now
            vehicle.send(SetpointCommand(now, trajectory.sample(now)))
            result.setpoints_sent += 1
        lp = vehicle.latest("LOCAL_POSITION_NED")
        if lp is not None and lp[1].time_boot_ms != seen_lp and now >= trajectory.start_time:
            seen_lp = lp[1].time_boot_ms
            t = vehicle.remote_to_local(lp[1].time_boot_ms * 1e-3)
            ref = np.asarray(trajectory.sample(t).position[:3])
            result.times.append(t)
            result.errors.append(float(np.linalg.norm(np.array([lp[1].x, lp[1].y, lp[1].z]) - ref)))
            ss = vehicle.latest("SIM_STATE")
            if ss is not None:
                truth = truth_state(ss[0], ss[1]).eta[:3]
                ref_truth = np.asarray(trajectory.sample(ss[0]).position[:3])
                result.truth_errors.append(float(np.linalg.norm(truth - ref_truth)))
        time.sleep(0.002)
    result.duration = time.monotonic() - started
    return result
