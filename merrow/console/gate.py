"""The console's door: every HTTP request and websocket handshake is checked here before viser sees it.

:class:`RequestGate` is a ``process_request`` / ``process_response`` pair for a ``websockets``
server (the library viser serves its page and websocket with). In order, it refuses a request
whose ``Host`` is not one of the console's names or whose ``Origin`` is foreign
(:class:`~merrow.console.origins.OriginPolicy`), exchanges a right ``?token=`` for a session
cookie (rate-limited per client address by :class:`~merrow.console.access.TokenGuard`), and
without the cookie serves a small token form instead of the page and refuses the websocket,
unless the view is public. Nothing here knows about viser.
"""

from __future__ import annotations

import hmac
import html
import http
import logging
import secrets
from http.cookies import CookieError, SimpleCookie
from urllib.parse import parse_qsl, urlencode, urlsplit

from websockets.asyncio.server import ServerConnection
from websockets.datastructures import Headers
from websockets.http11 import Request, Response

from merrow.console.access import ConsoleAccess
from merrow.console.origins import OriginPolicy

logger = logging.getLogger(__name__)

_SECURITY_HEADERS = {
    # No framing by other pages (clickjacking the console's buttons) and no token in Referer.
    "Content-Security-Policy": "frame-ancestors 'none'",
    "X-Frame-Options": "DENY",
    "Referrer-Policy": "no-referrer",
    "X-Content-Type-Options": "nosniff",
}

_FORM = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>merrow operator console</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>body{{font-family:sans-serif;background:#1a1b1e;color:#ddd;display:flex;justify-content:center;margin-top:15vh}}
form{{display:flex;flex-direction:column;gap:.8em;min-width:22em}}input,button{{font-size:1.1em;padding:.4em}}
.msg{{color:#f66}}</style></head>
<body><form method="get" action="/"><h2>merrow operator console</h2>
<label for="token">Operator token (printed with the console's URL)</label>
<input id="token" name="token" type="password" autocomplete="current-password" autofocus required>
<button type="submit">Open the console</button><p class="msg">{message}</p></form></body></html>
"""


class RequestGate:
    """Checks Host, Origin and the operator token of every request to the console.

    Args:
        policy: Accepted ``Host`` and ``Origin`` headers.
        access: Holds the token guard (rate limits) and the view settings.
        cookie_name: Name of the session cookie (one per console port).
    """

    def __init__(self, policy: OriginPolicy, access: ConsoleAccess, cookie_name: str) -> None:
        if access.guard is None:
            raise ValueError("access: the request gate needs a ConsoleAccess with a token")
        self.policy = policy
        self.access = access
        self.guard = access.guard
        self.public_view = access.settings.public_view
        self.cookie_name = cookie_name
        self._session = secrets.token_urlsafe(32)
        self.refused = 0
        """How many requests were refused so far (any reason)."""

    def has_session(self, request: Request) -> bool:
        """Whether the request presents the console's session cookie or the right token (not counted as a try)."""
        cookie = self._cookie(request)
        if cookie is not None and hmac.compare_digest(cookie.encode(), self._session.encode()):
            return True
        token = dict(parse_qsl(urlsplit(request.path).query)).get("token")
        return token is not None and self.guard.matches(token)

    def process_request(self, connection: ServerConnection, request: Request) -> Response | None:
        """The response refusing ``request`` (or a token form, or a redirect), or None to let viser serve it."""
        websocket = any(value.lower() == "websocket" for value in request.headers.get_all("Upgrade"))
        address = _address(connection)
        what = "websocket" if websocket else f"GET {urlsplit(request.path).path}"
        hosts, origins = request.headers.get_all("Host"), request.headers.get_all("Origin")
        refusal: str | None
        if len(hosts) != 1 or len(origins) > 1:
            refusal = f"{len(hosts)} Host and {len(origins)} Origin headers; expected one Host and at most one Origin"
        else:
            refusal = self.policy.refusal(hosts[0], origins[0] if origins else None, websocket)
        if refusal is not None:
            return self._refuse(http.HTTPStatus.FORBIDDEN, f"{what} from {address} refused: {refusal}", "Forbidden")
        parts = urlsplit(request.path)
        query = parse_qsl(parts.query, keep_blank_values=True)
        tokens = [value for key, value in query if key == "token"]
        if tokens:
            # A page elsewhere could send token guesses from the operator's own browser (a plain
            # GET carries no Origin) and lock the operator's address out: browsers mark them.
            sites = [v.lower() for v in request.headers.get_all("Sec-Fetch-Site")]
            if any(site not in ("same-origin", "none") for site in sites):
                return self._refuse(
                    http.HTTPStatus.FORBIDDEN,
                    f"{what} from {address} refused: a token sent from another site",
                    "Forbidden",
                )
            check = self.guard.check(address, tokens[-1])
            if not check.ok:
                status = http.HTTPStatus.UNAUTHORIZED if check.checked else http.HTTPStatus.TOO_MANY_REQUESTS
                response = self._refuse(
                    status, f"{what} from {address} refused: {check.reason}", check.reason or "", form=not websocket
                )
                response.headers["Retry-After"] = str(max(1, round(check.retry_after)))
                return response
            if not websocket:
                # Trade the token for the session cookie and take it out of the address bar.
                rest = urlencode([(k, v) for k, v in query if k != "token"])
                response = _response(http.HTTPStatus.SEE_OTHER, b"")
                response.headers["Location"] = "/" + (f"?{rest}" if rest else "")  # never elsewhere (//host)
                secure = (
                    "; Secure" if "https" in [v.lower() for v in request.headers.get_all("X-Forwarded-Proto")] else ""
                )
                response.headers["Set-Cookie"] = (
                    f"{self.cookie_name}={self._session}; Path=/; HttpOnly; SameSite=Strict{secure}"
                )
                response.headers["Cache-Control"] = "no-store"
                logger.info("console: %s opened the console with the token", address)
                return response
            return None
        if self.public_view or self.has_session(request):
            return None
        if websocket:
            return self._refuse(
                http.HTTPStatus.UNAUTHORIZED, f"websocket from {address} refused: no operator token", "Unauthorized"
            )
        return self._refuse(http.HTTPStatus.UNAUTHORIZED, "", "", form=True)

    def process_response(self, connection: ServerConnection, request: Request, response: Response) -> Response | None:
        """Adds the security headers to every HTTP response (not to the websocket's 101)."""
        if response.status_code != http.HTTPStatus.SWITCHING_PROTOCOLS:
            for key, value in _SECURITY_HEADERS.items():
                if key not in response.headers:
                    response.headers[key] = value
        return None

    def _refuse(self, status: http.HTTPStatus, log: str, message: str, form: bool = False) -> Response:
        if log:
            self.refused += 1
            logger.warning("console: %s", log)
        if form:
            body = _FORM.format(message=html.escape(message)).encode()
            response = _response(status, body, "text/html; charset=utf-8")
        else:
            response = _response(status, f"{status.phrase}: {message}\n".encode(), "text/plain; charset=utf-8")
        response.headers["Cache-Control"] = "no-store"
        return response

    def _cookie(self, request: Request) -> str | None:
        for header in request.headers.get_all("Cookie"):
            try:
                jar = SimpleCookie(header)
            except CookieError:
                continue
            if self.cookie_name in jar:
                return jar[self.cookie_name].value
        return None


def _address(connection: ServerConnection) -> str:
    try:
        return str(connection.remote_address[0])
    except (AttributeError, IndexError, TypeError):
        return "unknown"


def _response(status: http.HTTPStatus, body: bytes, content_type: str | None = None) -> Response:
    headers = Headers()
    if content_type is not None:
        headers["Content-Type"] = content_type
    headers["Content-Length"] = str(len(body))
    return Response(status.value, status.phrase, headers, body)
