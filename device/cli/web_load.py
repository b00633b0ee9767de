"""The clients `facear bench web` (device/cli/bench_web.py) loads the service with: stream
readers, slow clients trickling request heads, an authenticated status poller; and the CPU
time a process used."""

from __future__ import annotations

import contextlib
import http.client
import os
import socket
import threading
import time
from pathlib import Path
from typing import Any


def cpu_seconds(pid: int) -> float:
    """CPU time of the process and its live children (the renderer's process)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    own = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    children: list[str] = []
    for task in Path(f"/proc/{pid}/task").iterdir():  # a child belongs to the thread that made it
        with contextlib.suppress(OSError):
            children += (task / "children").read_text().split()
    return own + sum(cpu_seconds(int(c)) for c in children if Path(f"/proc/{c}").exists())


class Reader(threading.Thread):
    """Reads a streaming HTTP response and discards it, counting bytes."""

    def __init__(self, port: int, path: str) -> None:
        super().__init__(daemon=True, name=f"bench-{path}")
        self.port, self.path = port, path
        self.bytes = 0
        self.stop = threading.Event()

    def run(self) -> None:
        with socket.create_connection(("127.0.0.1", self.port), timeout=5) as s:
            s.sendall(f"GET {self.path} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n".encode())
            while not self.stop.is_set():
                try:
                    chunk = s.recv(65536)
                except TimeoutError:
                    continue
                if not chunk:
                    return
                self.bytes += len(chunk)


class SlowClients(threading.Thread):
    """`count` sockets that send a request head one byte every `interval` seconds and never
    finish it; a socket the server closes (its request deadline) is opened again at once.
    One thread for all of them."""

    HEAD = b"GET /api/status HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: "

    def __init__(self, port: int, count: int = 100, interval: float = 1.0) -> None:
        super().__init__(daemon=True, name="bench-slow-clients")
        self.port, self.count, self.interval = port, count, interval
        self.stop = threading.Event()
        self.open = 0  # sockets connected now
        self.reconnects = 0  # times the server closed one (deadline, or dropped as oldest)
        self.answers = 0  # of those, the times it answered first (408)
        self.sent = 0  # bytes trickled

    def _connect(self) -> tuple[socket.socket, int] | None:
        try:
            s = socket.create_connection(("127.0.0.1", self.port), timeout=5)
        except OSError:
            return None
        s.setblocking(False)
        return s, 0

    def _tick(self, conn: tuple[socket.socket, int]) -> tuple[socket.socket, int] | None:
        s, pos = conn
        try:
            data = s.recv(4096)
        except BlockingIOError:
            data = None
        except OSError:
            data = b""
        if data is not None:  # answered or closed: the server let go of it
            self.answers += bool(data)
            self.reconnects += 1
            s.close()
            return self._connect()
        byte = self.HEAD[pos : pos + 1] or b"a"
        try:
            s.send(byte)
        except OSError:
            return (s, pos)  # the next tick sees it closed
        self.sent += 1
        return s, pos + 1

    def run(self) -> None:
        conns = [self._connect() for _ in range(self.count)]
        while not self.stop.wait(self.interval):
            conns = [self._tick(c) if c is not None else self._connect() for c in conns]
            self.open = sum(c is not None for c in conns)
        for c in conns:
            if c is not None:
                c[0].close()


class StatusPoller(threading.Thread):
    """An authenticated client asking for /api/status every `interval` s, a new connection
    each time: every answer's status and time (connect to last byte)."""

    def __init__(self, port: int, token: str | None, interval: float = 0.2) -> None:
        super().__init__(daemon=True, name="bench-status-poller")
        self.port, self.token, self.interval = port, token, interval
        self.stop = threading.Event()
        self.results: list[tuple[int, float]] = []  # (status or -1 on error, seconds)

    def ask(self) -> tuple[int, float]:
        t = time.perf_counter()
        headers = {"Authorization": f"Bearer {self.token}"} if self.token else {}
        try:
            conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=60)
            conn.request("GET", "/api/status", headers=headers)
            r = conn.getresponse()
            r.read()
            conn.close()
            status = r.status
        except (OSError, http.client.HTTPException):
            status = -1
        return status, time.perf_counter() - t

    def run(self) -> None:
        while not self.stop.is_set():
            self.results.append(self.ask())
            self.stop.wait(self.interval)

    def summary(self) -> dict[str, Any]:
        times = sorted(t for _, t in self.results)
        return {
            "answers": len(self.results),
            "ok": sum(s == 200 for s, _ in self.results),
            "worst_ms": 1000 * times[-1] if times else None,
            "median_ms": 1000 * times[len(times) // 2] if times else None,
        }
