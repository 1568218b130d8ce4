"""Who may open the app's websocket: pages served by the app itself, plus a token beyond loopback.

Browsers let any web page open ``ws://127.0.0.1:8080``, so without a check every page the user visits
could drive the studio. Every HTTP request's Host must name this server (a loopback name when serving
on loopback; the served host; on 0.0.0.0 one of this machine's own addresses or its name; or a host
``--allow-origin`` names), so a page on a foreign domain that resolves here (DNS rebinding) is not
even served the app's files. The handshake's Origin must be such an address too, with the server's
port, unless ``--allow-origin`` names it; a request without an Origin (not a browser) passes that
check. Served beyond loopback, every request also needs the token printed at start, from
``?token=`` in the URL or the cookie the first page sets.

viser 1.1 offers no handshake hook: ``app.main`` makes its server inside
``app.viser_compat.requests_checked(access.wrap)``, which puts ``Access.check`` in front of viser's
own ``process_request`` (which serves the client files).
"""

from __future__ import annotations

import hmac
import http
import ipaddress
import secrets
import socket
import urllib.parse
from dataclasses import dataclass, field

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


def is_own_address(host: str) -> bool:
    """Whether ``host`` is an IP address of this machine: one a socket can bind (no interface list
    needed; a foreign address fails with EADDRNOTAVAIL)."""
    try:
        ip = ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        return False
    if ip.is_multicast:
        return False
    with socket.socket(socket.AF_INET6 if ip.version == 6 else socket.AF_INET) as s:
        try:
            s.bind((str(ip), 0))
        except OSError:
            return False
    return True


def normalise_origin(origin: str) -> str:
    """``scheme://host:port`` in lower case with the default port made explicit (IPv6 in brackets)."""
    u = urllib.parse.urlsplit(origin.strip().lower())
    port = u.port or {"http": 80, "https": 443}.get(u.scheme, 0)
    host = u.hostname or ""
    return f"{u.scheme}://{f'[{host}]' if ':' in host else host}:{port}"


@dataclass
class Access:
    host: str
    """The host the server binds."""
    allowed_origins: tuple[str, ...] = ()
    """Extra origins (``--allow-origin``), e.g. ``http://lab-pc:8080``."""
    token: str | None = None
    """Required on every request when set (``None``: no authentication)."""
    _allowed: frozenset[str] = field(init=False, repr=False)
    _allowed_hosts: frozenset[str] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._allowed = frozenset(normalise_origin(o) for o in self.allowed_origins)
        self._allowed_hosts = frozenset(urllib.parse.urlsplit(o).hostname or "" for o in self._allowed)

    @classmethod
    def for_host(cls, host: str, allowed_origins: tuple[str, ...] = (), auth: bool = True) -> "Access":
        """Loopback needs no token; any other host gets a fresh one unless ``auth`` is off."""
        token = secrets.token_urlsafe(18) if auth and not is_loopback(host) else None
        return cls(host, tuple(allowed_origins), token)

    def serves(self, hostname: str) -> bool:
        """Whether a request's Host (or a page's Origin) names this server: see the module docstring."""
        hostname = hostname.lower().strip("[]")
        if hostname in self._allowed_hosts:
            return True
        if is_loopback(self.host):
            return is_loopback(hostname)
        if self.host in WILDCARD_HOSTS:
            return hostname in ("localhost", socket.gethostname().lower()) or is_own_address(hostname)
        return hostname == self.host.lower().strip("[]")

    def host_ok(self, host: str | None) -> bool:
        try:
            return host is not None and self.serves(urllib.parse.urlsplit(f"//{host}").hostname or "")
        except ValueError:  # a malformed Host header
            return False

    def origin_ok(self, origin: str | None, port: int) -> bool:
        if origin is None:
            return True  # not a browser: the threat is web pages, which always send an Origin
        try:
            norm = normalise_origin(origin)
            u = urllib.parse.urlsplit(norm)
            if norm in self._allowed:
                return True
            return u.scheme in ("http", "https") and u.port == port and self.serves(u.hostname or "")
        except ValueError:
            return False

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
        if not self.host_ok(request.headers.get("Host")):
            return connection.respond(http.HTTPStatus.MISDIRECTED_REQUEST,
                                      "This server does not serve that host name.\n")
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

