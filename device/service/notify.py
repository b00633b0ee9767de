"""The systemd notify protocol (sd_notify(3)), implemented here: a few datagrams of
"KEY=value" lines to the AF_UNIX socket named by $NOTIFY_SOCKET.

    n = Notifier.from_env()          # disabled (every call a no-op) outside systemd
    n.ready("tracking")              # READY=1 + STATUS=
    n.watchdog()                     # WATCHDOG=1, every n.watchdog_interval seconds
    n.status("12.5 fps, face yes")   # STATUS=
    n.stopping()                     # STOPPING=1
    n.extend_watchdog(180)           # WATCHDOG_USEC=180000000 for a long known wait ...
    n.restore_watchdog()             # ... and back to $WATCHDOG_USEC

A leading '@' in $NOTIFY_SOCKET is the abstract namespace. $WATCHDOG_USEC (with
$WATCHDOG_PID, when set, naming this process) enables the watchdog; the interval returned is
half of it, as sd_watchdog_enabled(3) advises. Sending never blocks and never raises: a
notification that cannot be delivered is logged once and dropped, as libsystemd does.

NotifyListener is the receiving end (what systemd does with the socket), for tests and for
watching a service by hand.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import struct
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

log = logging.getLogger("facear.notify")


def _address(name: str) -> str | bytes:
    if name.startswith("@"):
        return b"\0" + name[1:].encode()
    return name


class Notifier:
    def __init__(self, socket_name: str | None, watchdog_usec: int | None = None) -> None:
        self.socket_name = socket_name or None
        self.watchdog_usec = watchdog_usec if watchdog_usec and watchdog_usec > 0 else None
        self._sock: socket.socket | None = None
        self._lock = threading.Lock()
        self._failed = False
        self.sent = 0

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None) -> Notifier:
        env = os.environ if environ is None else environ
        name = env.get("NOTIFY_SOCKET") or None
        if name is not None and not (name.startswith("/") or name.startswith("@")):
            log.warning("NOTIFY_SOCKET=%r is neither a path nor @abstract: ignored", name)
            name = None
        usec: int | None = None
        raw = env.get("WATCHDOG_USEC")
        pid = env.get("WATCHDOG_PID")
        if raw:
            try:
                usec = int(raw)
            except ValueError:
                log.warning("WATCHDOG_USEC=%r is not a number: watchdog off", raw)
            if pid and pid != str(os.getpid()):
                usec = None  # the watchdog is meant for another process (our parent, say)
        return cls(name, usec)

    @property
    def enabled(self) -> bool:
        return self.socket_name is not None

    @property
    def watchdog_interval(self) -> float | None:
        """Seconds between WATCHDOG=1 pings (half the watchdog timeout), or None."""
        if not self.enabled or self.watchdog_usec is None:
            return None
        return self.watchdog_usec / 2e6

    def notify(self, **fields: object) -> bool:
        """Send one datagram of KEY=value lines (keys upper-cased). True if it went out."""
        if not self.enabled:
            return False
        lines = []
        for key, value in fields.items():
            text = str(value).replace("\n", " ")  # one value per line, by the protocol
            lines.append(f"{key.upper()}={text}")
        return self._send("\n".join(lines).encode())

    def ready(self, status: str | None = None) -> bool:
        return self.notify(READY=1, **({"STATUS": status} if status else {}))

    def watchdog(self) -> bool:
        return self.notify(WATCHDOG=1)

    def status(self, text: str) -> bool:
        return self.notify(STATUS=text)

    def reloading(self) -> bool:
        usec = time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000
        return self.notify(RELOADING=1, MONOTONIC_USEC=usec)

    def extend_watchdog(self, seconds: float) -> bool:
        """Raise the watchdog timeout for a long known wait (WATCHDOG_USEC=, systemd >= 236),
        with a ping; restore_watchdog() sets WatchdogSec back."""
        if self.watchdog_interval is None:
            return False
        return self.notify(WATCHDOG=1, WATCHDOG_USEC=int(seconds * 1e6))

    def restore_watchdog(self) -> bool:
        if self.watchdog_interval is None:
            return False
        return self.notify(WATCHDOG=1, WATCHDOG_USEC=self.watchdog_usec)

    def stopping(self, status: str | None = None) -> bool:
        return self.notify(STOPPING=1, **({"STATUS": status} if status else {}))

    def _send(self, data: bytes) -> bool:
        assert self.socket_name is not None
        with self._lock:
            try:
                if self._sock is None:
                    self._sock = socket.socket(
                        socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC
                    )
                self._sock.sendto(data, socket.MSG_DONTWAIT, _address(self.socket_name))
            except OSError as e:
                level = logging.DEBUG if self._failed else logging.WARNING
                log.log(level, "notify %s: %s (dropped %r)", self.socket_name, e, data[:40])
                self._failed = True
                return False
            self.sent += 1
            return True

    def close(self) -> None:
        with self._lock:
            if self._sock is not None:
                self._sock.close()
                self._sock = None


# ---------------------------------------------------------------- the receiving end


@dataclass
class Message:
    t: float  # time.monotonic() on arrival
    fields: dict[str, str]
    pid: int | None = None  # the sender's pid, from SCM_CREDENTIALS (what NotifyAccess= uses)
    raw: bytes = b""


@dataclass
class NotifyListener:
    """An AF_UNIX datagram socket bound at `path` (or '@name'), collecting what arrives."""

    path: str
    messages: list[Message] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_PASSCRED, 1)
        self._sock.bind(_address(self.path))
        self._sock.settimeout(0.2)
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="notify-listener", daemon=True)
        self._thread.start()

    @property
    def env(self) -> dict[str, str]:
        return {"NOTIFY_SOCKET": self.path}

    def _run(self) -> None:
        creds = socket.CMSG_SPACE(struct.calcsize("3i"))
        while not self._stop.is_set():
            try:
                data, anc, _flags, _addr = self._sock.recvmsg(4096, creds)
            except TimeoutError:
                continue
            except OSError:
                return
            pid = None
            for level, kind, payload in anc:
                if level == socket.SOL_SOCKET and kind == socket.SCM_CREDENTIALS:
                    pid = struct.unpack("3i", payload[: struct.calcsize("3i")])[0]
            fields = dict(
                line.split("=", 1)
                for line in data.decode(errors="replace").split("\n")
                if "=" in line
            )
            with self._cond:
                self.messages.append(Message(time.monotonic(), fields, pid, data))
                self._cond.notify_all()

    def with_key(self, key: str, value: str | None = None) -> list[Message]:
        with self._cond:
            return [
                m
                for m in self.messages
                if key in m.fields and (value is None or m.fields[key] == value)
            ]

    def wait_for(
        self, key: str, value: str | None = None, timeout: float = 10.0, after: float = 0.0
    ) -> Message | None:
        """The first message with KEY (=value) that arrived after `after`, waiting for it."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for m in self.messages:
                    if m.t >= after and key in m.fields and value in (None, m.fields[key]):
                        return m
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        self._sock.close()
        if not self.path.startswith("@"):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.path)
