"""The HTTP server's head reader: one thread that accepts connections, reads their request
heads without blocking, refuses on the spot and hands what passed to a worker thread each
(docs/web-console.md, "Slow and hostile clients")."""

from __future__ import annotations

import contextlib
import logging
import queue
import selectors
import socket
import threading
import time
from typing import Any, Protocol

from device.web.http_head import MAX_HEAD, HttpError, head_end, parse_head, skip_blank_lines
from device.web.http_request import Conn, Request, Route, Server, plain_fields, response_head

# the server's log lines keep their one logger name, whichever module writes them
log = logging.getLogger("device.http_server")  # the server's one logger (http_server.py)

LINGER_S = 2.0  # after an error answer, read and drop what the client still sends this long
WARN_EVERY_S = 30.0


class App(Server, Protocol):
    """What the head reader reads of its server (HttpServer)."""

    max_connections: int
    max_pending: int

    def prepare(self, req: Request) -> Route: ...


class HeadReader:
    """The head reader: accepts, reads heads, refuses, hands requests to worker threads and
    takes kept-alive connections back."""

    def __init__(self, app: App, listener: socket.socket) -> None:
        self.app = app
        self.listener = listener
        self.server_address = listener.getsockname()
        self.sel = selectors.DefaultSelector()
        self.pending: dict[socket.socket, Conn] = {}  # oldest first
        self.returned: queue.SimpleQueue[Conn] = queue.SimpleQueue()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self.lock = threading.Lock()
        self.active = 0
        self.active_anonymous = 0
        self.counts = {
            "requests": 0,
            "refused": 0,
            "malformed": 0,
            "busy": 0,
            "timed_out": 0,
            "dropped_oldest": 0,
            "gone": 0,
        }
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
                        if isinstance(key.data, Conn):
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

    def give_back(self, conn: Conn) -> None:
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
            conn = Conn(sock, addr, time.monotonic() + self.app.request_timeout)
            self._wait_for_head(conn)

    def _wait_for_head(self, conn: Conn) -> None:
        while len(self.pending) >= self.app.max_pending:
            self._drop_oldest()
        self.pending[conn.sock] = conn
        self.sel.register(conn.sock, selectors.EVENT_READ, conn)
        if conn.buf and not conn.lingering:
            self._try_head(conn)  # a pipelined request came with the previous one

    def _drop_oldest(self) -> None:
        conn = next(iter(self.pending.values()))
        self.counts["dropped_oldest"] += 1
        self._warn(
            f"{self.app.max_pending} connections waiting for their requests: "
            "dropping the oldest (slow or idle clients)"
        )
        self._forget(conn)
        conn.close()

    def _forget(self, conn: Conn) -> None:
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

    def _readable(self, conn: Conn) -> None:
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
                log.debug(
                    "http %s: request not complete in %g s", conn.addr[0], self.app.request_timeout
                )
                with contextlib.suppress(OSError):
                    conn.sock.send(
                        self._error_bytes(
                            HttpError(
                                408, f"request not complete in {self.app.request_timeout:g} s"
                            )
                        )
                    )
            conn.close()

    # -- a complete head ----------------------------------------------------------------
    def _try_head(self, conn: Conn) -> None:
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

    def _start_worker(self, conn: Conn, req: Request, route: Route) -> None:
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
        return (
            response_head(
                e.status,
                plain_fields(e.status, body, "text/plain; charset=utf-8", e.headers),
                close=True,
            )
            + body
        )

    def _refuse(self, conn: Conn, e: HttpError, kind: str) -> None:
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

    def _close(self, conn: Conn, req: Request) -> None:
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
