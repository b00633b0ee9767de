"""The service's one HTTP server: a standard-library ThreadingHTTPServer with routes.

Parts of the device register routes on it (path -> handler): the renderer's MJPEG stream
is the first (/stream.mjpg, /frame.jpg); the web console adds its page, its SSE and API
routes. Checks registered with `add_check` run before every handler (the console's token
and Host-header checks go there). It binds 127.0.0.1 unless configured otherwise
([http] host), so nothing is reachable from the network by default.

    server = HttpServer("127.0.0.1", 8080)
    stream = MjpegStream()
    server.route("/stream.mjpg", stream.handle)
    server.start()
    stream.publish(rgb_frame)  # from the renderer; never blocks
"""

from __future__ import annotations

import contextlib
import json
import logging
import socket
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any
from urllib.parse import parse_qs, urlsplit

import numpy as np

from .config import Key, section

log = logging.getLogger(__name__)

section(
    "http",
    "The device's HTTP server: the rendered face's MJPEG stream, later the web console.",
    (
        Key("host", "127.0.0.1", "address to bind; 127.0.0.1 keeps it off the network\n"
            "(0.0.0.0 = every interface: only on a trusted network)"),
        Key("port", 8080, "TCP port", minimum=1, maximum=65535),
    ),
)  # fmt: skip


class HttpError(Exception):
    """Raise from a handler or a check to answer with `status` and a short text."""

    def __init__(
        self, status: int, message: str = "", headers: dict[str, str] | None = None
    ) -> None:
        super().__init__(message)
        self.status = int(status)
        self.message = message or HTTPStatus(self.status).phrase
        self.headers = headers or {}


class Request:
    """What a handler gets: the parsed request and ways to answer it."""

    def __init__(self, handler: BaseHTTPRequestHandler, server: HttpServer) -> None:
        self.handler = handler
        self.server = server
        self.method = handler.command
        parts = urlsplit(handler.path)
        self.path = parts.path
        self.query = {k: v[-1] for k, v in parse_qs(parts.query).items()}
        self.headers = handler.headers
        self.client = handler.client_address
        self.responded = False

    @property
    def stopping(self) -> bool:
        """True once the server is shutting down: streaming handlers return then."""
        return self.server.stopping.is_set()

    def body(self, limit: int = 1 << 20) -> bytes:
        n = int(self.headers.get("Content-Length") or 0)
        if n > limit:
            raise HttpError(413)
        return self.handler.rfile.read(n) if n else b""

    def send(
        self,
        status: int,
        body: bytes | str = b"",
        content_type: str = "text/plain; charset=utf-8",
        headers: dict[str, str] | None = None,
    ) -> None:
        data = body.encode() if isinstance(body, str) else body
        h = self.handler
        h.send_response(status)
        h.send_header("Content-Type", content_type)
        h.send_header("Content-Length", str(len(data)))
        h.send_header("Cache-Control", "no-store")
        for k, v in (headers or {}).items():
            h.send_header(k, v)
        h.end_headers()
        if self.method != "HEAD":
            h.wfile.write(data)
        self.responded = True

    def send_json(self, doc: Any, status: int = 200) -> None:
        self.send(status, json.dumps(doc), "application/json")

    def start_stream(self, content_type: str, headers: dict[str, str] | None = None) -> Any:
        """Headers for a response without a length (MJPEG, SSE); returns the socket file
        to write to. The connection closes when the handler returns."""
        h = self.handler
        h.close_connection = True
        h.send_response(200)
        h.send_header("Content-Type", content_type)
        h.send_header("Cache-Control", "no-store, no-cache, must-revalidate")
        h.send_header("Pragma", "no-cache")
        h.send_header("Connection", "close")
        for k, v in (headers or {}).items():
            h.send_header(k, v)
        h.end_headers()
        self.responded = True
        return h.wfile


Handler = Callable[[Request], None]
Check = Callable[[Request], None]


@dataclass
class Route:
    path: str
    handler: Handler
    methods: tuple[str, ...]
    prefix: bool


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    server_version = "facear"
    sys_version = ""
    timeout = 15.0  # an idle or half-sent request frees its thread after this
    server: _Server

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
        log.debug("%s %s", self.address_string(), format % args)

    def _dispatch(self) -> None:
        app = self.server.app
        req = Request(self, app)
        try:
            route = app.match(req.path)
            if route is None:
                raise HttpError(404)
            if req.method not in route.methods and not (
                req.method == "HEAD" and "GET" in route.methods
            ):
                raise HttpError(405, headers={"Allow": ", ".join(route.methods)})
            for check in app.checks:
                check(req)
            route.handler(req)
        except HttpError as e:
            if not req.responded:
                req.send(e.status, e.message + "\n", headers=e.headers)
        except (TimeoutError, BrokenPipeError, ConnectionResetError):
            self.close_connection = True
        except Exception:
            log.exception("http %s %s", req.method, req.path)
            if not req.responded:
                with contextlib.suppress(OSError):
                    req.send(500, "internal error\n")
            self.close_connection = True

    do_GET = do_HEAD = do_POST = do_PUT = do_DELETE = _dispatch


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    app: HttpServer
    max_connections = 64  # more at once are closed at once: a flood cannot exhaust threads
    open_connections = 0
    _count = threading.Lock()

    def process_request(self, request: Any, client_address: Any) -> None:
        with self._count:
            full = self.open_connections >= self.max_connections
            if not full:
                self.open_connections += 1
        if full:
            log.warning("http: %d connections open, refusing %s", self.max_connections,
                        client_address[0])  # fmt: skip
            self.shutdown_request(request)
            return
        super().process_request(request, client_address)

    def process_request_thread(self, request: Any, client_address: Any) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            with self._count:
                self.open_connections -= 1


class _Server6(_Server):
    address_family = socket.AF_INET6


class HttpServer:
    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8080,
        client_timeout: float = 10.0,
        nice: int = 0,
        max_connections: int = 64,
    ) -> None:
        self.host = host
        self.nice = nice  # added to the server's threads' nice value: tracking comes first
        self.requested_port = port
        self.client_timeout = client_timeout
        self.max_connections = max_connections
        self.routes: list[Route] = []
        self.checks: list[Check] = []
        self.stopping = threading.Event()
        self._httpd: _Server | None = None
        self._thread: threading.Thread | None = None

    # -- registration ---------------------------------------------------------------
    def route(
        self, path: str, handler: Handler, methods: Iterable[str] = ("GET",), prefix: bool = False
    ) -> None:
        """Serve `path` (exactly, or everything under it with prefix=True) with `handler`.
        Registering a path twice is an error: two parts of the device would fight."""
        if not path.startswith("/"):
            raise ValueError(f"route {path!r}: must start with /")
        if any(r.path == path and r.prefix == prefix for r in self.routes):
            raise ValueError(f"route {path!r} registered twice")
        self.routes.append(Route(path, handler, tuple(m.upper() for m in methods), prefix))

    def add_check(self, check: Check) -> None:
        """`check(request)` runs before every handler; it raises HttpError to refuse."""
        self.checks.append(check)

    def match(self, path: str) -> Route | None:
        for r in self.routes:
            if not r.prefix and r.path == path:
                return r
        best = None
        for r in self.routes:
            if (
                r.prefix
                and (path == r.path.rstrip("/") or path.startswith(r.path.rstrip("/") + "/"))
                and (best is None or len(r.path) > len(best.path))
            ):
                best = r
        return best

    # -- running --------------------------------------------------------------------
    def start(self) -> HttpServer:
        cls = _Server6 if ":" in self.host else _Server
        httpd = cls((self.host, self.requested_port), _Handler, bind_and_activate=False)
        httpd.app = self
        httpd.max_connections = self.max_connections
        try:
            httpd.server_bind()
            httpd.server_activate()
        except OSError:
            httpd.server_close()
            raise
        httpd.timeout = 0.5
        self._httpd = httpd
        self.stopping.clear()
        self._thread = threading.Thread(target=self._serve, args=(httpd,), name="http", daemon=True)
        self._thread.start()
        log.info("http server on %s", self.url("/"))
        return self

    def _serve(self, httpd: _Server) -> None:
        from .priority import lower_this_thread  # noqa: PLC0415

        lower_this_thread(self.nice)  # each request's thread starts from this one
        httpd.serve_forever(poll_interval=0.2)

    @property
    def port(self) -> int:
        if self._httpd is None:
            return self.requested_port
        return int(self._httpd.server_address[1])

    def url(self, path: str = "/") -> str:
        host = self.host if self.host not in ("0.0.0.0", "", "::") else "127.0.0.1"
        if ":" in host:
            host = f"[{host}]"
        return f"http://{host}:{self.port}{path}"

    def stop(self) -> None:
        self.stopping.set()
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()
            self._httpd = None
        if self._thread is not None:
            self._thread.join(5)
            self._thread = None


def from_config(cfg: dict[str, Any], nice: int = 0) -> HttpServer:
    return HttpServer(cfg["http"]["host"], cfg["http"]["port"], nice=nice)


# -- MJPEG --------------------------------------------------------------------------------


def encode_jpeg(frame: np.ndarray, quality: int = 85) -> bytes:
    import cv2  # noqa: PLC0415

    ok, buf = cv2.imencode(
        ".jpg", np.ascontiguousarray(frame[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
    )
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


class MjpegStream:
    """A newest-frame slot served as multipart/x-mixed-replace.

    `publish` stores the frame and returns at once. Each client's handler thread waits for
    a frame newer than the one it sent last and writes that: a slow client skips frames
    (counted in `dropped`), it never holds up the producer or other clients. Frames are
    JPEG-encoded once, on the first client thread that needs them.
    """

    BOUNDARY = "facearframe"

    def __init__(
        self,
        quality: int = 85,
        max_fps: float = 0.0,
        keepalive: float = 5.0,
        prepare: Callable[[Any], np.ndarray] | None = None,
    ) -> None:
        self.quality = quality
        self.prepare = prepare  # published item -> RGB frame, on the client thread
        self.max_fps = max_fps
        self.keepalive = keepalive
        self._cond = threading.Condition()
        self._seq = 0
        self._frame: Any = None
        self._jpeg: tuple[int, bytes] | None = None
        self._encode_lock = threading.Lock()
        self.clients = 0
        self.sent = 0
        self.dropped = 0
        self.published = 0
        self.last_snapshot = 0.0  # monotonic time of the last /frame.jpg

    @property
    def watched(self) -> bool:
        """A client streams, or fetched a snapshot in the last few seconds."""
        return self.clients > 0 or time.monotonic() - self.last_snapshot < 5.0

    def publish(self, frame: Any) -> None:
        """An RGB (H, W, 3) uint8 frame, ready JPEG bytes, or what `prepare` turns into a
        frame (drawn only when a client needs it: nothing is drawn while nobody watches)."""
        with self._cond:
            self._frame = frame
            self._seq += 1
            self.published += 1
            self._cond.notify_all()

    def _wait(self, after: int, timeout: float) -> int:
        with self._cond:
            self._cond.wait_for(lambda: self._seq > after, timeout)
            return self._seq

    def jpeg(self) -> tuple[int, bytes] | None:
        with self._cond:
            seq, frame = self._seq, self._frame
        if frame is None:
            return None
        with self._encode_lock:
            if self._jpeg is not None and self._jpeg[0] >= seq:
                return self._jpeg
            if isinstance(frame, bytes):
                data = frame
            else:
                rgb = self.prepare(frame) if self.prepare is not None else frame
                data = encode_jpeg(rgb, self.quality)
            self._jpeg = (seq, data)
            return self._jpeg

    def handle(self, req: Request) -> None:
        """The /stream.mjpg route."""
        out = req.start_stream(f"multipart/x-mixed-replace; boundary={self.BOUNDARY}")
        req.handler.connection.settimeout(req.server.client_timeout)
        with self._cond:
            self.clients += 1
        last = 0
        last_sent_t = 0.0
        try:
            while not req.stopping:
                seq = self._wait(last, 0.5)
                if seq == last:
                    if time.monotonic() - last_sent_t < self.keepalive or self._frame is None:
                        continue
                    last = 0  # resend the current frame: keeps proxies and players alive
                got = self.jpeg()
                if got is None:
                    continue
                seq, data = got
                if last and seq > last + 1:
                    self.dropped += seq - last - 1
                last = seq
                out.write(
                    f"--{self.BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
                    f"Content-Length: {len(data)}\r\n\r\n".encode()
                    + data
                    + b"\r\n"
                )
                out.flush()
                self.sent += 1
                last_sent_t = time.monotonic()
                if self.max_fps > 0:
                    time.sleep(1.0 / self.max_fps)
        except (TimeoutError, BrokenPipeError, ConnectionResetError, OSError):
            pass
        finally:
            with self._cond:
                self.clients -= 1

    def handle_snapshot(self, req: Request) -> None:
        """The /frame.jpg route: the newest frame as one JPEG."""
        self.last_snapshot = time.monotonic()
        got = self.jpeg()
        if got is None:
            raise HttpError(503, "no frame rendered yet")
        req.send(200, got[1], "image/jpeg")
