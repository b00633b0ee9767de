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

import logging
import socket
import threading
from collections.abc import Iterable

from device.core.priority import lower_this_thread
from device.web.http_head import HttpError
from device.web.http_loop import HeadReader
from device.web.http_request import Check, Handler, Request, Route
from device.web.mjpeg import MjpegStream
from device.web.settings import HttpSettings

__all__ = ["HttpError", "HttpServer", "MjpegStream", "Request"]

log = logging.getLogger("device.http_server")  # the name its log lines have always had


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
        self._httpd: HeadReader | None = None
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
        self._httpd = HeadReader(self, sock)
        self.stopping.clear()
        self._thread = threading.Thread(
            target=self._serve, args=(self._httpd,), name="http", daemon=True
        )
        self._thread.start()
        log.info("http server on %s", self.url("/"))
        return self

    def _serve(self, loop: HeadReader) -> None:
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
