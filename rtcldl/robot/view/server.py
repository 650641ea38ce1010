"""The view's HTTP server: the standard library's ``ThreadingHTTPServer``, one thread per client.

Endpoints (all GET unless said): ``/`` the page, ``/view.js`` and ``/view.css``
(shipped in the package), ``/state.json`` one state with the plots' history,
``/events`` the same as Server-Sent Events (one event per new state; a slow
client simply gets fewer; ``/state.json?c=CURSOR`` polls the same), ``/frame.jpg`` the newest camera frame,
``/frame.mjpg`` every new frame as an
MJPEG stream (what the page shows), and
``POST /stop`` (only with a token, sent as the ``X-View-Token`` header).
Anything else is a 404/405/501; the standard library answers oversized
request lines and headers (414/431).  A client error or a vanished client
ends that client's thread and nothing else.
"""
from __future__ import annotations

import hmac
import ipaddress
import json
import socket
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any
from urllib.parse import urlsplit

from rtcldl.robot.view.hub import ViewHub

__all__ = ["ViewServer", "parse_bind", "is_loopback"]

_STATIC = {"/": ("index.html", "text/html; charset=utf-8"),
           "/index.html": ("index.html", "text/html; charset=utf-8"),
           "/view.js": ("view.js", "text/javascript; charset=utf-8"),
           "/view.css": ("view.css", "text/css; charset=utf-8")}
_CSP = "default-src 'self'; img-src 'self'; style-src 'self'; script-src 'self'"


def parse_bind(text: str) -> tuple[str, int]:
    """``"PORT"``, ``"HOST:PORT"`` or ``"[IPv6]:PORT"`` -> ``(host, port)``; host defaults to 127.0.0.1."""
    s = str(text).strip()
    host = "127.0.0.1"
    if s.startswith("["):
        end = s.find("]")
        if end < 0 or not s[end + 1:].startswith(":"):
            raise ValueError(f"--view: expected [IPv6]:PORT, got {text!r}")
        host, s = s[1:end], s[end + 2:]
    elif ":" in s:
        host, s = s.rsplit(":", 1)
        if not host:
            raise ValueError(f"--view: empty host in {text!r}")
    try:
        port = int(s)
    except ValueError:
        raise ValueError(f"--view: expected [HOST:]PORT, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"--view: port must be in 0..65535, got {port}")
    return host, port


def is_loopback(host: str) -> bool:
    """True when every address ``host`` resolves to is a loopback address."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None)
    except OSError:
        return False
    return bool(infos) and all(ipaddress.ip_address(i[4][0].split("%")[0]).is_loopback
                               for i in infos)


def _static(name: str) -> bytes:
    return resources.files("rtcldl.robot.view").joinpath("static", name).read_bytes()


class _Handler(BaseHTTPRequestHandler):
    server: "_Server"
    protocol_version = "HTTP/1.1"
    timeout = 10.0  # a client that sends nothing (or takes nothing) for 10 s is dropped
    server_version = "rtcldl-view"
    sys_version = ""

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - stdlib signature
        pass  # no per-request lines on the robot's console

    def _send(self, code: int, body: bytes, ctype: str = "text/plain; charset=utf-8",
              extra: dict[str, str] | None = None) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Content-Security-Policy", _CSP)
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, code: int, doc: Any) -> None:
        self._send(code, json.dumps(doc).encode(), "application/json")

    # ------------------------------------------------------------------ routes
    def do_GET(self) -> None:
        path = urlsplit(self.path).path
        srv = self.server
        if path in _STATIC:
            name, ctype = _STATIC[path]
            self._send(200, srv.static[name], ctype)
        elif path == "/state.json":  # ?c=N.EPOCH.COUNT: only what that client has not had
            cursor = None
            query = urlsplit(self.path).query
            m = query[2:].split(".") if query.startswith("c=") else []
            if len(m) == 3 and all(x.lstrip("-").isdigit() for x in m):
                cursor = tuple(int(x) for x in m)
            self._send(200, srv.event(cursor)[0], "application/json")
        elif path == "/frame.jpg":
            jpeg = srv.hub.jpeg
            if jpeg is None:
                self._send(503, b"no camera frame (yet)\n", extra={"Retry-After": "1"})
            else:
                self._send(200, jpeg, "image/jpeg")
        elif path == "/events":
            self._events()
        elif path == "/frame.mjpg":
            self._mjpeg()
        elif path == "/stop":
            self._send(405, b"use POST\n", extra={"Allow": "POST"})
        else:
            self._send(404, b"not found\n")

    def do_POST(self) -> None:
        path = urlsplit(self.path).path
        try:
            length = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            length = -1
        if not 0 <= length <= 4096:
            self.close_connection = True
            self._send(413 if length > 0 else 400, b"bad Content-Length\n")
            return
        if length:
            self.rfile.read(length)
        if path != "/stop":
            self._send(404, b"not found\n")
            return
        srv = self.server
        if srv.token is None:
            self._json(403, {"error": "read-only view: start with --view-token TOKEN to allow stop"})
            return
        given = self.headers.get("X-View-Token", "")
        if not hmac.compare_digest(given.encode(), srv.token.encode()):
            self._json(403, {"error": "wrong or missing X-View-Token"})
            return
        src = srv.hub.source
        if src is None:
            self._json(409, {"error": "no loop to stop yet"})
            return
        src.request_stop("view")
        srv.stops += 1
        self._json(202, {"stopping": True})

    def _stream(self, content_type: str, pump) -> None:
        """Serve one live stream: a slot among ``max_streams`` (else 503), the headers, then
        ``pump(srv)`` until the server closes; a client that goes away is counted, not raised."""
        srv = self.server
        if not srv.streams.acquire(blocking=False):
            self._send(503, b"too many live clients\n", extra={"Retry-After": "5"})
            return
        try:
            self.send_response(200)
            self.send_header("Content-Type", content_type)
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            self.end_headers()
            self.close_connection = True  # the stream ends the connection
            pump(srv)
        except (OSError, ValueError):  # the client went away (reset, broken pipe, timeout)
            srv.vanished += 1
        finally:
            srv.streams.release()

    def _events(self) -> None:
        self._stream("text/event-stream", self._pump_events)

    def _pump_events(self, srv) -> None:
        cursor: Any = None
        hub = srv.hub
        seen = -1
        while not srv.closing:
            with hub.cond:
                if hub.version == seen:
                    hub.cond.wait(timeout=1.0)
                changed = hub.version != seen
                seen = hub.version
            if changed:
                body, cursor = srv.event(cursor)
                self.wfile.write(b"data: " + body + b"\n\n")
            else:
                self.wfile.write(b": keep-alive\n\n")
            self.wfile.flush()

    def _mjpeg(self) -> None:
        """Each new frame as one part of a ``multipart/x-mixed-replace`` stream (no request per
        frame); a client that takes a frame slowly gets the newest one when it is ready."""
        self._stream("multipart/x-mixed-replace; boundary=frame", self._pump_frames)

    def _pump_frames(self, srv) -> None:
        hub, sent = srv.hub, -1
        while not srv.closing:
            with hub.cond:
                if hub.jpeg_seq == sent or hub.jpeg is None:
                    hub.cond.wait(timeout=1.0)
                jpeg, seq = hub.jpeg, hub.jpeg_seq
            if jpeg is None or seq == sent:
                continue
            sent = seq
            self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d"
                             b"\r\n\r\n" % len(jpeg) + jpeg + b"\r\n")


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    request_queue_size = 16

    def __init__(self, addr: tuple[str, int], hub: ViewHub, token: str | None, max_streams: int):
        if ":" in addr[0]:
            self.address_family = socket.AF_INET6
        self.hub, self.token = hub, token
        self.streams = threading.BoundedSemaphore(max_streams)
        self.static = {name: _static(name) for name, _ in _STATIC.values()}
        self.closing = False
        self.stops = 0
        self.vanished = 0
        self._memo: dict[Any, tuple[bytes, Any]] = {}
        super().__init__(addr, _Handler)

    def handle_error(self, request: Any, client_address: Any) -> None:
        pass  # a broken client is that client's problem; the stdlib would print a traceback

    def event(self, cursor: Any) -> tuple[bytes, Any]:
        """The state, and the plot samples the client with ``cursor`` has not had.

        Clients that keep up share a cursor, so the body is built once per state for all
        of them (a memo of the last few).
        """
        hub = self.hub
        with hub.cond:
            key = (cursor, hub.version)
            hit = self._memo.get(key)
            if hit is not None:
                return hit
            state = hub.state_json
        n, epoch, count = cursor if cursor is not None else (0, -1, 0)
        series, n = hub.series_since(n)
        wd, epoch, count = hub.wd_since(epoch, count)
        body = (b'{"s": ' + state + b', "series": ' + json.dumps(series).encode()
                + b', "wd": ' + json.dumps(wd).encode()
                + b', "cursor": "%d.%d.%d"}' % (n, epoch, count))
        out = (body, (n, epoch, count))
        with hub.cond:
            if len(self._memo) >= 8:
                self._memo.clear()
            self._memo[key] = out
        return out


class ViewServer:
    """Serves the live view of one loop (or replay) on ``host:port``.

    Parameters
    ----------
    host, port : str, int
        Where to listen (port 0: any free port; see :attr:`port`).
    token : str or None
        Enables ``POST /stop`` for requests that carry it in ``X-View-Token``.
    hub : ViewHub or None
        The state source (a new one, started here, if None).
    max_streams : int
        Live streams (``/events``, ``/frame.mjpg``; a page holds one of each) at once; more get 503.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8080, token: str | None = None,
                 hub: ViewHub | None = None, max_streams: int = 16):
        if token is not None and (not isinstance(token, str) or not token):
            raise ValueError("token must be a non-empty string or None")
        self._own_hub = hub is None
        self.hub = hub if hub is not None else ViewHub()
        self._srv = _Server((host, int(port)), self.hub, token, int(max_streams))
        self.host = host
        self.port = self._srv.server_address[1]
        self.loopback = is_loopback(host)
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        h = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{h}:{self.port}/"

    @property
    def stats(self) -> dict[str, int]:
        """Stops accepted and live clients that vanished mid-stream."""
        return {"stops": self._srv.stops, "vanished": self._srv.vanished}

    def start(self) -> "ViewServer":
        if self._own_hub:
            self.hub.start()
        self._thread = threading.Thread(target=self._srv.serve_forever, kwargs={"poll_interval": 0.2},
                                        name="ViewServer", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._srv.closing = True
        with self.hub.cond:
            self.hub.cond.notify_all()
        if self._thread is not None:
            self._srv.shutdown()
            self._thread.join(timeout=2.0)
        self._srv.server_close()
        if self._own_hub:
            self.hub.close()

    def __enter__(self) -> "ViewServer":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()
