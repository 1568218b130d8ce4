"""Who may open the app's websocket: pages served by the app itself, plus a token beyond loopback.

Browsers let any web page open ``ws://127.0.0.1:8080``, so without a check every page the user visits
could drive the studio. The handshake's Origin must be the app's own address (a loopback name when
serving on loopback; the served host, or on 0.0.0.0 an IP address or this machine's name) unless
``--allow-origin`` names it; a request without an Origin (not a browser) passes that check. Served beyond loopback, every request also needs the
token printed at start, from ``?token=`` in the URL or the cookie the first page sets.

viser 1.1 offers no handshake hook, so ``guard`` wraps ``websockets.asyncio.server.serve`` only while
the ViserServer binds its socket, putting ``Access.check`` in front of viser's own ``process_request``
(which serves the client files).
"""

from __future__ import annotations

import contextlib
import hmac
import http
import ipaddress
import secrets
import socket
import urllib.parse
from dataclasses import dataclass, field
from typing import Iterator

import websockets.asyncio.server
from websockets.asyncio.server import ServerConnection
from websockets.http11 import Request, Response

COOKIE = "dgform_token"
WILDCARD_HOSTS = ("0.0.0.0", "::", "")


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host.strip("[]"))
        return True
    except ValueError:
        return False


def normalise_origin(origin: str) -> str:
    """``scheme://host:port`` in lower case with the default port made explicit."""
    u = urllib.parse.urlsplit(origin.strip().lower())
    port = u.port or {"http": 80, "https": 443}.get(u.scheme, 0)
    return f"{u.scheme}://{u.hostname}:{port}"


@dataclass
class Access:
    host: str
    """The host the server binds."""
    allowed_origins: tuple[str, ...] = ()
    """Extra origins (``--allow-origin``), e.g. ``http://lab-pc:8080``."""
    token: str | None = None
    """Required on every request when set (``None``: no authentication)."""
    _allowed: frozenset[str] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._allowed = frozenset(normalise_origin(o) for o in self.allowed_origins)

    @classmethod
    def for_host(cls, host: str, allowed_origins: tuple[str, ...] = (), auth: bool = True) -> "Access":
        """Loopback needs no token; any other host gets a fresh one unless ``auth`` is off."""
        token = secrets.token_urlsafe(18) if auth and not is_loopback(host) else None
        return cls(host, tuple(allowed_origins), token)

    def origin_ok(self, origin: str | None, port: int) -> bool:
        if origin is None:
            return True  # not a browser: the threat is web pages, which always send an Origin
        try:
            norm = normalise_origin(origin)
            u = urllib.parse.urlsplit(norm)
        except ValueError:
            return False
        if norm in self._allowed:
            return True
        if u.scheme not in ("http", "https") or u.port != port:
            return False
        if is_loopback(self.host):
            return is_loopback(u.hostname or "")
        if self.host in WILDCARD_HOSTS:
            # any address of this machine, by IP or its own name: a page on a foreign domain that
            # resolves here (DNS rebinding) has neither
            return is_ip(u.hostname or "") or u.hostname in ("localhost", socket.gethostname().lower())
        return u.hostname == self.host.lower()

    def token_in(self, request: Request) -> str | None:
        """The token the request carries (query parameter or cookie), if any."""
        query = urllib.parse.parse_qs(urllib.parse.urlsplit(request.path).query)
        if query.get("token"):
            return query["token"][0]
        for part in request.headers.get("Cookie", "").split(";"):
            name, _, value = part.strip().partition("=")
            if name == COOKIE:
                return value
        return None

    def check(self, connection: ServerConnection, request: Request) -> Response | None:
        """A refusal response, or None to let the request through."""
        if request.headers.get("Upgrade", "").lower() == "websocket":
            if not self.origin_ok(request.headers.get("Origin"), connection.local_address[1]):
                return connection.respond(http.HTTPStatus.FORBIDDEN, "Cross-origin websocket refused.\n")
        if self.token is not None:
            given = self.token_in(request)
            if given is None or not hmac.compare_digest(given.encode(), self.token.encode()):
                return connection.respond(http.HTTPStatus.UNAUTHORIZED,
                                          "Open the URL with ?token=... that dgform serve printed.\n")
        return None

    def wrap(self, inner):
        """``process_request`` running ``check`` first, then ``inner``; a page opened with the right
        ``?token=`` sets the cookie its websocket and assets then carry."""

        def process_request(connection: ServerConnection, request: Request) -> Response | None:
            refusal = self.check(connection, request)
            if refusal is not None:
                return refusal
            response = inner(connection, request) if inner is not None else None
            if response is not None and self.token is not None and "token=" in request.path:
                response.headers["Set-Cookie"] = f"{COOKIE}={self.token}; HttpOnly; SameSite=Strict; Path=/"
            return response

        return process_request


@contextlib.contextmanager
def guard(access: Access) -> Iterator[None]:
    """While active, websockets servers started in this process check ``access`` on every request."""
    serve = websockets.asyncio.server.serve

    def guarded_serve(*args, process_request=None, **kwargs):
        return serve(*args, process_request=access.wrap(process_request), **kwargs)

    websockets.asyncio.server.serve = guarded_serve
    try:
        yield
    finally:
        websockets.asyncio.server.serve = serve
