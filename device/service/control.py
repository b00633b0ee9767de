"""The service's local control socket: a unix stream socket (mode 0660: the service's user
and group, e.g. members of group `facear`) that `facear calibrate` talks to.

Protocol: one request per connection, one JSON object per line each way.

    -> {"cmd": "calibrate"}   <- {"ok": true, "accepted": true, "calibration": {...}}
    -> {"cmd": "status"}      <- {"ok": true, "status": {...}}   (what STATUS= summarises)
    -> anything else          <- {"ok": false, "error": "..."}

The socket is bound, chmod'ed to 0660 and only then listened on, so no client can connect
through wider permissions in between. A leftover socket file from a killed service is
replaced; one that still answers means another service runs there, which is an error.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import select
import socket
import stat
import struct
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from device.core.errors import FaceARError, InputError

log = logging.getLogger("facear.control")

Handler = Callable[[dict[str, Any]], dict[str, Any]]
MAX_REQUEST = 64 * 1024
MODE = 0o660


class ControlServer:
    def __init__(self, path: str | os.PathLike[str], handler: Handler, mode: int = MODE) -> None:
        self.path = Path(path)
        self.handler = handler
        self.mode = mode
        self.requests = 0
        self._sock: socket.socket | None = None
        self._inode: tuple[int, int] | None = None
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
        self._thread = threading.Thread(target=self._serve, name="control", daemon=True)

    def start(self) -> ControlServer:
        self._clear_stale()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
        try:
            sock.bind(str(self.path))
            os.chmod(self.path, self.mode)  # before listen(): nobody can connect until then
            sock.listen(8)
        except OSError as e:
            sock.close()
            raise InputError(f"control socket {self.path}: {e.strerror or e}") from None
        st = os.stat(self.path)
        self._inode = (st.st_dev, st.st_ino)
        self._sock = sock
        self._thread.start()
        log.info("control socket %s (mode %o)", self.path, self.mode)
        return self

    def _clear_stale(self) -> None:
        try:
            st = os.lstat(self.path)
        except FileNotFoundError:
            return
        if not stat.S_ISSOCK(st.st_mode):
            raise InputError(f"control socket {self.path}: exists and is not a socket")
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
        probe.settimeout(1.0)
        try:
            probe.connect(str(self.path))
        except OSError:  # refused: a socket left by a service that was killed
            os.unlink(self.path)
            return
        finally:
            probe.close()
        raise InputError(f"control socket {self.path}: another facear service is listening")

    def _serve(self) -> None:
        assert self._sock is not None
        while not self._stop.is_set():
            ready, _, _ = select.select([self._sock.fileno(), self._wake_r], [], [])
            if self._wake_r in ready:
                return
            try:
                conn, _ = self._sock.accept()
            except OSError:
                continue
            with conn:
                try:
                    self._answer(conn)
                except Exception:  # one bad client must not end the server
                    log.exception("control: request failed")

    def _answer(self, conn: socket.socket) -> None:
        conn.settimeout(2.0)
        data = b""
        try:
            while b"\n" not in data and len(data) < MAX_REQUEST:
                chunk = conn.recv(4096)
                if not chunk:
                    break
                data += chunk
        except TimeoutError:
            return
        self.requests += 1
        try:
            doc = json.loads(data.split(b"\n", 1)[0] or b"null")
            if not isinstance(doc, dict) or not isinstance(doc.get("cmd"), str):
                raise ValueError('expected {"cmd": "..."}')
        except ValueError as e:
            reply: dict[str, Any] = {"ok": False, "error": f"bad request: {e}"}
        else:
            log.debug("control: %s from uid %s", doc["cmd"], peer_uid(conn))
            reply = self.handler(doc)
        with contextlib.suppress(OSError):
            conn.sendall((json.dumps(reply) + "\n").encode())

    def close(self) -> None:
        self._stop.set()
        with contextlib.suppress(OSError):
            os.write(self._wake_w, b"x")
        if self._thread.is_alive():
            self._thread.join(2.0)
        if self._sock is not None:
            self._sock.close()
            self._sock = None
            with contextlib.suppress(OSError):  # only our own socket file
                st = os.stat(self.path)
                if (st.st_dev, st.st_ino) == self._inode:
                    os.unlink(self.path)
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)


def peer_uid(conn: socket.socket) -> int | None:
    try:
        creds = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    except OSError:
        return None
    return struct.unpack("3i", creds)[1]


class ControlError(FaceARError):
    """No service answers on the control socket (exit status 2, like a missing input)."""

    exit_code = 2


def request(path: str | os.PathLike[str], doc: dict[str, Any], timeout: float = 5.0) -> dict:
    """Send one request to the service at `path` and return its reply."""
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
    sock.settimeout(timeout)
    try:
        try:
            sock.connect(str(path))
        except FileNotFoundError:
            raise ControlError(
                f"{path}: no control socket (is facear.service running, with "
                "service.control_socket or a RuntimeDirectory?)"
            ) from None
        except PermissionError:
            raise ControlError(
                f"{path}: permission denied (the socket is for the service's group: "
                "add yourself to group facear)"
            ) from None
        except ConnectionRefusedError:
            raise ControlError(f"{path}: nothing listens (the service is not running)") from None
        sock.sendall((json.dumps(doc) + "\n").encode())
        data = b""
        while not data.endswith(b"\n"):
            chunk = sock.recv(65536)
            if not chunk:
                break
            data += chunk
    except TimeoutError:
        raise ControlError(f"{path}: the service did not answer within {timeout:g} s") from None
    finally:
        sock.close()
    try:
        reply = json.loads(data)
    except ValueError:
        raise ControlError(f"{path}: unreadable reply {data[:80]!r}") from None
    if not isinstance(reply, dict):
        raise ControlError(f"{path}: unexpected reply {reply!r}")
    return reply
