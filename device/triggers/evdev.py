"""A key on an evdev input device (/dev/input/eventN) as a calibration button, read directly:
struct input_event records, no library.

A USB button, a foot switch or a keyboard shows up as /dev/input/eventN (udev links it under
/dev/input/by-id/ or, with our rules, /dev/facear/button). The reader thread opens it, checks
that it can report the key (EVIOCGBIT), optionally grabs it (EVIOCGRAB: its keys then reach no
console or desktop), and calls `on_press` for each press of the key (value 1; auto-repeat 2
and release 0 are ignored). A device that is missing or unplugged (ENODEV) is re-opened with
a backoff, so the button may be plugged in after the service started.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import logging
import os
import select
import struct
import threading
from collections.abc import Callable

from device.core.retry import Backoff
from device.v4l2.abi import _IOC, _IOC_READ, _IOW

log = logging.getLogger("facear.triggers")

# struct input_event: struct timeval (two native longs: the time32 layout on 32-bit ABIs,
# as the kernel's __kernel_ulong_t sec/usec), __u16 type, __u16 code, __s32 value
EVENT = struct.Struct("@llHHi")
EV_SYN, EV_KEY = 0x00, 0x01
SYN_REPORT = 0
KEY_MAX = 0x2FF
EVIOCGRAB = _IOW("E", 0x90, struct.calcsize("i"))


def EVIOCGNAME(length: int) -> int:  # noqa: N802 - the C name
    return _IOC(_IOC_READ, "E", 0x06, length)


def EVIOCGBIT(ev: int, length: int) -> int:  # noqa: N802
    return _IOC(_IOC_READ, "E", 0x20 + ev, length)


# <linux/input-event-codes.h>: the keys a button is likely to send (tests check them against
# the header); any other key by its number
KEYS: dict[str, int] = {
    "KEY_ESC": 1, "KEY_MINUS": 12, "KEY_EQUAL": 13, "KEY_BACKSPACE": 14, "KEY_TAB": 15,
    "KEY_ENTER": 28, "KEY_LEFTCTRL": 29, "KEY_LEFTSHIFT": 42, "KEY_SPACE": 57,
    "KEY_F11": 87, "KEY_F12": 88, "KEY_HOME": 102, "KEY_UP": 103, "KEY_PAGEUP": 104,
    "KEY_LEFT": 105, "KEY_RIGHT": 106, "KEY_END": 107, "KEY_DOWN": 108, "KEY_PAGEDOWN": 109,
    "KEY_INSERT": 110, "KEY_DELETE": 111, "KEY_MUTE": 113, "KEY_VOLUMEDOWN": 114,
    "KEY_VOLUMEUP": 115, "KEY_POWER": 116, "KEY_PAUSE": 119, "KEY_PROG1": 148,
    "KEY_NEXTSONG": 163, "KEY_PLAYPAUSE": 164, "KEY_PREVIOUSSONG": 165, "KEY_STOPCD": 166,
    "KEY_RECORD": 167, "KEY_PLAY": 207, "KEY_CAMERA": 212, "KEY_OK": 0x160,
    "KEY_SELECT": 0x161,
    "BTN_LEFT": 0x110, "BTN_RIGHT": 0x111, "BTN_MIDDLE": 0x112, "BTN_TRIGGER": 0x120,
    "BTN_THUMB": 0x121, "BTN_SOUTH": 0x130, "BTN_A": 0x130, "BTN_EAST": 0x131, "BTN_B": 0x131,
    "BTN_NORTH": 0x133, "BTN_X": 0x133, "BTN_WEST": 0x134, "BTN_Y": 0x134,
    "BTN_SELECT": 0x13A, "BTN_START": 0x13B,
}  # fmt: skip
KEYS.update({f"KEY_{d}": 2 + (int(d) - 1) % 10 for d in "1234567890"})
KEYS.update({f"KEY_{c}": 16 + i for i, c in enumerate("QWERTYUIOP")})
KEYS.update({f"KEY_{c}": 30 + i for i, c in enumerate("ASDFGHJKL")})
KEYS.update({f"KEY_{c}": 44 + i for i, c in enumerate("ZXCVBNM")})
KEYS.update({f"KEY_F{n}": 58 + n for n in range(1, 11)})
KEYS.update({f"KEY_F{n}": 170 + n for n in range(13, 25)})
KEYS.update({f"BTN_{n}": 0x100 + n for n in range(10)})


def key_code(key: str | int) -> int:
    """'KEY_F12' -> 88, 'f12' -> 88, 'BTN_0' -> 256, 28 -> 28, '0x100' -> 256."""
    if isinstance(key, bool) or not isinstance(key, str | int):  # a list from a config, ...
        raise ValueError("a key name (KEY_F12, BTN_0 ...) or a code number")
    if isinstance(key, int):
        code = key
    else:
        text = key.strip().upper()
        try:
            code = int(text, 0)
        except ValueError:
            name = text if text.startswith(("KEY_", "BTN_")) else f"KEY_{text}"
            if name not in KEYS:
                raise ValueError(
                    "a key name such as KEY_F12, KEY_ENTER, KEY_SPACE, BTN_0 (or a code number "
                    "from linux/input-event-codes.h)"
                ) from None
            code = KEYS[name]
    if not 0 < code <= KEY_MAX:
        raise ValueError(f"a key code in 1..{KEY_MAX}")
    return code


def key_name(code: int) -> str:
    return next((n for n, c in KEYS.items() if c == code), str(code))


def parse_events(buf: bytearray) -> list[tuple[int, int, int]]:
    """Whole input_event records off the front of `buf` -> [(type, code, value)]."""
    out = []
    n = len(buf) // EVENT.size
    for i in range(n):
        _s, _us, kind, code, value = EVENT.unpack_from(buf, i * EVENT.size)
        out.append((kind, code, value))
    del buf[: n * EVENT.size]
    return out


def encode_event(kind: int, code: int, value: int, t: float = 0.0) -> bytes:
    sec = int(t)
    return EVENT.pack(sec, int((t - sec) * 1e6), kind, code, value)


class EvdevKey:
    """Calls `on_press()` on its own thread for each press of `key` on the device `path`."""

    def __init__(
        self,
        path: str,
        key: str | int,
        on_press: Callable[[], None],
        *,
        grab: bool = False,
        reopen_min_s: float = 0.5,
        reopen_max_s: float = 5.0,
    ) -> None:
        self.path = path
        self.code = key_code(key)
        self.on_press = on_press
        self.grab = grab
        self.backoff = Backoff(reopen_min_s, reopen_max_s)
        self.name = f"evdev {path} {key_name(self.code)}"
        self.state = "starting"  # open, waiting (not there / cannot open), stopped
        self.device_name: str | None = None
        self.presses = 0
        self.opens = 0
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
        self._thread = threading.Thread(target=self._main, name="trigger-evdev", daemon=True)

    def start(self) -> EvdevKey:
        self._thread.start()
        return self

    def close(self, timeout: float = 1.0) -> None:
        self._stop.set()
        with contextlib.suppress(OSError):
            os.write(self._wake_w, b"x")
        if self._thread.is_alive():
            self._thread.join(timeout)
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)
        self.state = "stopped"

    def describe(self) -> dict[str, object]:
        return {
            "name": self.name,
            "state": self.state,
            "device": self.device_name,
            "presses": self.presses,
            "opens": self.opens,
        }

    def _main(self) -> None:
        backoff = self.backoff
        backoff.reset()
        warned = False
        while not self._stop.is_set():
            try:
                fd = os.open(self.path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
            except OSError as e:
                if not warned:
                    log.warning("%s: cannot open (%s); retrying", self.path, e.strerror)
                    warned = True
                self.state = "waiting"
                self._stop.wait(backoff.delay)
                backoff.grow()
                continue
            warned = False
            backoff.reset()
            try:
                self._setup(fd)
                self.state = "open"
                self.opens += 1
                self._read(fd)
            except Exception:  # a trigger must never take the service down
                log.exception("%s: reader failed", self.path)
                self._stop.wait(backoff.delay)
            finally:
                os.close(fd)
            if not self._stop.is_set():
                self.state = "waiting"
                log.warning("%s: input device gone; waiting for it to come back", self.path)
                self._stop.wait(backoff.delay)
        self.state = "stopped"

    def _setup(self, fd: int) -> None:
        """Name, key capability and grab; a FIFO standing in for the device answers none."""
        try:
            buf = bytearray(256)
            fcntl.ioctl(fd, EVIOCGNAME(len(buf)), buf)
            self.device_name = bytes(buf).split(b"\0", 1)[0].decode(errors="replace")
        except OSError:
            self.device_name = None
        try:
            bits = bytearray((KEY_MAX + 8) // 8)
            fcntl.ioctl(fd, EVIOCGBIT(EV_KEY, len(bits)), bits)
            if not bits[self.code // 8] >> (self.code % 8) & 1:
                log.warning(
                    "%s (%s) does not report %s: presses will not be seen",
                    self.path,
                    self.device_name,
                    key_name(self.code),
                )
        except OSError:
            pass
        if self.grab:
            try:
                fcntl.ioctl(fd, EVIOCGRAB, 1)
            except OSError as e:
                log.warning("%s: cannot grab (%s)", self.path, e.strerror)
        log.info("%s: listening for %s (%s)", self.path, key_name(self.code), self.device_name)

    def _read(self, fd: int) -> None:
        buf = bytearray()
        while not self._stop.is_set():
            ready, _, _ = select.select([fd, self._wake_r], [], [])
            if self._wake_r in ready:
                return
            try:
                data = os.read(fd, EVENT.size * 64)
            except BlockingIOError:
                continue
            except OSError as e:
                if e.errno in (errno.ENODEV, errno.EIO, errno.EBADF):
                    return  # unplugged
                raise
            if not data:  # end of file: a FIFO's writer went away
                return
            buf += data
            for kind, code, value in parse_events(buf):
                if kind == EV_KEY and code == self.code and value == 1:
                    self.presses += 1
                    log.info("%s: %s pressed", self.path, key_name(code))
                    self.on_press()
