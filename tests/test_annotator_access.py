"""The annotator's server answers only pages of its own address that hold the launch token.

The rules (annotator/access.py) are checked twice: on :class:`AccessPolicy` directly, and against a running
app with raw HTTP / websocket handshakes whose headers a foreign page would send (the browser sets Origin and
Host; a page cannot forge them).
"""

from __future__ import annotations

import asyncio
import base64
import inspect
import os
import socket
import subprocess
import sys

import msgspec
import pytest
import viser
import viser.infra._infra
import websockets
import zstandard

from annotator import access
from annotator.access import AccessPolicy, PortTaken, host_names, split_host
from annotator.app import AnnotatorApp
from annotator.model import Annotation
from test_annotator_model import make_scene

TOKEN = "t0k3n-abc"
LOCAL = host_names("127.0.0.1")


def decide(path="/", *, websocket=False, token=TOKEN, **headers):
    h = {k.replace("_", "-"): v for k, v in headers.items()}
    return AccessPolicy(LOCAL, token, on_refuse=lambda d, n: None).decide(path, h, websocket=websocket)


# -- the policy ---------------------------------------------------------------------------------------------
def test_own_page_with_token_passes_and_gets_a_cookie():
    d = decide(f"/?token={TOKEN}", Host="127.0.0.1:8080")
    assert d.allowed
    assert d.set_cookie.startswith(f"esuav-annotator-8080={TOKEN};") and "HttpOnly" in d.set_cookie \
        and "SameSite=Strict" in d.set_cookie
    # the app's websocket (no query) with the cookie and the page's own Origin
    assert decide("/", websocket=True, Host="127.0.0.1:8080", Origin="http://127.0.0.1:8080",
                  Cookie=f"other=1; esuav-annotator-8080={TOKEN}").allowed
    assert decide("/", websocket=True, Host="localhost:8080", Authorization=f"token {TOKEN}").allowed
    assert decide("/index.html", Host="[::1]:8080", Cookie=f"esuav-annotator-8080={TOKEN}").allowed


@pytest.mark.parametrize("origin", ["http://evil.example", "null", "http://127.0.0.1:3000", "https://127.0.0.1:8080",
                                    "http://localhost:8080", "file://", "http://127.0.0.1:8080/x", ""])
def test_foreign_origins_are_refused(origin):
    """Any origin but the one dialled (scheme, name and port) is refused, with or without the token."""
    for ws in (True, False):
        d = decide(f"/?token={TOKEN}", websocket=ws, Host="127.0.0.1:8080", Origin=origin)
        assert (d.status, d.kind) == (403, "origin"), (origin, ws, d)


@pytest.mark.parametrize("host", ["evil.example:8080", "evil.example", "127.0.0.2:8080", "10.0.0.1:8080",
                                  "127.0.0.1:8080@evil", "", "::1:8080", "127.0.0.1:99999"])
def test_foreign_or_malformed_hosts_are_refused(host):
    """DNS rebinding: a foreign name that resolves to 127.0.0.1 still names itself in Host."""
    d = decide(f"/?token={TOKEN}", websocket=True, Host=host, Origin=f"http://{host}")
    assert (d.status, d.kind) == (403, "host"), (host, d)


def test_missing_or_wrong_token_is_refused():
    for ws in (True, False):
        for path, extra in [("/", {}), ("/?token=wrong", {}), (f"/?token={TOKEN}x", {}),
                            ("/", {"Cookie": "esuav-annotator-8080=wrong"}),
                            ("/", {"Cookie": f"esuav-annotator-9999={TOKEN}"}),  # another launch's port
                            ("/", {"Authorization": "token nope"}), ("/", {"Cookie": "\x00;;=garbage"})]:
            d = decide(path, websocket=ws, Host="127.0.0.1:8080", **extra)
            assert (d.status, d.kind) == (403, "token"), (path, extra, ws, d)
            assert TOKEN not in d.reason


def test_only_the_app_page_is_served():
    for path in ("/favicon.ico", "/../../etc/passwd", "/index.html/", "/viser/client/build/index.html"):
        d = decide(f"{path}?token={TOKEN}", Host="127.0.0.1:8080")
        assert (d.status, d.kind) == (404, "path"), path


def test_no_token_mode_still_checks_host_and_origin():
    assert decide("/", token=None, Host="127.0.0.1:8080").allowed
    assert decide("/", token=None, Host="127.0.0.1:8080").set_cookie is None
    assert decide("/", websocket=True, token=None, Host="127.0.0.1:8080", Origin="http://evil.example").kind == "origin"
    assert decide("/", websocket=True, token=None, Host="evil.example:8080").kind == "host"


def test_a_tunnel_changes_the_port_not_the_name():
    """ssh -L 9000:localhost:8080: the browser dials localhost:9000 (cookie named by that port)."""
    d = decide(f"/?token={TOKEN}", Host="localhost:9000", Origin="http://localhost:9000")
    assert d.allowed and d.set_cookie.startswith("esuav-annotator-9000=")


def test_names_of_each_bind():
    assert host_names("127.0.0.1") == {"127.0.0.1", "localhost", "::1"}
    assert host_names("192.168.7.3") == {"192.168.7.3"}
    assert host_names("192.168.7.3", ["Annot.Lab."]) == {"192.168.7.3", "annot.lab"}
    wild = host_names("0.0.0.0")
    assert {"localhost", "127.0.0.1", socket.gethostname().lower()} <= wild
    assert split_host("[::1]:8080") == ("::1", 8080) and split_host("LocalHost.") == ("localhost", None)


def test_refusals_are_counted_and_reported_once_per_kind(capsys):
    p = AccessPolicy(LOCAL, TOKEN)
    for _ in range(3):
        p.decide("/", {"Host": "127.0.0.1:1", "Origin": "null"}, websocket=True)
    p.decide("/", {"Host": "127.0.0.1:1"}, websocket=True)
    assert p.refused == {"origin": 3, "token": 1}
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and "origin 'null'" in err[0] and "no token" in err[1]


# -- a running app ------------------------------------------------------------------------------------------
def handshake(port: int, path: str, headers: dict[str, str], *, websocket: bool) -> tuple[int, dict, bytes]:
    """One raw HTTP/1.1 request with exactly these headers: (status, response headers, body)."""
    lines = [f"GET {path} HTTP/1.1", *(f"{k}: {v}" for k, v in headers.items())]
    if websocket:
        lines += ["Upgrade: websocket", "Connection: Upgrade", "Sec-WebSocket-Version: 13",
                  f"Sec-WebSocket-Key: {base64.b64encode(os.urandom(16)).decode()}",
                  f"Sec-WebSocket-Protocol: viser-v{viser.__version__}"]
    with socket.create_connection(("127.0.0.1", port), timeout=20) as s:
        s.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        buf = b""
        while b"\r\n\r\n" not in buf:
            chunk = s.recv(65536)
            if not chunk:
                break
            buf += chunk
        head, _, body = buf.partition(b"\r\n\r\n")
        status_line, *hdr_lines = head.decode("latin-1").split("\r\n")
        hdrs: dict[str, str] = {}
        for ln in hdr_lines:
            k, _, v = ln.partition(":")
            hdrs.setdefault(k.strip().lower(), v.strip())
        status = int(status_line.split()[1])
        if status != 101:
            n = int(hdrs.get("content-length", "0"))
            while len(body) < n:
                chunk = s.recv(65536)
                if not chunk:
                    break
                body += chunk
        return status, hdrs, body


@pytest.fixture
def app(tmp_path):
    path = tmp_path / "scene.h5"
    make_scene(path, drones=(1,), duration_us=300_000)
    ann = Annotation.open(path)
    a = AnnotatorApp(ann, port=0)
    a.access.on_refuse = lambda d, n: None
    yield a
    a.stop()
    ann.close()


def test_live_server_refuses_foreign_pages(app):
    port, tok = app.port, app.token
    own = f"127.0.0.1:{port}"
    assert app.url == f"http://127.0.0.1:{port}/?token={tok}"
    refused = [
        # (path, headers, websocket)
        ("/", {"Host": own, "Origin": "http://evil.example", "Cookie": f"esuav-annotator-{port}={tok}"}, True),
        (f"/?token={tok}", {"Host": own, "Origin": "null"}, True),
        (f"/?token={tok}", {"Host": f"evil.example:{port}", "Origin": f"http://evil.example:{port}"}, True),
        ("/", {"Host": own}, True),
        ("/?token=guess", {"Host": own, "Origin": f"http://{own}"}, True),
        (f"/?token={tok}", {"Host": own, "Origin": "http://evil.example"}, False),
        (f"/?token={tok}", {"Host": f"evil.example:{port}"}, False),
        ("/", {"Host": own}, False),
    ]
    for path, hdrs, ws in refused:
        status, h, body = handshake(port, path, hdrs, websocket=ws)
        assert status == 403, (path, hdrs, ws, status)
        assert tok.encode() not in body and "set-cookie" not in h
    assert app.access.refused == {"origin": 3, "host": 2, "token": 3}
    status, _, _ = handshake(port, f"/anything.js?token={tok}", {"Host": own}, websocket=False)
    assert status == 404
    assert not app.server.get_clients()
    assert app.server.request_share_url() is None  # viser's public share tunnel is refused, no network


def test_viser_banner_without_token_is_not_printed(tmp_path, capfd):
    path = tmp_path / "scene.h5"
    make_scene(path, drones=(1,), duration_us=300_000)
    ann = Annotation.open(path)
    capfd.readouterr()
    app = AnnotatorApp(ann, port=0)
    try:
        out = capfd.readouterr().out
        assert f"127.0.0.1:{app.port}" not in out, out  # its URL lacks the token: it would only get a 403
    finally:
        app.stop()
        ann.close()


def test_live_server_serves_its_own_page_and_websocket(app):
    port, tok = app.port, app.token
    own = f"127.0.0.1:{port}"
    status, h, body = handshake(port, f"/?token={tok}", {"Host": own, "Accept-Encoding": "identity"}, websocket=False)
    assert status == 200 and body.lstrip().lower().startswith(b"<!doctype html>")
    assert h["set-cookie"].startswith(f"esuav-annotator-{port}={tok};")
    assert h["x-frame-options"] == "DENY" and h["referrer-policy"] == "no-referrer"
    # the page's websocket: its own Origin and the cookie the page load set
    status, _, _ = handshake(port, "/", {"Host": own, "Origin": f"http://{own}",
                                         "Cookie": f"esuav-annotator-{port}={tok}"}, websocket=True)
    assert status == 101

    async def first_messages():
        async with websockets.connect(f"ws://{own}/?token={tok}", subprotocols=[f"viser-v{viser.__version__}"],
                                      max_size=100 * 2**20) as ws:
            raw = await asyncio.wait_for(ws.recv(), 20)
        n_inner, n_comp = int.from_bytes(raw[:8], "little"), int.from_bytes(raw[8:16], "little")
        inner = zstandard.ZstdDecompressor().decompress(raw[16:16 + n_comp], max_output_size=n_inner)
        return msgspec.msgpack.decode(inner)["messages"]

    msgs = asyncio.run(first_messages())
    assert any(m["type"].startswith("Gui") for m in msgs)  # the app's panel arrives

    async def foreign():
        async with websockets.connect(f"ws://{own}/?token={tok}", origin="http://evil.example",
                                      subprotocols=[f"viser-v{viser.__version__}"]):
            pass

    with pytest.raises(websockets.exceptions.InvalidStatus) as e:
        asyncio.run(foreign())
    assert e.value.response.status_code == 403


def test_no_token_app_still_refuses_foreign_origins(tmp_path):
    path = tmp_path / "scene.h5"
    make_scene(path, drones=(1,), duration_us=300_000)
    ann = Annotation.open(path)
    app = AnnotatorApp(ann, port=0, require_token=False)
    app.access.on_refuse = lambda d, n: None
    try:
        own = f"127.0.0.1:{app.port}"
        assert app.token is None and app.url == f"http://{own}/"
        assert handshake(app.port, "/", {"Host": own, "Origin": f"http://{own}"}, websocket=True)[0] == 101
        assert handshake(app.port, "/", {"Host": own, "Origin": "http://evil.example"}, websocket=True)[0] == 403
        assert handshake(app.port, "/", {"Host": own}, websocket=False)[0] == 200
    finally:
        app.stop()
        ann.close()


def test_a_busy_port_is_refused_by_number(tmp_path):
    path = tmp_path / "scene.h5"
    make_scene(path, drones=(1,), duration_us=300_000)
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        ann = Annotation.open(path)
        try:
            with pytest.raises(PortTaken, match=f"port {port} on 127.0.0.1 is already in use"):
                AnnotatorApp(ann, port=port)
        finally:
            ann.close()
        r = subprocess.run([sys.executable, "-m", "dataset.cli", "annotate", str(path), "--port", str(port)],
                           capture_output=True, text=True, timeout=120,
                           env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
        assert r.returncode == 2, (r.stdout, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and f"port {port} on 127.0.0.1 is already in use" in lines[0], r.stderr
        assert not (tmp_path / "scene.esuav.json").exists()  # refused before anything was written


def test_viser_still_serves_through_the_hooked_call():
    """annotator/access.py wraps websockets.asyncio.server.serve while viser builds its server; if viser 1.x
    stops calling it (with its page server as process_request), this fails, and start_server raises."""
    src = inspect.getsource(viser.infra._infra.WebsockServer._background_worker)
    assert "websockets.asyncio.server.serve(" in src and "process_request=" in src
    assert access.start_server.__doc__ and "RuntimeError" in access.start_server.__doc__


@pytest.mark.parametrize("no_token", [False, True])
def test_esuav_annotate_prints_the_url_with_its_token(tmp_path, no_token):
    import re
    import signal
    import urllib.error
    import urllib.request

    path = tmp_path / "scene.h5"
    make_scene(path, drones=(1,), duration_us=300_000)
    cmd = [sys.executable, "-u", "-m", "dataset.cli", "annotate", str(path), "--port", "0"]
    # Ctrl-C's default for the child even when this test runs in a background job (a shell starts those with
    # SIGINT ignored, the child inherits that, and Python then installs no KeyboardInterrupt handler)
    proc = subprocess.Popen(cmd + (["--no-token"] if no_token else []), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        line = proc.stdout.readline()  # blocks until the server is up (or the command ended)
        m = re.search(r"-> (http://127\.0\.0\.1:(\d+)/(\?token=([\w-]+))?)\s", line)
        assert m, (line, proc.stderr.read() if proc.poll() is not None else "")
        url, port, tok = m.group(1), int(m.group(2)), m.group(4)
        assert (tok is None) == no_token
        with urllib.request.urlopen(url, timeout=20) as r:
            assert r.status == 200 and b"<html" in r.read(4096).lower()
        status, _, _ = handshake(port, "/", {"Host": f"127.0.0.1:{port}", "Origin": "http://evil.example"},
                                 websocket=True)
        assert status == 403
        if not no_token:
            with pytest.raises(urllib.error.HTTPError) as e:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=20)
            assert e.value.code == 403
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode == 0
