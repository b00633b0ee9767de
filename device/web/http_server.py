"""The service's one HTTP server: routes, checks, and a head reader no slow client can stall.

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

How a connection is served (docs/web-console.md, "Slow and hostile clients"):

- One thread reads every connection's request head without blocking (selectors). A
  request, head and body, must arrive whole within `request_timeout` of the connection
  opening or of the previous answer on it (408, or a silent close when nothing came).
  At most `max_pending` connections wait for their heads; past that the oldest is dropped.
  So sockets that trickle bytes hold no thread and cannot keep anyone else out.
- The head is parsed (device/http_head.py: malformed is 4xx, never 500), routed and checked
  (token, Host, cross-site) on that thread: a refused request never takes a worker.
- A request that passed gets a thread of its own (at most `max_connections` at once, and
  requests the checks mark anonymous, the console's public page in token mode, at most half
  of them); beyond that it is answered 503. Streams (MJPEG, SSE) keep their thread.
- After an answer with a length the connection goes back to the head reader (keep-alive).
  A client that goes away is a debug line in the log, never a traceback.
"""

from __future__ import annotations

import contextlib
import json
import logging
import queue
import selectors
import socket
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from email.utils import formatdate
from http import HTTPStatus
from typing import Any
from urllib.parse import parse_qs, urlsplit

import numpy as np

from device.web.http_head import MAX_HEAD, Head, HttpError, head_end, parse_head, skip_blank_lines
from device.web.settings import HttpSettings

__all__ = ["HttpError", "HttpServer", "MjpegStream", "Request"]

log = logging.getLogger(__name__)

LINGER_S = 2.0  # after an error answer, read and drop what the client still sends this long
WARN_EVERY_S = 30.0


def response_head(status: int, headers: Iterable[tuple[str, str]], close: bool) -> bytes:
    try:
        phrase = HTTPStatus(status).phrase
    except ValueError:
        phrase = ""
    lines = [f"HTTP/1.1 {status} {phrase}", "Server: facear", f"Date: {formatdate(usegmt=True)}"]
    lines += [f"{k}: {v}" for k, v in headers]
    if close:
        lines.append("Connection: close")
    return ("\r\n".join(lines) + "\r\n\r\n").encode("latin-1")


def _plain(
    status: int, body: bytes, content_type: str, headers: dict[str, str] | None
) -> list[tuple[str, str]]:
    return [("Content-Type", content_type), ("Content-Length", str(len(body))),
            ("Cache-Control", "no-store"), *(headers or {}).items()]  # fmt: skip


class _Conn:
    """A client connection between requests: its socket and what it sent past the last
    request it made."""

    __slots__ = ("sock", "addr", "buf", "deadline", "lingering")

    def __init__(self, sock: socket.socket, addr: Any, deadline: float) -> None:
        self.sock = sock
        self.addr = addr
        self.buf = bytearray()
        self.deadline = deadline
        self.lingering = False

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.close()


class _Writer:
    """What a streaming handler writes to: every write goes out whole (or raises)."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock

    def write(self, data: bytes) -> int:
        self.sock.sendall(data)
        return len(data)

    def flush(self) -> None:
        pass


class Request:
    """What a handler gets: the parsed request and ways to answer it."""

    def __init__(self, server: HttpServer, conn: _Conn, head: Head, rest: bytearray) -> None:
        self.server = server
        self.conn = conn
        self.connection = conn.sock
        self.head = head
        self.method = head.method
        parts = urlsplit(head.target)
        self.path = parts.path
        self.query = {k: v[-1] for k, v in parse_qs(parts.query).items()}
        self.headers = head.headers
        self.client = conn.addr
        self.responded = False
        self.streaming = False
        self.anonymous = False  # set by a check: no credentials (a public page in token mode)
        self.keep_alive = head.keep_alive
        self._rest = rest  # bytes after the head: the body's start, or pipelined requests
        self._body: bytes | None = None if head.content_length else b""
        self._continued = False

    @property
    def stopping(self) -> bool:
        """True once the server is shutting down: streaming handlers return then."""
        return self.server.stopping.is_set()

    def body(self, limit: int = 1 << 20) -> bytes:
        """The request's body (Content-Length bytes), within what is left of the request's
        deadline: 413 over `limit`, 408 when it does not arrive in time."""
        if self._body is not None:
            return self._body
        n = self.head.content_length
        if n > limit:
            self.keep_alive = False
            raise HttpError(413, f"a body of at most {limit} bytes is accepted")
        if self.head.expect_continue and not self._continued and len(self._rest) < n:
            self._continued = True
            self.connection.sendall(b"HTTP/1.1 100 Continue\r\n\r\n")
        data = bytearray(self._rest[:n])
        del self._rest[:n]
        while len(data) < n:
            left = self.conn.deadline - time.monotonic()
            if left <= 0:
                self.keep_alive = False
                raise HttpError(408, "the request body did not arrive in time")
            self.connection.settimeout(left)
            try:
                chunk = self.connection.recv(min(1 << 16, n - len(data)))
            except TimeoutError:
                continue
            finally:
                self.connection.settimeout(self.server.client_timeout)
            if not chunk:
                raise ConnectionResetError("the client closed the connection mid-body")
            data += chunk
        self._body = bytes(data)
        return self._body

    def _settle_body(self) -> None:
        """Before answering: a body the handler did not read is dropped when it is already
        here; otherwise the connection closes after the answer."""
        if self._body is None:
            n = self.head.content_length
            if len(self._rest) >= n:
                del self._rest[:n]
                self._body = b""
            else:
                self.keep_alive = False

    def send(
        self,
        status: int,
        body: bytes | str = b"",
        content_type: str = "text/plain; charset=utf-8",
        headers: dict[str, str] | None = None,
    ) -> None:
        data = body.encode() if isinstance(body, str) else body
        self._settle_body()
        if self.stopping:
            self.keep_alive = False
        fields = _plain(status, data, content_type, headers)
        if self.keep_alive:
            fields.append(("Keep-Alive", f"timeout={self.server.request_timeout:g}"))
        out = response_head(status, fields, close=not self.keep_alive)
        self.responded = True
        self.connection.sendall(out + data if self.method != "HEAD" else out)

    def send_json(self, doc: Any, status: int = 200) -> None:
        self.send(status, json.dumps(doc), "application/json")

    def start_stream(self, content_type: str, headers: dict[str, str] | None = None) -> Any:
        """Headers for a response without a length (MJPEG, SSE); returns the socket file
        to write to. The connection closes when the handler returns."""
        self.keep_alive = False
        self.streaming = True
        fields = [("Content-Type", content_type),
                  ("Cache-Control", "no-store, no-cache, must-revalidate"),
                  ("Pragma", "no-cache"), *(headers or {}).items()]  # fmt: skip
        self.responded = True
        self.connection.sendall(response_head(200, fields, close=True))
        return _Writer(self.connection)


Handler = Callable[[Request], None]
Check = Callable[[Request], None]


@dataclass
class Route:
    path: str
    handler: Handler
    methods: tuple[str, ...]
    prefix: bool


class _Loop:
    """The head reader: accepts, reads heads, refuses, hands requests to worker threads and
    takes kept-alive connections back."""

    def __init__(self, app: HttpServer, listener: socket.socket) -> None:
        self.app = app
        self.listener = listener
        self.server_address = listener.getsockname()
        self.sel = selectors.DefaultSelector()
        self.pending: dict[socket.socket, _Conn] = {}  # oldest first
        self.returned: queue.SimpleQueue[_Conn] = queue.SimpleQueue()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self.lock = threading.Lock()
        self.active = 0
        self.active_anonymous = 0
        self.counts = {"requests": 0, "refused": 0, "malformed": 0, "busy": 0,
                       "timed_out": 0, "dropped_oldest": 0, "gone": 0}  # fmt: skip
        self._warned = 0.0

    # -- the loop ---------------------------------------------------------------------
    def run(self) -> None:
        self.sel.register(self.listener, selectors.EVENT_READ, "accept")
        self.sel.register(self._wake_r, selectors.EVENT_READ, "wake")
        try:
            while not self.app.stopping.is_set():
                for key, _ in self.sel.select(self._timeout()):
                    try:
                        self._event(key.data)
                    except Exception:  # a bug here must not end the server for everyone
                        log.exception("http: serving a connection")
                        if isinstance(key.data, _Conn):
                            self._forget(key.data)
                            key.data.close()
                self._expire()
        finally:
            self._close_all()

    def _event(self, data: Any) -> None:
        if data == "accept":
            self._accept()
        elif data == "wake":
            self._take_returned()
        else:
            self._readable(data)

    def wake(self) -> None:
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")

    def give_back(self, conn: _Conn) -> None:
        """From a worker: the connection waits for its next request (or lingers)."""
        if self.app.stopping.is_set():
            conn.close()
            return
        self.returned.put(conn)
        self.wake()

    def _timeout(self) -> float:
        if not self.pending:
            return 0.5
        soonest = min(c.deadline for c in self.pending.values())
        return max(0.0, min(0.5, soonest - time.monotonic()))

    def _accept(self) -> None:
        for _ in range(64):
            try:
                sock, addr = self.listener.accept()
            except BlockingIOError:
                return
            except OSError as e:  # out of file descriptors, or the client gave up already
                self._warn(f"cannot accept a connection: {e}")
                if self.pending:
                    self._drop_oldest()
                return
            sock.setblocking(False)
            conn = _Conn(sock, addr, time.monotonic() + self.app.request_timeout)
            self._wait_for_head(conn)

    def _wait_for_head(self, conn: _Conn) -> None:
        while len(self.pending) >= self.app.max_pending:
            self._drop_oldest()
        self.pending[conn.sock] = conn
        self.sel.register(conn.sock, selectors.EVENT_READ, conn)
        if conn.buf and not conn.lingering:
            self._try_head(conn)  # a pipelined request came with the previous one

    def _drop_oldest(self) -> None:
        conn = next(iter(self.pending.values()))
        self.counts["dropped_oldest"] += 1
        self._warn(f"{self.app.max_pending} connections waiting for their requests: "
                   "dropping the oldest (slow or idle clients)")  # fmt: skip
        self._forget(conn)
        conn.close()

    def _forget(self, conn: _Conn) -> None:
        self.pending.pop(conn.sock, None)
        with contextlib.suppress(KeyError, ValueError, OSError):
            self.sel.unregister(conn.sock)

    def _take_returned(self) -> None:
        with contextlib.suppress(OSError):
            while self._wake_r.recv(4096):
                pass
        while True:
            try:
                conn = self.returned.get_nowait()
            except queue.Empty:
                return
            conn.deadline = time.monotonic() + (
                LINGER_S if conn.lingering else self.app.request_timeout
            )
            self._wait_for_head(conn)

    def _readable(self, conn: _Conn) -> None:
        try:
            data = conn.sock.recv(1 << 16)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as e:
            log.debug("http %s: %s", conn.addr[0], e)
            data = b""
        if not data:  # the client closed (or reset) the connection
            self._forget(conn)
            conn.close()
            return
        if conn.lingering:
            return  # what a refused client still sends is dropped
        conn.buf += data
        self._try_head(conn)

    def _expire(self) -> None:
        now = time.monotonic()
        late = [c for c in self.pending.values() if c.deadline <= now]
        for conn in late:
            self._forget(conn)
            if conn.buf and not conn.lingering:
                self.counts["timed_out"] += 1
                log.debug("http %s: request not complete in %g s", conn.addr[0],
                          self.app.request_timeout)  # fmt: skip
                with contextlib.suppress(OSError):
                    conn.sock.send(self._error_bytes(HttpError(408, "request not complete in "
                                   f"{self.app.request_timeout:g} s")))  # fmt: skip
            conn.close()

    # -- a complete head ----------------------------------------------------------------
    def _try_head(self, conn: _Conn) -> None:
        skip_blank_lines(conn.buf)
        end = head_end(conn.buf)
        if end is None:
            if len(conn.buf) > MAX_HEAD:
                self._refuse(conn, HttpError(431, "request head too large"), "malformed")
            return
        self._forget(conn)
        raw, rest = bytes(conn.buf[:end]), bytearray(conn.buf[end:])
        conn.buf = bytearray()
        try:
            head = parse_head(raw)
        except HttpError as e:
            self._refuse(conn, e, "malformed")
            return
        self.counts["requests"] += 1
        req = Request(self.app, conn, head, rest)
        try:
            route = self.app.prepare(req)
        except HttpError as e:
            self._refuse(conn, e, "refused")
            return
        except Exception:
            log.exception("http check %s %s", req.method, req.path)
            self._refuse(conn, HttpError(500, "internal error"), "refused")
            return
        self._start_worker(conn, req, route)

    def _start_worker(self, conn: _Conn, req: Request, route: Route) -> None:
        with self.lock:
            full = self.active >= self.app.max_connections or (
                req.anonymous and self.active_anonymous >= self.app.max_connections // 2
            )
            if not full:
                self.active += 1
                self.active_anonymous += req.anonymous
        if full:
            self._warn(f"{self.active} requests being served: answering 503")
            self._refuse(conn, HttpError(503, "busy: try again", {"Retry-After": "1"}), "busy")
            return
        name = f"http-{req.path[:24]}"
        try:
            threading.Thread(target=self._work, args=(req, route), name=name, daemon=True).start()
        except RuntimeError:  # no thread to be had
            self._release(req)
            self._refuse(conn, HttpError(503, "busy: try again", {"Retry-After": "1"}), "busy")

    def _release(self, req: Request) -> None:
        with self.lock:
            self.active -= 1
            self.active_anonymous -= req.anonymous

    def _error_bytes(self, e: HttpError) -> bytes:
        body = (e.message + "\n").encode()
        return response_head(e.status, _plain(e.status, body, "text/plain; charset=utf-8",
                                              e.headers), close=True) + body  # fmt: skip

    def _refuse(self, conn: _Conn, e: HttpError, kind: str) -> None:
        """Answer on the loop's thread (best effort, without blocking) and close after a
        short linger, so the answer is read before the socket goes."""
        self.counts[kind] += 1
        self._forget(conn)
        try:
            conn.sock.send(self._error_bytes(e))
            conn.sock.shutdown(socket.SHUT_WR)
        except OSError:
            conn.close()
            return
        conn.lingering = True
        conn.buf = bytearray()
        conn.deadline = time.monotonic() + LINGER_S
        self._wait_for_head(conn)

    # -- the worker ---------------------------------------------------------------------
    def _work(self, req: Request, route: Route) -> None:
        conn = req.conn
        sock = conn.sock
        try:
            sock.setblocking(True)
            sock.settimeout(self.app.client_timeout)
            self._run_handler(req, route)
        finally:
            self._release(req)
        if req.keep_alive and req.responded and not req.streaming:
            try:
                sock.setblocking(False)
            except OSError:
                conn.close()
                return
            conn.buf = req._rest
            self.give_back(conn)
        else:
            self._close(conn, req)

    def _run_handler(self, req: Request, route: Route) -> None:
        try:
            route.handler(req)
            if not req.responded:
                raise RuntimeError("the handler sent no answer")
        except HttpError as e:
            if not req.responded:
                self._answer(req, e.status, e.message + "\n", e.headers)
            req.keep_alive = req.keep_alive and not req.streaming
        except OSError as e:  # the client went away, or stopped reading
            self.counts["gone"] += 1
            log.debug("http %s %s %s: %s", req.client[0], req.method, req.path, e)
            req.keep_alive = False
        except Exception:
            log.exception("http %s %s", req.method, req.path)
            req.keep_alive = False
            if not req.responded:
                self._answer(req, 500, "internal error\n")

    def _answer(self, req: Request, status: int, text: str, headers: Any = None) -> None:
        try:
            req.send(status, text, headers=headers)
        except OSError as e:
            log.debug("http %s: %s", req.client[0], e)
            req.keep_alive = False

    def _close(self, conn: _Conn, req: Request) -> None:
        """Close after the answer; what the client may still be sending is read and dropped
        for a moment first (closing with unread data would reset the connection and could
        destroy the answer before the client reads it)."""
        try:
            conn.sock.shutdown(socket.SHUT_WR)
            conn.sock.setblocking(False)
        except OSError:
            conn.close()
            return
        conn.lingering = True
        conn.buf = bytearray()
        self.give_back(conn)

    def _warn(self, text: str) -> None:
        now = time.monotonic()
        if now - self._warned >= WARN_EVERY_S:
            self._warned = now
            log.warning("http: %s", text)

    def _close_all(self) -> None:
        for conn in list(self.pending.values()):
            conn.close()
        self.pending.clear()
        while True:
            try:
                self.returned.get_nowait().close()
            except queue.Empty:
                break
        for s in (self.listener, self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                s.close()
        self.sel.close()

    def stats(self) -> dict[str, int]:
        return {"active": self.active, "waiting": len(self.pending), **self.counts}


class HttpServer:
    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8080,
        client_timeout: float = 10.0,
        nice: int = 0,
        max_connections: int = 64,
        request_timeout: float = 10.0,
        max_pending: int = 128,
    ) -> None:
        self.host = host
        self.nice = nice  # added to the server's threads' nice value: tracking comes first
        self.requested_port = port
        self.client_timeout = client_timeout  # a stalled write gives up after this
        self.request_timeout = request_timeout
        self.max_connections = max_connections  # requests served at once (threads)
        self.max_pending = max_pending  # connections waiting for their request heads
        self.routes: list[Route] = []
        self.checks: list[Check] = []
        self.stopping = threading.Event()
        self._httpd: _Loop | None = None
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
        """`check(request)` runs before every handler; it raises HttpError to refuse. It
        runs on the head reader's thread: it must not block."""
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

    def prepare(self, req: Request) -> Route:
        """The route for `req` once every check has passed (HttpError otherwise)."""
        route = self.match(req.path)
        if route is None:
            raise HttpError(404)
        if req.method not in route.methods and not (
            req.method == "HEAD" and "GET" in route.methods
        ):
            raise HttpError(405, headers={"Allow": ", ".join(route.methods)})
        for check in self.checks:
            check(req)
        return route

    # -- running --------------------------------------------------------------------
    def start(self) -> HttpServer:
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((self.host, self.requested_port))
            sock.listen(128)
            sock.setblocking(False)
        except OSError:
            sock.close()
            raise
        self._httpd = _Loop(self, sock)
        self.stopping.clear()
        self._thread = threading.Thread(target=self._serve, args=(self._httpd,), name="http",
                                        daemon=True)  # fmt: skip
        self._thread.start()
        log.info("http server on %s", self.url("/"))
        return self

    def _serve(self, loop: _Loop) -> None:
        from device.service.priority import lower_this_thread  # noqa: PLC0415

        lower_this_thread(self.nice)  # each request's thread starts from this one
        loop.run()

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

    def stats(self) -> dict[str, int]:
        """Requests served and refused, by reason; connections waiting and being served."""
        return self._httpd.stats() if self._httpd is not None else {}

    def stop(self) -> None:
        self.stopping.set()
        if self._httpd is not None:
            self._httpd.wake()
        if self._thread is not None:
            self._thread.join(5)
            self._thread = None
        self._httpd = None


def from_config(h: HttpSettings, nice: int = 0) -> HttpServer:
    return HttpServer(h.host, h.port, nice=nice, request_timeout=h.request_timeout)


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
        req.connection.settimeout(req.server.client_timeout)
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
