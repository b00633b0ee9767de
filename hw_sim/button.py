"""Simulated calibration buttons for tests.

- UinputButton: a real kernel input device made through /dev/uinput (the VM harness has
  uinput; the host here has not). It has a name, so a udev rule can link it; press() sends
  EV_KEY 1, SYN, EV_KEY 0, SYN as a keyboard's button would.
- FifoButton: a named pipe standing in for /dev/input/eventN where there is no uinput: the
  reader gets the same struct input_event records (the ioctls a real device answers fail on
  a FIFO, which the reader tolerates). Closing it is an unplug.
- FakeGpiod + GpioButtonSim: a stand-in for the `gpiod` package (libgpiod v2) at its API
  boundary: request_lines() and the LineRequest it returns are simulated (edge events with
  the kernel's semantics: active-low inverts the reported edges, edge_detection filters them,
  debounce_period drops edges closer than it); the settings, enums and EdgeEvent objects are
  the real package's. The Debian kernel of the VM harness has no gpio-sim, so this is where
  the GPIO path is tested.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import struct
import threading
import time
from collections.abc import Iterable
from datetime import timedelta
from pathlib import Path
from typing import Any

from device.triggers.evdev import EV_KEY, EV_SYN, SYN_REPORT, encode_event, key_code
from device.v4l2.abi import _IOC, _IOC_NONE, _IOC_READ, _IOW

# ---------------------------------------------------------------- uinput (a real device)

UINPUT_MAX_NAME_SIZE = 80
_SETUP = struct.Struct(f"HHHH{UINPUT_MAX_NAME_SIZE}sI")  # struct uinput_setup
UI_DEV_CREATE = _IOC(_IOC_NONE, "U", 1, 0)
UI_DEV_DESTROY = _IOC(_IOC_NONE, "U", 2, 0)
UI_DEV_SETUP = _IOW("U", 3, _SETUP.size)
UI_SET_EVBIT = _IOW("U", 100, struct.calcsize("i"))
UI_SET_KEYBIT = _IOW("U", 101, struct.calcsize("i"))
BUS_USB = 0x03


def UI_GET_SYSNAME(length: int) -> int:  # noqa: N802 - the C name
    return _IOC(_IOC_READ, "U", 44, length)


class UinputButton:
    """A kernel input device with the given keys; `event_path` is its /dev/input/eventN."""

    def __init__(
        self,
        name: str = "FaceAR button",
        keys: Iterable[str | int] = ("KEY_F12",),
        vendor: int = 0x1209,
        product: int = 0xFACE,
    ) -> None:
        self.name = name
        self.codes = [key_code(k) for k in keys]
        self.fd = os.open("/dev/uinput", os.O_WRONLY | os.O_NONBLOCK | os.O_CLOEXEC)
        try:
            fcntl.ioctl(self.fd, UI_SET_EVBIT, EV_KEY)
            for code in self.codes:
                fcntl.ioctl(self.fd, UI_SET_KEYBIT, code)
            setup = _SETUP.pack(BUS_USB, vendor, product, 1, name.encode()[:79], 0)
            fcntl.ioctl(self.fd, UI_DEV_SETUP, setup)
            fcntl.ioctl(self.fd, UI_DEV_CREATE)
            self.sysname = self._sysname()
            self.event_path = self._event_node()
        except BaseException:
            os.close(self.fd)
            raise

    def _sysname(self) -> str:
        buf = bytearray(64)
        fcntl.ioctl(self.fd, UI_GET_SYSNAME(len(buf)), buf)
        return bytes(buf).split(b"\0", 1)[0].decode()

    def _event_node(self, timeout: float = 5.0) -> str:
        folder = Path("/sys/devices/virtual/input") / self.sysname
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for child in folder.glob("event*"):
                node = Path("/dev/input") / child.name
                if node.exists():
                    return str(node)
            time.sleep(0.02)
        raise OSError(f"{folder}: no event node appeared within {timeout:g} s")

    def press(self, key: str | int | None = None, hold_s: float = 0.05) -> None:
        code = key_code(key) if key is not None else self.codes[0]
        for value in (1, 0):
            os.write(self.fd, encode_event(EV_KEY, code, value))
            os.write(self.fd, encode_event(EV_SYN, SYN_REPORT, 0))
            if value:
                time.sleep(hold_s)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            fcntl.ioctl(self.fd, UI_DEV_DESTROY)
        os.close(self.fd)

    def __enter__(self) -> UinputButton:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------- a FIFO as /dev/input/eventN


class FifoButton:
    """A named pipe at `path` that carries input_event records, as /dev/input/eventN would."""

    def __init__(self, path: str | Path, key: str | int = "KEY_F12") -> None:
        self.path = str(path)
        self.code = key_code(key)
        if not os.path.exists(self.path):
            os.mkfifo(self.path, 0o600)
        self._fd: int | None = None

    def _writer(self, timeout: float = 5.0) -> int:
        """Open the write end once the reader has the FIFO open (ENXIO until then)."""
        deadline = time.monotonic() + timeout
        while self._fd is None:
            try:
                self._fd = os.open(self.path, os.O_WRONLY | os.O_NONBLOCK | os.O_CLOEXEC)
            except OSError as e:
                if e.errno != errno.ENXIO or time.monotonic() > deadline:
                    raise
                time.sleep(0.02)
        return self._fd

    def send(self, kind: int, code: int, value: int) -> None:
        os.write(self._writer(), encode_event(kind, code, value, time.time()))

    def press(self, key: str | int | None = None, repeats: int = 0) -> None:
        """Press (with `repeats` auto-repeat events) and release, each followed by SYN."""
        code = key_code(key) if key is not None else self.code
        fd = self._writer()
        events = [(EV_KEY, code, 1)] + [(EV_KEY, code, 2)] * repeats + [(EV_KEY, code, 0)]
        data = b"".join(
            encode_event(k, c, v) + encode_event(EV_SYN, SYN_REPORT, 0) for k, c, v in events
        )
        os.write(fd, data)

    def unplug(self) -> None:
        """Close the write end: the reader sees end-of-file, as ENODEV on a real device."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def close(self) -> None:
        self.unplug()
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)


# ---------------------------------------------------------------- gpiod at its API boundary


class _Line:
    def __init__(self, offset: int, name: str) -> None:
        self.offset = offset
        self.name = name
        self.physical = 1  # the level on the pin: a pulled-up input reads high
        self.settings: Any = None
        self.request: FakeLineRequest | None = None
        self.last_edge_ns: int | None = None
        self.values: list[tuple[float, Any]] = []  # (time, Value) written to an output


class FakeLineRequest:
    """What gpiod.request_lines returns (a gpiod.LineRequest's methods that FaceAR uses)."""

    def __init__(self, chip: FakeGpiod, path: str, lines: dict[int, _Line], consumer: str) -> None:
        self.chip_name = path
        self.consumer = consumer
        self._chip = chip
        self._lines = lines
        self._events: list[Any] = []
        self._cond = threading.Condition()
        self.released = False
        self.offsets = sorted(lines)

    def _offset(self, line: int | str) -> int:
        for off, ln in self._lines.items():
            if line in (off, ln.name):
                return off
        raise ValueError(f"line {line!r} is not in this request")

    def wait_edge_events(self, timeout: timedelta | float | None = None) -> bool:
        seconds = timeout.total_seconds() if isinstance(timeout, timedelta) else timeout
        with self._cond:
            if not self._events and not self.released:
                self._cond.wait(seconds)
            return bool(self._events)

    def read_edge_events(self, max_events: int | None = None) -> list[Any]:
        with self._cond:
            n = len(self._events) if max_events is None else max_events
            out, self._events = self._events[:n], self._events[n:]
            return out

    def _push(self, event: Any) -> None:
        with self._cond:
            self._events.append(event)
            self._cond.notify_all()

    def set_value(self, line: int | str, value: Any) -> None:
        ln = self._lines[self._offset(line)]
        ln.values.append((time.monotonic(), value))

    def get_value(self, line: int | str) -> Any:
        gpiod = self._chip.gpiod
        ln = self._lines[self._offset(line)]
        active = ln.physical ^ bool(ln.settings.active_low)
        return gpiod.line.Value.ACTIVE if active else gpiod.line.Value.INACTIVE

    def release(self) -> None:
        with self._cond:
            self.released = True
            for ln in self._lines.values():
                ln.request = None
            self._cond.notify_all()


class FakeGpiod:
    """Stands in for `import gpiod`: chips are {path: {offset: name}}; everything else
    (LineSettings, line enums, EdgeEvent) is the real package's."""

    def __init__(self, chips: dict[str, dict[int, str]] | None = None, debounce: bool = True):
        import gpiod  # noqa: PLC0415 - the real package: its types and enums

        self.gpiod = gpiod
        self.line = gpiod.line
        self.LineSettings = gpiod.LineSettings  # noqa: N815 - the package's name
        self.EdgeEvent = gpiod.EdgeEvent  # noqa: N815
        self.debounce = debounce  # False: a request with a debounce period fails (EINVAL)
        chips = chips if chips is not None else {"/dev/gpiochip0": {17: "GPIO17", 27: "GPIO27"}}
        self.chips = {p: {o: _Line(o, n) for o, n in lines.items()} for p, lines in chips.items()}
        self.requests: list[FakeLineRequest] = []
        self._seqno = 0

    def request_lines(
        self, path: str, config: dict[Any, Any], consumer: str | None = None, **_: Any
    ) -> FakeLineRequest:
        if path not in self.chips:
            raise FileNotFoundError(errno.ENOENT, "No such file or directory", path)
        chip = self.chips[path]
        taken: dict[int, _Line] = {}
        for keys, settings in config.items():
            for key in keys if isinstance(keys, tuple | list) else (keys,):
                line = next((ln for ln in chip.values() if key in (ln.offset, ln.name)), None)
                if line is None:
                    raise ValueError(f"line {key!r} not found on {path}")
                if line.request is not None:
                    raise OSError(errno.EBUSY, "Device or resource busy", path)
                if settings.debounce_period and not self.debounce:
                    raise OSError(errno.EINVAL, "Invalid argument", path)
                taken[line.offset] = line
                line.settings = settings
        request = FakeLineRequest(self, path, taken, consumer or "?")
        for line in taken.values():
            line.request = request
        self.requests.append(request)
        return request

    def set_physical(self, path: str, offset: int, level: int, t_ns: int | None = None) -> None:
        """The pin's level changes (a contact closes: 0, opens: 1): the request on the line
        gets an edge event as the kernel would report it."""
        line = self.chips[path][offset]
        if line.physical == level:
            return
        line.physical = level
        request, settings = line.request, line.settings
        if request is None or settings is None:
            return
        t_ns = time.monotonic_ns() if t_ns is None else t_ns
        period = int(settings.debounce_period.total_seconds() * 1e9) if self.debounce else 0
        if period and line.last_edge_ns is not None and t_ns - line.last_edge_ns < period:
            line.last_edge_ns = t_ns  # bounce within the debounce period: swallowed
            return
        line.last_edge_ns = t_ns
        rising = bool(level) ^ bool(settings.active_low)  # the logical value's edge
        edge = self.line.Edge
        wanted = settings.edge_detection
        if (
            wanted == edge.NONE
            or (wanted == edge.RISING and not rising)
            or (wanted == edge.FALLING and rising)
        ):
            return
        self._seqno += 1
        kind = self.EdgeEvent.Type.RISING_EDGE if rising else self.EdgeEvent.Type.FALLING_EDGE
        request._push(self.EdgeEvent(kind.value, t_ns, offset, self._seqno, self._seqno))


class GpioButtonSim:
    """A push-button between a line of a FakeGpiod chip and ground."""

    def __init__(self, gpiod: FakeGpiod, chip: str = "/dev/gpiochip0", line: int = 17) -> None:
        self.gpiod, self.chip, self.line = gpiod, chip, line

    def press(self, hold_s: float = 0.1, bounces: int = 0, bounce_us: int = 300) -> None:
        """Close the contact (bouncing `bounces` times, `bounce_us` apart), hold, release
        (bouncing as well). Edge timestamps are the simulated contact's own."""
        t = time.monotonic_ns()
        for level in (0, 1):
            self.gpiod.set_physical(self.chip, self.line, level, t)
            for _ in range(bounces):  # the contact chatters, then settles at `level`
                t += bounce_us * 1000
                self.gpiod.set_physical(self.chip, self.line, 1 - level, t)
                t += bounce_us * 1000
                self.gpiod.set_physical(self.chip, self.line, level, t)
            if level == 0:
                time.sleep(hold_s)
                t = max(t, time.monotonic_ns())
