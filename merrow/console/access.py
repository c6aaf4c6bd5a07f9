"""Who may command the vehicles from the console: token, loopback check, one controller per vehicle.

Security: binding to anything but loopback needs an operator token (argument or the
``MERROW_CONSOLE_TOKEN`` environment variable). With a token, each browser must enter it
before its commands are accepted; refused commands are logged and kept in the action log.
Nothing here knows about viser, so it is testable without a browser.
"""

from __future__ import annotations

import hmac
import ipaddress
import logging
import threading
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from merrow.planner.operators import Action, QueueOperator

logger = logging.getLogger(__name__)

TOKEN_ENV = "MERROW_CONSOLE_TOKEN"
"""Environment variable read for the operator token when none is passed."""

_LOOPBACK_NAMES = {"localhost", "localhost.localdomain", "ip6-localhost"}


@dataclass(frozen=True)
class ActionRecord:
    """One operator action taken on the console (accepted or refused).

    Attributes:
        t: Mission time of the latest snapshot when the action arrived (s).
        client: Browser client id (or ``-1`` for a command issued from code).
        vehicle: Vehicle the action was meant for.
        action: ``select``, ``inject``, ``hold``, ``resume``, ``finish``, or an access
            action: ``unlock``, ``take_control``, ``release_control``.
        accepted: Whether it went through.
        detail: Suggestion id or goal, for the log.
        reason: Why it was refused (None when accepted).
    """

    t: float
    client: int
    vehicle: str
    action: str
    accepted: bool
    detail: str = ""
    reason: str | None = None


class ConsoleSecurityError(RuntimeError):
    """The console refuses to start with an unsafe setting (non-loopback host without token)."""


def is_loopback(host: str) -> bool:
    """Whether ``host`` only accepts connections from this machine."""
    if host.lower() in _LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class ConsoleAccess:
    """Who may command which vehicle: token check, one controller per vehicle, the action log.

    Thread-safe; knows nothing about viser, so it is testable without a browser.

    Args:
        operators: Vehicle name -> the queue its mission polls.
        token: Operator token; None means every client is trusted (loopback only).
    """

    def __init__(self, operators: dict[str, QueueOperator], token: str | None = None) -> None:
        if not operators:
            raise ValueError("operators: expected at least one vehicle name -> QueueOperator")
        for name, operator in operators.items():
            if not isinstance(operator, QueueOperator):
                raise TypeError(f"operators[{name!r}]: expected a QueueOperator, got {type(operator).__name__}")
        if token is not None and not token:
            raise ValueError("token: expected a non-empty string or None")
        self._operators = dict(operators)
        self._token = token
        self._lock = threading.Lock()
        self._authenticated: set[int] = set()
        self._controllers: dict[str, int] = {}
        self._log: list[ActionRecord] = []
        self._t = 0.0

    @property
    def vehicles(self) -> tuple[str, ...]:
        """Vehicle names, in the order given."""
        return tuple(self._operators)

    @property
    def token_required(self) -> bool:
        """Whether clients must enter a token before commanding."""
        return self._token is not None

    @property
    def actions(self) -> tuple[ActionRecord, ...]:
        """Every action so far, accepted or refused, in order."""
        with self._lock:
            return tuple(self._log)

    def set_time(self, t: float) -> None:
        """Mission time (s) used to stamp the following actions."""
        with self._lock:
            self._t = float(t)

    def is_authenticated(self, client: int) -> bool:
        """Whether ``client`` may issue commands (token entered, or none required)."""
        with self._lock:
            return self._token is None or client in self._authenticated

    def controller(self, vehicle: str) -> int | None:
        """The client controlling ``vehicle``, or None."""
        with self._lock:
            return self._controllers.get(vehicle)

    def unlock(self, client: int, token: str) -> bool:
        """Check a token entered by ``client``; logged either way."""
        with self._lock:
            ok = self._token is None or hmac.compare_digest(token.encode(), self._token.encode())
            if ok:
                self._authenticated.add(client)
            self._record(client, "*", "unlock", ok, "", None if ok else "wrong token")
        return ok

    def take_control(self, client: int, vehicle: str) -> ActionRecord:
        """Make ``client`` the controller of ``vehicle`` if nobody else is."""
        with self._lock:
            reason = self._refusal(client, vehicle, need_control=False)
            holder = self._controllers.get(vehicle)
            if reason is None and holder is not None and holder != client:
                reason = f"vehicle {vehicle!r} is controlled by client {holder}; view-only"
            if reason is None:
                self._controllers[vehicle] = client
            return self._record(client, vehicle, "take_control", reason is None, "", reason)

    def release_control(self, client: int, vehicle: str) -> ActionRecord:
        """Give up control of ``vehicle`` (if ``client`` had it)."""
        with self._lock:
            ok = self._controllers.get(vehicle) == client
            if ok:
                del self._controllers[vehicle]
            return self._record(client, vehicle, "release_control", ok, "", None if ok else "not the controller")

    def disconnect(self, client: int) -> None:
        """Forget a client: it loses its token and any control it held."""
        with self._lock:
            self._authenticated.discard(client)
            for vehicle in [v for v, c in self._controllers.items() if c == client]:
                del self._controllers[vehicle]
                logger.info("console: client %d disconnected, %s has no controller", client, vehicle)

    def command(self, client: int, vehicle: str, action: Action | str, *, suggestion_id: str | None = None, goal: ArrayLike | None = None) -> ActionRecord:
        """Check and forward one operator command to the vehicle's queue.

        Args:
            client: Browser client id.
            vehicle: Vehicle name.
            action: What is asked for.
            suggestion_id: For ``select``.
            goal: For ``inject``: ``[x, y, z, yaw]`` NED (m, rad).

        Returns:
            The record of the action (``accepted`` False with a reason when refused).
        """
        try:
            action = Action(action)
        except ValueError:
            return self._locked_record(client, vehicle, str(action), False, "", f"unknown action; expected one of {[a.value for a in Action]}")
        goal_array = None
        detail = ""
        reason = None
        if action is Action.SELECT:
            detail = str(suggestion_id)
            if not suggestion_id:
                reason = "select needs a suggestion id"
        elif action is Action.INJECT:
            goal_array = None if goal is None else np.asarray(goal, dtype=float)
            detail = str(None if goal_array is None else np.round(goal_array, 3).tolist())
            if goal_array is None or goal_array.shape != (4,) or not np.all(np.isfinite(goal_array)):
                reason = f"inject needs a finite goal [x, y, z, yaw], got {goal}"
        with self._lock:
            reason = self._refusal(client, vehicle, need_control=True) or reason
            if reason is None:
                self._operators[vehicle].push(action, suggestion_id=suggestion_id if action is Action.SELECT else None, goal=goal_array)
            return self._record(client, vehicle, action.value, reason is None, detail, reason)

    def _refusal(self, client: int, vehicle: str, need_control: bool) -> str | None:
        if vehicle not in self._operators:
            return f"unknown vehicle {vehicle!r}; expected one of {list(self._operators)}"
        if self._token is not None and client not in self._authenticated:
            return "no operator token entered"
        holder = self._controllers.get(vehicle)
        if need_control and holder != client:
            return "take control first" if holder is None else f"vehicle {vehicle!r} is controlled by client {holder}; view-only"
        return None

    def _locked_record(self, client: int, vehicle: str, action: str, accepted: bool, detail: str, reason: str | None) -> ActionRecord:
        with self._lock:
            return self._record(client, vehicle, action, accepted, detail, reason)

    def _record(self, client: int, vehicle: str, action: str, accepted: bool, detail: str, reason: str | None) -> ActionRecord:
        record = ActionRecord(self._t, client, vehicle, action, accepted, detail, reason)
        self._log.append(record)
        if accepted:
            logger.info("console t=%.2f s client %d %s %s %s", record.t, client, vehicle, action, detail)
        else:
            logger.warning("console t=%.2f s client %d %s %s %s refused: %s", record.t, client, vehicle, action, detail, reason)
        return record


