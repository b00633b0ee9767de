"""A request on the HTTP server (device/web/http_server.py) as its handler sees it, and
the bytes of an answer's head."""

from __future__ import annotations

import contextlib
import json
import socket
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from email.utils import formatdate
from http import HTTPStatus
from typing import Any, Protocol
from urllib.parse import parse_qs, urlsplit

from device.web.http_head import Head, HttpError


class Server(Protocol):
    """What a request reads of its server (HttpServer)."""

    stopping: threading.Event
    client_timeout: float
    request_timeout: float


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


def plain_fields(
    status: int, body: bytes, content_type: str, headers: dict[str, str] | None
) -> list[tuple[str, str]]:
    return [
        ("Content-Type", content_type),
        ("Content-Length", str(len(body))),
        ("Cache-Control", "no-store"),
        *(headers or {}).items(),
    ]


class Conn:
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


class Writer:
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

    def __init__(self, server: Server, conn: Conn, head: Head, rest: bytearray) -> None:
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
            if not chunk:  # the client stopped sending (a half-close still reads the answer)
                self.keep_alive = False
                raise HttpError(400, f"the request body ended after {len(data)} of {n} bytes")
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
        fields = plain_fields(status, data, content_type, headers)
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
        fields = [
            ("Content-Type", content_type),
            ("Cache-Control", "no-store, no-cache, must-revalidate"),
            ("Pragma", "no-cache"),
            *(headers or {}).items(),
        ]
        self.responded = True
        self.connection.sendall(response_head(200, fields, close=True))
        return Writer(self.connection)


Handler = Callable[[Request], None]
Check = Callable[[Request], None]


@dataclass
class Route:
    path: str
    handler: Handler
    methods: tuple[str, ...]
    prefix: bool
