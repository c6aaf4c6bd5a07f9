"""Which ``Host`` and ``Origin`` a console request may carry: its own names and origin only.

A foreign web page must not act through the operator's browser (``Origin``), nor reach the
console under a name of its own (DNS rebinding, ``Host``).
"""

from __future__ import annotations

import ipaddress
import socket
from collections.abc import Iterable
from urllib.parse import urlsplit

__all__ = ["OriginPolicy", "is_loopback"]

_LOOPBACK_NAMES = {"localhost", "localhost.localdomain", "ip6-localhost"}
_LOOPBACK_ALIASES = ("127.0.0.1", "localhost", "[::1]")
_WILDCARD_HOSTS = {"", "0.0.0.0", "::"}


def is_loopback(host: str) -> bool:
    """Whether ``host`` only accepts connections from this machine."""
    if host.lower() in _LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _split_netloc(netloc: str) -> tuple[str, int | None] | None:
    """``(lowercase host without brackets or trailing dot, port or None)``; None when malformed."""
    try:
        parts = urlsplit(f"//{netloc}")
        port = parts.port
    except ValueError:
        return None
    host = parts.hostname
    if not host or parts.username is not None or parts.path or parts.query or parts.fragment:
        return None
    return host.rstrip(".").lower(), port


def _bracket(host: str) -> str:
    return f"[{host}]" if ":" in host else host


class OriginPolicy:
    """Which ``Host`` and ``Origin`` headers a request to the console may carry.

    A ``Host`` must name the console as served (``host:port``; on loopback also ``127.0.0.1``,
    ``localhost`` and ``[::1]``; on a wildcard bind the machine's names and any IP address) or
    one of the configured origins. An ``Origin`` must be ``http://`` plus such a host, or one of
    the configured origins exactly.

    Args:
        host: Interface the console is bound to.
        port: Its TCP port.
        origins: Further origins (e.g. a TLS reverse proxy's ``https://console.example.org``).
    """

    def __init__(self, host: str, port: int, origins: Iterable[str] = ()) -> None:
        self.port = int(port)
        self.wildcard = host in _WILDCARD_HOSTS
        names = {host.strip("[]").rstrip(".").lower()} if not self.wildcard else set()
        if self.wildcard:
            names |= {socket.gethostname().lower(), socket.getfqdn().lower()}
        if self.wildcard or is_loopback(host):
            names |= {a.strip("[]") for a in _LOOPBACK_ALIASES}
        self.names = frozenset(n for n in names if n)
        self.origins = frozenset(o.rstrip("/").lower() for o in origins)
        self._origin_netlocs = frozenset(urlsplit(o).netloc for o in self.origins)

    @property
    def served_origin(self) -> str:
        """The origin of the page as served, e.g. ``http://127.0.0.1:8080``."""
        name = "127.0.0.1" if "127.0.0.1" in self.names else sorted(self.names)[0]
        return f"http://{_bracket(name)}:{self.port}"

    def host_allowed(self, value: str | None) -> bool:
        """Whether a ``Host`` header names this console (refuses DNS-rebinding names)."""
        if not value:
            return False
        value = value.strip().lower()
        if value in self._origin_netlocs:
            return True
        split = _split_netloc(value)
        if split is None:
            return False
        name, port = split
        if port != self.port and not (port is None and self.port == 80):
            return False
        if name in self.names:
            return True
        if self.wildcard:
            try:
                ipaddress.ip_address(name)
            except ValueError:
                return False
            return True  # an address literal cannot be rebound
        return False

    def origin_allowed(self, value: str | None) -> bool:
        """Whether an ``Origin`` header is the console's own origin."""
        if not value:
            return False
        value = value.strip().lower().rstrip("/")
        if value in self.origins:
            return True
        if not value.startswith("http://"):
            return False
        netloc = value[len("http://") :]
        return netloc not in self._origin_netlocs and self.host_allowed(netloc)

    def refusal(self, host: str | None, origin: str | None, websocket: bool) -> str | None:
        """Why a request with these headers is refused, or None when it may go on.

        A websocket must carry an ``Origin`` (browsers always send one); a plain page request
        may omit it (navigations do) but not carry a foreign one.
        """
        if not self.host_allowed(host):
            return f"Host {host!r} is not a name of this console"
        if origin is None:
            return "a websocket without an Origin header" if websocket else None
        if not self.origin_allowed(origin):
            return f"Origin {origin!r} is not this console's origin"
        return None
