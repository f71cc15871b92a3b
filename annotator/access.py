"""Who may talk to the annotator's server: pages of its own address, holding the token of this launch.

Any web page open in the browser can send a GET or open a websocket to any address, 127.0.0.1 included, so
binding to loopback keeps other machines out but not other pages. The browser labels each such request
with the ``Origin`` of the page that made it and the ``Host`` it dialled; a page cannot forge either. The
rules below are those of local web tools that serve a browser app (Jupyter Server's token, Host and Origin
checks, for instance):

1. ``Host`` names this server: one of the names of the bound address (for a loopback bind ``localhost``,
   ``127.0.0.1``, ``[::1]``; for a wildcard bind also this machine's host name and its addresses; plus the
   names given with ``--allow-host``), any port (an SSH tunnel changes the port). This refuses DNS
   rebinding, where a foreign name resolves to 127.0.0.1.
2. ``Origin``, when present, is the same origin as the ``Host`` dialled: ``http://<Host>``. ``null`` (a
   sandboxed frame, a file:// page) and every other origin are refused. Browsers send ``Origin`` with
   every websocket handshake; a request without one did not come from a web page.
3. The token of this launch (:func:`new_token`), unless the app runs with ``--no-token``: in the query
   (``?token=``), in the cookie ``esuav-annotator-<port>`` (set, HttpOnly and SameSite=Strict, by a page
   load that carried the right token in its query, so the app's own websocket, whose URL has no query, gets
   in), or as ``Authorization: token <token>``.
4. Plain HTTP serves the app's page only (``/``, ``/index.html``); any other path is 404.

:class:`AccessPolicy` decides from the request line and headers alone (plain Python, tested directly);
:func:`start_server` starts a :class:`viser.ViserServer` with that decision in front of viser's own
request handler.

viser 1.1 has no public hook for the opening handshake: its server thread calls
``websockets.asyncio.server.serve(..., process_request=<viser's page server>)``. :func:`start_server`
therefore swaps ``websockets.asyncio.server.serve`` for a wrapper while the ``ViserServer`` is built (under
a lock, restored at once), and the wrapper puts the policy in front of viser's ``process_request``. If viser
ever serves another way, the wrapper is not called and :func:`start_server` stops the server and raises,
so the app never runs unguarded (``tests/test_annotator_access.py`` covers this).
"""

from __future__ import annotations

import contextlib
import errno
import hmac
import http
import http.cookies
import io
import ipaddress
import secrets
import socket
import sys
import threading
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Iterable, Mapping
from urllib.parse import parse_qs, urlsplit

from dataset.errors import EsuavError

APP_PATHS = frozenset({"/", "/index.html"})
LOOPBACK_NAMES = frozenset({"localhost", "127.0.0.1", "::1"})
WILDCARD_HOSTS = frozenset({"", "0.0.0.0", "::"})
COOKIE_PREFIX = "esuav-annotator-"

# headers added to the app's page: never cached, never framed by another site, the token in its URL never
# sent on as a Referer
PAGE_HEADERS = (
    ("Cache-Control", "no-store"),
    ("Referrer-Policy", "no-referrer"),
    ("X-Frame-Options", "DENY"),
    ("Content-Security-Policy", "frame-ancestors 'none'"),
    ("X-Content-Type-Options", "nosniff"),
)


def new_token() -> str:
    """A fresh launch token (32 random bytes, URL-safe base64)."""
    return secrets.token_urlsafe(32)


def split_host(value: str) -> tuple[str, int | None] | None:
    """``Host`` header value -> (lower-case name without brackets, port or None); None if malformed."""
    v = value.strip().lower()
    if not v or any(c.isspace() for c in v) or "/" in v or "@" in v:
        return None
    if v.startswith("["):
        end = v.find("]")
        if end < 0:
            return None
        name, rest = v[1:end], v[end + 1:]
        if rest and not rest.startswith(":"):
            return None
        port_s = rest[1:] if rest else None
    elif v.count(":") == 1:
        name, port_s = v.split(":")
    elif ":" in v:
        return None  # an IPv6 address needs brackets in a Host header
    else:
        name, port_s = v, None
    name = name.rstrip(".")
    if not name:
        return None
    if port_s is None:
        return name, None
    if not port_s.isdigit() or not 0 < int(port_s) < 65536:
        return None
    return name, int(port_s)


def host_names(host: str, extra: Iterable[str] = ()) -> frozenset[str]:
    """The names a browser may dial to reach a server bound to ``host`` (lower case, IPv6 without brackets)."""
    h = host.strip().lower().strip("[]")
    names = {n.strip().lower().strip("[]").rstrip(".") for n in extra if n.strip()}
    if h in WILDCARD_HOSTS:
        names |= LOOPBACK_NAMES
        for n in (socket.gethostname(), socket.getfqdn()):
            names.add(n.lower())
            try:
                names |= {str(ai[4][0]).lower() for ai in socket.getaddrinfo(n, None)}
            except OSError:
                pass
        return frozenset(names)
    names.add(h)
    try:
        loop = h == "localhost" or ipaddress.ip_address(h).is_loopback
    except ValueError:
        loop = False
    if loop:
        names |= LOOPBACK_NAMES
    return frozenset(names)


@dataclass(frozen=True)
class Decision:
    """What to do with one request: ``status`` None lets it through (``set_cookie`` to add to the page).

    ``kind`` names the rule a refusal broke: ``malformed``, ``host``, ``origin``, ``path`` or ``token``.
    """

    status: int | None = None
    kind: str = ""
    reason: str = ""
    set_cookie: str | None = None

    @property
    def allowed(self) -> bool:
        return self.status is None


def _all(headers, key: str) -> list[str]:
    """Every value of header ``key`` (case-insensitive) from a websockets ``Headers``, a dict or (name, value) pairs."""
    if hasattr(headers, "get_all"):
        return list(headers.get_all(key))
    items = headers.items() if isinstance(headers, Mapping) else headers
    return [v for k, v in items if k.lower() == key]


def _cookie(headers, name: str) -> str | None:
    for value in _all(headers, "cookie"):
        jar = http.cookies.SimpleCookie()
        try:
            jar.load(value)
        except http.cookies.CookieError:
            continue
        if name in jar:
            return jar[name].value
    return None


def _origin(value: str) -> tuple[str, int] | None:
    """``Origin`` header -> (name, port) of an http origin; None for ``null``, another scheme or garbage."""
    try:
        u = urlsplit(value.strip())
        port = u.port
    except ValueError:
        return None
    if u.scheme.lower() != "http" or not u.hostname or u.path or u.query or u.username is not None:
        return None
    return u.hostname.lower().rstrip("."), port if port is not None else 80


@dataclass
class AccessPolicy:
    """The rules of this module for one server.

    Args:
        names: host names that reach this server (:func:`host_names`).
        token: the launch token; None: no token is asked for (``--no-token``, a trusted machine).
        on_refuse: called with each refusal and the count of its kind so far; default: the first refusal of
            each kind is printed on stderr.
    """

    names: frozenset[str]
    token: str | None
    on_refuse: Callable[[Decision, int], None] | None = None
    refused: Counter = field(default_factory=Counter)  # kind -> requests refused

    def __post_init__(self) -> None:
        self._lock = threading.Lock()

    def decide(self, path: str, headers, *, websocket: bool) -> Decision:
        """Decision for a request to ``path`` (with its query) with these headers (any mapping or pairs)."""
        hosts = _all(headers, "host")
        if len(hosts) != 1:
            return self._refuse(400, "malformed", "a request needs exactly one Host header")
        hp = split_host(hosts[0])
        if hp is None or hp[0] not in self.names:
            return self._refuse(403, "host", f"Host {hosts[0]!r} is not this server's address")
        dialled = hp[0], hp[1] if hp[1] is not None else 80
        origins = _all(headers, "origin")
        if len(origins) > 1 or (origins and _origin(origins[0]) != dialled):
            return self._refuse(403, "origin", f"a page from origin {origins[0]!r} may not use this server")
        split = urlsplit(path)
        if not websocket and split.path not in APP_PATHS:
            return self._refuse(404, "path", "not found")
        if self.token is None:
            return Decision()
        cookie_name = f"{COOKIE_PREFIX}{dialled[1]}"
        given = parse_qs(split.query).get("token", [])
        auth = [a.split(None, 1)[1].strip() for a in _all(headers, "authorization")
                if a.lower().startswith("token ") and len(a.split(None, 1)) == 2]
        if any(self._match(c) for c in given + auth):
            cookie = None if websocket else f"{cookie_name}={self.token}; Path=/; HttpOnly; SameSite=Strict"
            return Decision(set_cookie=cookie)
        c = _cookie(headers, cookie_name)
        if c is not None and self._match(c):
            return Decision()
        what = "a wrong token" if (given or auth or c is not None) else "no token"
        return self._refuse(403, "token", f"{what}: open the URL that esuav annotate printed (it ends in ?token=...)")

    def _match(self, candidate: str) -> bool:
        return self.token is not None and hmac.compare_digest(candidate.encode(), self.token.encode())

    def _refuse(self, status: int, kind: str, reason: str) -> Decision:
        d = Decision(status=status, kind=kind, reason=reason)
        with self._lock:
            self.refused[kind] += 1
            n = self.refused[kind]
        if self.on_refuse is not None:
            self.on_refuse(d, n)
        elif n == 1:
            print(f"esuav annotate: refused a request ({reason}); later ones of this kind are not reported",
                  file=sys.stderr, flush=True)
        return d

    def guard(self, inner):
        """A websockets ``process_request`` that applies :meth:`decide`, then ``inner`` (viser's page server)."""

        def process_request(connection, request):
            ws = any(v.strip().lower() == "websocket" for v in request.headers.get_all("Upgrade"))
            d = self.decide(request.path, request.headers, websocket=ws)
            if not d.allowed:
                resp = connection.respond(http.HTTPStatus(d.status), d.reason + "\n")
                resp.headers["Connection"] = "close"
                return resp
            if ws:
                return None  # the websocket handshake goes on to viser's handler
            resp = inner(connection, request) if inner is not None else None
            if resp is None:
                return connection.respond(http.HTTPStatus.NOT_FOUND, "not found\n")
            for k, v in PAGE_HEADERS:
                resp.headers[k] = v
            if d.set_cookie is not None:
                resp.headers["Set-Cookie"] = d.set_cookie
            return resp

        return process_request


class PortTaken(EsuavError):
    """The requested port is in use."""


def check_port(host: str, port: int) -> None:
    """Raises a one-line :class:`EsuavError` if ``port`` on ``host`` cannot be bound (taken, not allowed)."""
    if port == 0:
        return
    if not 0 < port < 65536:
        raise EsuavError(f"--port {port} is not a TCP port (1-65535, or 0 for any free one)")
    try:
        infos = socket.getaddrinfo(host or None, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except OSError as e:
        raise EsuavError(f"cannot listen on {host!r}: {e.strerror or e}") from None
    for family, kind, proto, _, addr in infos:
        with socket.socket(family, kind, proto) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's create_server does
            try:
                s.bind(addr)
            except OSError as e:
                if e.errno == errno.EADDRINUSE:
                    raise PortTaken(_taken(host, port)) from None
                raise EsuavError(f"cannot listen on {host}:{port} ({e.strerror or e})") from None


def _taken(host: str, port: int) -> str:
    return (f"port {port} on {host} is already in use (another annotator, or another program): pass another "
            f"--port, or --port 0 for any free one")


_install_lock = threading.Lock()


def start_server(*, host: str, port: int, label: str, policy: AccessPolicy):
    """A running :class:`viser.ViserServer` on exactly ``host:port`` (0: any free port) behind ``policy``.

    Raises:
        PortTaken: the port is in use (viser would silently take the next free one).
        EsuavError: the address cannot be bound.
        RuntimeError: the installed viser does not serve through ``websockets.asyncio.server.serve``, so the
            access checks could not be put in front of it (the server is stopped first).
    """
    import viser
    import websockets.asyncio.server as ws_server

    check_port(host, port)
    real = ws_server.serve
    guarded_ports: list[int] = []

    def serve(handler, *args, process_request=None, **kwargs):
        guarded_ports.append(args[1] if len(args) > 1 else kwargs.get("port"))
        return real(handler, *args, process_request=policy.guard(process_request), **kwargs)

    with _install_lock:
        ws_server.serve = serve
        try:
            # viser prints its address without the token (a URL that would only get a 403): the caller prints
            # the URL to open (:func:`app_url`)
            with contextlib.redirect_stdout(io.StringIO()):
                server = viser.ViserServer(host=host, port=port, label=label, verbose=False)
        finally:
            ws_server.serve = real
    # viser's share button opens a public tunnel through share.viser.studio: no network at run time (the
    # app also hides the button; this refuses a request sent anyway)
    server.request_share_url = _no_share_url
    if not guarded_ports:
        server.stop()
        raise RuntimeError(f"viser {viser.__version__} no longer serves through websockets.asyncio.server.serve: "
                           f"the annotator's access checks (annotator/access.py) cannot be installed")
    if port != 0 and server.get_port() != port:  # lost a race for the port after check_port
        server.stop()
        raise PortTaken(_taken(host, port))
    return server


def _no_share_url(verbose: bool = True) -> None:
    return None


def app_url(host: str, port: int, token: str | None) -> str:
    """The URL to open: the bound address (this machine's name for a wildcard bind) with the token."""
    h = host.strip()
    if h in WILDCARD_HOSTS:
        h = socket.gethostname()
    elif ":" in h and not h.startswith("["):
        h = f"[{h}]"
    return f"http://{h}:{port}/" + ("" if token is None else f"?token={token}")
