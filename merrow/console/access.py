"""Who may see and command the vehicles from the console: token, origin, rate limits, one controller per vehicle.

Security model: every console has an operator token (given through ``MERROW_CONSOLE_TOKEN`` or a
token file, otherwise generated at start and printed once as part of the page URL). Browsers
present it once (``/?token=...``) and get a session cookie; the page, the websocket and so the
scene, map, poses and suggestions go only to clients holding it, unless the view is public
(:attr:`AccessSettings.public_view`: viewing without the token, commanding still needs it).
Every request's ``Host`` must be one of the console's own names (DNS rebinding) and its
``Origin``, when present, the console's own origin: a foreign web page cannot act through the
operator's browser. Wrong tokens are logged and slowed down per client address, then locked out.
Nothing here knows about viser, so it is testable without a browser.
"""

from __future__ import annotations

import hmac
import logging
import os
import secrets
import stat
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from urllib.parse import urlsplit

import numpy as np
from numpy.typing import ArrayLike

from merrow import checks
from merrow.planner.operators import Action, QueueOperator

logger = logging.getLogger(__name__)

TOKEN_ENV = "MERROW_CONSOLE_TOKEN"
"""Environment variable read for the operator token when no token file is given."""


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
    """The console refuses to start with an unsafe setting (e.g. a token file others can read)."""


def generate_token() -> str:
    """A new random operator token (URL-safe, 256 bits)."""
    return secrets.token_urlsafe(32)


def read_token_file(path: str | os.PathLike[str]) -> str:
    """The operator token stored in ``path`` (surrounding whitespace stripped).

    Raises:
        ConsoleSecurityError: when the file is missing, not a regular file, readable or writable
            by group or others (``chmod 600`` it), or empty.
    """
    name = str(path)
    try:
        # No symlinks (one could be swapped), no blocking on a FIFO; the checks below use this very file.
        fd = os.open(name, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise ConsoleSecurityError(f"{name}: cannot open the token file ({exc.strerror})") from None
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        os.close(fd)
        raise ConsoleSecurityError(f"{name}: the token file is not a regular file")
    with os.fdopen(fd, "rb") as file:
        if info.st_mode & 0o077:
            raise ConsoleSecurityError(
                f"{name}: the token file is open to group or others (mode {stat.S_IMODE(info.st_mode):03o}); "
                f"run `chmod 600 {name}`"
            )
        data = file.read(4097)
    if len(data) > 4096:
        raise ConsoleSecurityError(f"{name}: the token file is larger than 4 KiB; expected one token")
    try:
        token = data.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise ConsoleSecurityError(f"{name}: the token file is not UTF-8 text") from None
    if not token or any(c.isspace() for c in token):
        got = "nothing" if not token else "spaces"
        raise ConsoleSecurityError(f"{name}: expected one token without spaces, got {got}")
    return token


def load_token(
    token_file: str | os.PathLike[str] | None = None, environ: Mapping[str, str] | None = None
) -> tuple[str, str]:
    """The operator token and where it came from: the token file if given, else ``MERROW_CONSOLE_TOKEN``, else new.

    Returns:
        ``(token, source)`` with source ``"file"``, ``"environment"`` or ``"generated"``.
    """
    if token_file is not None:
        return read_token_file(token_file), "file"
    env = os.environ if environ is None else environ
    value = env.get(TOKEN_ENV, "").strip()
    if value:
        return value, "environment"
    return generate_token(), "generated"


@dataclass(frozen=True, kw_only=True)
class AccessSettings:
    """Who may see the console and how hard wrong tokens are slowed down.

    Attributes:
        public_view: Serve the page, scene, map, poses and suggestions to clients without the
            token (view-only); commanding still needs it.
        origins: Further origins the page is reached under, e.g. ``https://console.example.org``
            behind a TLS reverse proxy; each one's host (with its port, if any) is accepted as a
            ``Host`` too. The served address and, on loopback, its aliases are always accepted.
        first_delay: Wait imposed after the first wrong token from a client address (s); it
            doubles with every further wrong token in a row.
        max_delay: Longest wait between two tries from one client address (s).
        lockout_after: Wrong tokens in a row from one client address that lock it out.
        lockout_seconds: How long a locked-out address is refused without checking (s).
    """

    public_view: bool = False
    origins: tuple[str, ...] = ()
    first_delay: float = 0.5
    max_delay: float = 30.0
    lockout_after: int = 25
    lockout_seconds: float = 900.0

    def __post_init__(self) -> None:
        checks.finite(self)
        checks.positive(self, "first_delay", "max_delay", "lockout_seconds")
        checks.require(
            self.max_delay >= self.first_delay,
            "max_delay",
            f"expected >= first_delay ({self.first_delay} s), got {self.max_delay}",
        )
        checks.require(
            isinstance(self.lockout_after, int) and self.lockout_after >= 1,
            "lockout_after",
            f"expected an integer >= 1, got {self.lockout_after!r}",
        )
        checks.require(
            isinstance(self.origins, tuple), "origins", f"expected a tuple of URLs, got {type(self.origins).__name__}"
        )
        for origin in self.origins:
            parts = urlsplit(origin) if isinstance(origin, str) else None
            checks.require(
                parts is not None
                and parts.scheme in ("http", "https")
                and bool(parts.hostname)
                and parts.path in ("", "/")
                and not parts.query
                and not parts.username,
                "origins",
                f"expected origins like https://console.example.org (scheme and host, no path), got {origin!r}",
            )


@dataclass(frozen=True)
class TokenCheck:
    """The outcome of one token try.

    Attributes:
        ok: The token was right.
        retry_after: Seconds before the next try from this address is checked at all (0 when ok).
        reason: Why it was refused (None when ok).
        checked: Whether the token was compared at all (False: refused unchecked, too early).
    """

    ok: bool
    retry_after: float = 0.0
    reason: str | None = None
    checked: bool = True

    def __bool__(self) -> bool:
        return self.ok


class TokenGuard:
    """Checks tokens and slows down wrong ones per client address.

    After ``n`` wrong tokens in a row from one address its next try is only checked
    ``min(first_delay * 2**(n-1), max_delay)`` seconds after the last one; tries before that
    are refused unchecked. ``lockout_after`` wrong tokens in a row lock the address out for
    ``lockout_seconds``, after which it starts afresh. A right token resets the address.
    Thread-safe.

    Args:
        token: The operator token.
        settings: Delays and lockout.
        clock: Monotonic time source (s); injectable for tests.
    """

    _MAX_TRACKED = 4096

    def __init__(
        self, token: str, settings: AccessSettings = AccessSettings(), clock: Callable[[], float] = time.monotonic
    ) -> None:
        if not isinstance(token, str) or not token:
            raise ValueError("token: expected a non-empty string")
        self._token = token.encode()
        self.settings = settings
        self._clock = clock
        self._lock = threading.Lock()
        self._failures: dict[str, tuple[int, float]] = {}  # address -> (wrong in a row, time of the last)

    def delay(self, failures: int) -> float:
        """Wait (s) imposed after ``failures`` wrong tokens in a row."""
        if failures <= 0:
            return 0.0
        if failures >= self.settings.lockout_after:
            return self.settings.lockout_seconds
        return min(self.settings.first_delay * 2.0 ** min(failures - 1, 60), self.settings.max_delay)

    def retry_after(self, address: str) -> float:
        """Seconds before a try from ``address`` is checked (0: now)."""
        with self._lock:
            return self._retry_after(address, self._clock())

    def _retry_after(self, address: str, now: float) -> float:
        count, last = self._failures.get(address, (0, 0.0))
        wait = last + self.delay(count) - now
        if count >= self.settings.lockout_after and wait <= 0:
            del self._failures[address]  # the lockout is over: start afresh
            return 0.0
        return max(wait, 0.0)

    def matches(self, candidate: str) -> bool:
        """Constant-time comparison with the token, without counting a try (for already admitted requests)."""
        return hmac.compare_digest(candidate.encode(), self._token)

    def check(self, address: str, candidate: str) -> TokenCheck:
        """Check one token try from ``address``; wrong ones and early ones are logged."""
        with self._lock:
            now = self._clock()
            wait = self._retry_after(address, now)
            count = self._failures.get(address, (0, 0.0))[0]
            if wait > 0:
                if count >= self.settings.lockout_after:
                    reason = f"locked out after {count} wrong tokens"
                else:
                    reason = f"too many wrong tokens ({count} in a row)"
                logger.warning(
                    "console: token try from %s refused unchecked: %s; retry in %.1f s", address, reason, wait
                )
                return TokenCheck(False, wait, f"{reason}; retry in {wait:.1f} s", checked=False)
            if hmac.compare_digest(candidate.encode(), self._token):
                self._failures.pop(address, None)
                return TokenCheck(True)
            count += 1
            self._prune(now)
            self._failures[address] = (count, now)
            wait = self.delay(count)
            if count >= self.settings.lockout_after:
                logger.error("console: %d wrong tokens in a row from %s; locked out for %.0f s", count, address, wait)
            else:
                logger.warning(
                    "console: wrong token from %s (%d in a row); next try checked in %.1f s", address, count, wait
                )
            return TokenCheck(False, wait, f"wrong token ({count} in a row); retry in {wait:.1f} s")

    def failures(self, address: str) -> int:
        """Wrong tokens in a row from ``address`` (0 after a lockout has expired)."""
        with self._lock:
            self._retry_after(address, self._clock())
            return self._failures.get(address, (0, 0.0))[0]

    def _prune(self, now: float) -> None:
        if len(self._failures) < self._MAX_TRACKED:
            return
        for address in [a for a, (c, last) in self._failures.items() if last + self.delay(c) <= now]:
            del self._failures[address]
        while len(self._failures) >= self._MAX_TRACKED:  # all still waiting: forget the oldest
            del self._failures[min(self._failures, key=lambda a: self._failures[a][1])]


class ConsoleAccess:
    """Who may command which vehicle: token check, one controller per vehicle, the action log.

    Thread-safe; knows nothing about viser, so it is testable without a browser.

    Args:
        operators: Vehicle name -> the queue its mission polls.
        token: Operator token; None means every client is trusted (for tests and code only:
            :class:`~merrow.console.server.OperatorConsole` always has one).
        settings: Rate limits of wrong tokens (and the view settings the server reads).
        clock: Monotonic time source for the rate limits (s).
    """

    def __init__(
        self,
        operators: dict[str, QueueOperator],
        token: str | None = None,
        settings: AccessSettings = AccessSettings(),
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not operators:
            raise ValueError("operators: expected at least one vehicle name -> QueueOperator")
        for name, operator in operators.items():
            if not isinstance(operator, QueueOperator):
                raise TypeError(f"operators[{name!r}]: expected a QueueOperator, got {type(operator).__name__}")
        if token is not None and not token:
            raise ValueError("token: expected a non-empty string or None")
        self._operators = dict(operators)
        self._token = token
        self.settings = settings
        self.guard = TokenGuard(token, settings, clock) if token is not None else None
        """Checks and rate-limits token tries (None without a token)."""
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

    def unlock(self, client: int, token: str, address: str = "local") -> TokenCheck:
        """Check a token entered by ``client`` (from ``address``, for the rate limit); logged either way."""
        check = TokenCheck(True) if self.guard is None else self.guard.check(address, token)
        with self._lock:
            if check.ok:
                self._authenticated.add(client)
            self._record(client, "*", "unlock", check.ok, address, check.reason)
        return check

    def authenticate(self, client: int, address: str = "local") -> None:
        """Trust ``client``: it presented the token when it connected (session cookie)."""
        with self._lock:
            self._authenticated.add(client)
        logger.info("console: client %d from %s connected with the session of a token", client, address)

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

    def command(
        self,
        client: int,
        vehicle: str,
        action: Action | str,
        *,
        suggestion_id: str | None = None,
        goal: ArrayLike | None = None,
    ) -> ActionRecord:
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
            return self._locked_record(
                client, vehicle, str(action), False, "", f"unknown action; expected one of {[a.value for a in Action]}"
            )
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
                reason = f"inject needs a finite goal [x, y, z, yaw], got {str(goal)}"
        with self._lock:
            reason = self._refusal(client, vehicle, need_control=True) or reason
            if reason is None:
                self._operators[vehicle].push(
                    action, suggestion_id=suggestion_id if action is Action.SELECT else None, goal=goal_array
                )
            return self._record(client, vehicle, action.value, reason is None, detail, reason)

    def _refusal(self, client: int, vehicle: str, need_control: bool) -> str | None:
        if vehicle not in self._operators:
            return f"unknown vehicle {vehicle!r}; expected one of {list(self._operators)}"
        if self._token is not None and client not in self._authenticated:
            return "no operator token entered"
        holder = self._controllers.get(vehicle)
        if need_control and holder != client:
            return (
                "take control first"
                if holder is None
                else f"vehicle {vehicle!r} is controlled by client {holder}; view-only"
            )
        return None

    def _locked_record(
        self, client: int, vehicle: str, action: str, accepted: bool, detail: str, reason: str | None
    ) -> ActionRecord:
        with self._lock:
            return self._record(client, vehicle, action, accepted, detail, reason)

    def _record(
        self, client: int, vehicle: str, action: str, accepted: bool, detail: str, reason: str | None
    ) -> ActionRecord:
        record = ActionRecord(self._t, client, vehicle, action, accepted, detail, reason)
        self._log.append(record)
        if accepted:
            logger.info("console t=%.2f s client %d %s %s %s", record.t, client, vehicle, action, detail)
        else:
            logger.warning(
                "console t=%.2f s client %d %s %s %s refused: %s", record.t, client, vehicle, action, detail, reason
            )
        return record
