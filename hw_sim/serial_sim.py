"""A virtual serial pair and a simulated servo controller on its far end.

- VirtualSerialPort: a pty pair. The program under test opens `path` (a stable symlink to the
  pty's slave, like udev's /dev/serial/by-id/... link); the simulator reads the master side.
  `unplug()` tears the pty down as a USB unplug does (the program's writes fail with EIO and
  the path vanishes); `replug()` makes a new pty behind the same path.
- ServoControllerSim: decodes the facear frame, the Pololu Maestro compact protocol or the
  SSC-32 ASCII group move, rejects corrupt input (bad CRC, truncated commands, garbage) and
  resynchronises, models servo motion with a speed limit, records what it received and the
  resulting trajectories, and draws them as a PNG.

The decoders here are written independently of device/outputs/wire.py on purpose: they check
the encoders, they do not share their code.
"""

from __future__ import annotations

import errno
import math
import os
import re
import select
import tempfile
import threading
import time
import tty
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# ---------------------------------------------------------------- the virtual serial pair


class VirtualSerialPort:
    """A pty pair behind a stable path. Thread-safe unplug/replug."""

    def __init__(self, folder: str | Path | None = None, name: str = "ttyFACEAR0") -> None:
        self._tmp = None
        if folder is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="facear-pty-")
            folder = self._tmp.name
        self.path = str(Path(folder) / name)
        self._lock = threading.Lock()
        self._reading = threading.Lock()  # held while a reader waits on the master side
        self._wake_r, self._wake_w = os.pipe()
        self._master: int | None = None
        self._slave: int | None = None
        self.plugs = 0
        self.replug()

    @property
    def plugged(self) -> bool:
        return self._master is not None

    @property
    def device(self) -> str | None:
        """The pty slave's own name (/dev/pts/N) while plugged."""
        return os.ttyname(self._slave) if self._slave is not None else None

    def replug(self) -> None:
        with self._lock:
            if self._master is not None:
                return
            master, slave = os.openpty()
            tty.setraw(slave)  # no echo, no CR/LF translation: bytes pass as they are
            tty.setraw(master)
            self._master, self._slave = master, slave
            tmp = self.path + ".new"
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(os.ttyname(slave), tmp)
            os.replace(tmp, self.path)
            self.plugs += 1

    def unplug(self) -> None:
        with self._lock:
            if os.path.lexists(self.path):
                os.unlink(self.path)
            os.write(self._wake_w, b"x")  # a reader in select() lets go of the master now,
            with self._reading:  # so closing it hangs the pty up at once, as an unplug does
                for fd in (self._master, self._slave):
                    if fd is not None:
                        os.close(fd)
                self._master = self._slave = None

    def read(
        self, timeout: float, clock: Callable[[], float] = time.monotonic
    ) -> tuple[bytes, float]:
        """What the program wrote, waiting up to `timeout` (b"" when nothing or unplugged),
        and when it was taken off the pty. The time is taken while the port is held, so bytes
        read before an unplug are never stamped after it, however late this thread runs."""
        with self._reading:
            fd = self._master
            if fd is not None:
                data = self._read(fd, timeout)
                return data, clock()
        time.sleep(timeout)
        return b"", clock()

    def _read(self, fd: int, timeout: float) -> bytes:
        try:
            ready, _, _ = select.select([fd, self._wake_r], [], [], timeout)
            if self._wake_r in ready:
                os.read(self._wake_r, 64)
                return b""
            if not ready:
                return b""
            return os.read(fd, 4096)
        except OSError as e:  # unplugged under us (EBADF) or the other side hung up (EIO)
            if e.errno not in (errno.EBADF, errno.EIO):
                raise
            time.sleep(min(timeout, 0.01))
            return b""
        except ValueError:  # select on a closed fd
            return b""

    def write(self, data: bytes) -> None:
        """Send bytes to the program (a controller's reply)."""
        with self._lock:
            if self._master is not None:
                os.write(self._master, data)

    def close(self) -> None:
        self.unplug()
        os.close(self._wake_r)
        os.close(self._wake_w)
        if self._tmp is not None:
            self._tmp.cleanup()


# ---------------------------------------------------------------- decoders


@dataclass
class Decoded:
    """One accepted command: channel -> target pulse (us), per-channel speed limits (us/s),
    a group-move time (s) and protocol details (facear: seq, flags)."""

    targets: dict[int, float]
    speeds: dict[int, float] = field(default_factory=dict)
    move_time: float | None = None
    info: dict[str, int] = field(default_factory=dict)


@dataclass
class DecoderStats:
    frames: int = 0  # commands accepted
    crc_errors: int = 0
    bad_headers: int = 0
    truncated: int = 0
    bad_commands: int = 0
    skipped_bytes: int = 0  # garbage discarded while resynchronising


class FacearDecoder:
    """Sync FA CE, version 1, seq, flags, count N <= 32, N big-endian uint16 pulses,
    CRC-16/CCITT-FALSE (big-endian) over version .. last pulse."""

    def __init__(self) -> None:
        self.buf = bytearray()
        self.stats = DecoderStats()

    def feed(self, data: bytes) -> list[Decoded]:
        self.buf += data
        out: list[Decoded] = []
        b = self.buf
        while True:
            if not b:
                break
            if b[0] != 0xFA or (len(b) > 1 and b[1] != 0xCE):
                del b[0]
                self.stats.skipped_bytes += 1
                continue
            if len(b) < 6:
                break
            version, seq, flags, count = b[2], b[3], b[4], b[5]
            if version != 1 or count > 32:
                self.stats.bad_headers += 1
                del b[0]
                continue
            size = 6 + 2 * count + 2
            if len(b) < size:
                break
            body = bytes(b[2 : size - 2])
            if _crc_table_ccitt(body) != (b[size - 2] << 8 | b[size - 1]):
                self.stats.crc_errors += 1
                del b[0]  # a frame may start inside this one: rescan from the next byte
                continue
            values = [(body[4 + 2 * i] << 8) | body[5 + 2 * i] for i in range(count)]
            del b[:size]
            self.stats.frames += 1
            targets = {ch: float(v) for ch, v in enumerate(values) if v}  # 0 = not driven
            out.append(Decoded(targets, info={"seq": seq, "flags": flags, "count": count}))
        return out


def _make_crc_table() -> list[int]:
    table = []
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) & 0xFFFF if c & 0x8000 else (c << 1) & 0xFFFF
        table.append(c)
    return table


_CRC_TABLE = _make_crc_table()


def _crc_table_ccitt(data: bytes) -> int:
    crc = 0xFFFF
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[(crc >> 8) ^ byte]
    return crc


class MaestroDecoder:
    """Pololu compact protocol: a command byte (bit 7 set) then 7-bit data bytes. A command
    byte arriving before the previous command's data is complete aborts it (truncated)."""

    DATA_LEN = {0x84: 3, 0x87: 3, 0x89: 3, 0x90: 1, 0x93: 0, 0xA1: 0, 0xA2: 0}

    def __init__(
        self,
        reply: Callable[[bytes], None] | None = None,
        position: Callable[[int], float] | None = None,
    ) -> None:
        self.cmd: int | None = None
        self.data = bytearray()
        self.stats = DecoderStats()
        self.reply = reply
        self.position = position
        self.error_bits = 0

    def _needed(self) -> int | None:
        if self.cmd == 0x9F:
            return None if len(self.data) < 1 else 2 + 2 * self.data[0]
        assert self.cmd is not None  # a command byte has been read
        return self.DATA_LEN[self.cmd]

    def feed(self, data: bytes) -> list[Decoded]:
        out: list[Decoded] = []
        for byte in data:
            if byte & 0x80:
                if self.cmd is not None:
                    self.stats.truncated += 1
                    self.error_bits |= 0x0008  # serial protocol error
                self.cmd, self.data = None, bytearray()
                if byte == 0x9F or byte in self.DATA_LEN:
                    self.cmd = byte
                elif byte != 0xAA:  # 0xAA is the baud-detection byte
                    self.stats.bad_commands += 1
                    self.error_bits |= 0x0008
            elif self.cmd is None:
                self.stats.skipped_bytes += 1
                continue
            else:
                self.data.append(byte)
            if self.cmd is not None:
                need = self._needed()
                if need is not None and len(self.data) >= need:
                    d = self._execute(self.cmd, bytes(self.data))
                    self.cmd, self.data = None, bytearray()
                    if d is not None:
                        out.append(d)
        return out

    def _execute(self, cmd: int, d: bytes) -> Decoded | None:
        if cmd == 0x84:
            self.stats.frames += 1
            return Decoded({d[0]: (d[1] | d[2] << 7) / 4.0}, info={"cmd": cmd})
        if cmd == 0x9F:
            count, first = d[0], d[1]
            targets = {first + i: (d[2 + 2 * i] | d[3 + 2 * i] << 7) / 4.0 for i in range(count)}
            self.stats.frames += 1
            return Decoded(targets, info={"cmd": cmd})
        if cmd == 0x87:  # speed: 0.25 us per 10 ms
            return Decoded({}, speeds={d[0]: (d[1] | d[2] << 7) * 25.0}, info={"cmd": cmd})
        if cmd == 0x90 and self.reply and self.position:
            q = int(round(self.position(d[0]) * 4))
            self.reply(bytes((q & 0xFF, q >> 8 & 0xFF)))
        elif cmd == 0xA1 and self.reply:
            self.reply(bytes((self.error_bits & 0xFF, self.error_bits >> 8)))
            self.error_bits = 0
        elif cmd == 0x93 and self.reply:
            self.reply(b"\x00")
        return None


class Ssc32Decoder:
    """'#<ch>P<us>[S<us/s>]...[T<ms>]' lines ending in CR. A malformed line is rejected whole."""

    GROUP = re.compile(r"#(\d+)P(\d+)(?:S(\d+))?")
    LINE = re.compile(r"(?:#\d+P\d+(?:S\d+)?)+(?:T\d+)?")
    MAX_LINE = 512

    def __init__(self) -> None:
        self.line = bytearray()
        self.stats = DecoderStats()

    def feed(self, data: bytes) -> list[Decoded]:
        out: list[Decoded] = []
        for byte in data:
            if byte == 0x0D:
                d = self._parse(bytes(self.line))
                self.line.clear()
                if d is not None:
                    out.append(d)
            elif byte == 0x0A:
                continue
            elif len(self.line) >= self.MAX_LINE:
                self.stats.skipped_bytes += len(self.line)
                self.line.clear()
            else:
                self.line.append(byte)
        return out

    def _parse(self, raw: bytes) -> Decoded | None:
        text = raw.decode("ascii", "replace").replace(" ", "").upper()
        if not text:
            return None
        if not self.LINE.fullmatch(text):
            self.stats.bad_commands += 1
            self.stats.skipped_bytes += len(raw)
            return None
        targets, speeds = {}, {}
        for ch, p, s in self.GROUP.findall(text):
            pulse = int(p)
            if not 500 <= pulse <= 2500 or int(ch) > 31:
                self.stats.bad_commands += 1
                return None
            targets[int(ch)] = float(pulse)
            if s:
                speeds[int(ch)] = float(s)
        m = re.search(r"T(\d+)$", text)
        self.stats.frames += 1
        return Decoded(targets, speeds, int(m.group(1)) / 1000.0 if m else None)


def make_decoder(protocol: str, **kwargs) -> FacearDecoder | MaestroDecoder | Ssc32Decoder:
    if protocol == "facear":
        return FacearDecoder()
    if protocol == "maestro":
        return MaestroDecoder(**kwargs)
    if protocol == "ssc32":
        return Ssc32Decoder()
    raise ValueError(f"unknown protocol {protocol!r}; expected facear, maestro or ssc32")


# ---------------------------------------------------------------- servo motion


@dataclass
class Event:
    t: float
    target: float
    speed: float  # us/s the servo moves at towards this target


def servo_positions(events: Sequence[Event], times: np.ndarray) -> np.ndarray:
    """Positions at `times` for a servo that starts at the first target and moves towards
    each new target in a straight line at the event's speed. NaN before the first event."""
    out = np.full(len(times), np.nan)
    if not events:
        return out
    pos, k = events[0].target, 0
    t_prev = events[0].t
    target, speed = events[0].target, events[0].speed
    for i, t in enumerate(times):
        if t < events[0].t:
            continue
        while k < len(events) and events[k].t <= t:
            pos = _advance(pos, target, speed, events[k].t - t_prev)
            t_prev = events[k].t
            target, speed = events[k].target, events[k].speed
            k += 1
        pos = _advance(pos, target, speed, t - t_prev)
        t_prev = t
        out[i] = pos
    return out


def _advance(pos: float, target: float, speed: float, dt: float) -> float:
    if dt <= 0:
        return pos
    if not math.isfinite(speed):
        return target
    step = speed * dt
    return target if abs(target - pos) <= step else pos + math.copysign(step, target - pos)


# ---------------------------------------------------------------- the controller


@dataclass
class Received:
    t: float  # time.monotonic() on arrival
    targets: dict[int, float]
    info: dict[str, int]


class ServoControllerSim:
    """The far end of a VirtualSerialPort, decoding one protocol. `servo_speed` is each
    servo's top speed in us/s (a typical hobby servo: about 0.12 s per 60 degrees)."""

    def __init__(
        self,
        port: VirtualSerialPort,
        protocol: str = "facear",
        servo_speed: float = 6000.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.port = port
        self.protocol = protocol
        self.servo_speed = servo_speed
        self.clock = clock
        self.decoder = make_decoder(
            protocol,
            **(
                {"reply": port.write, "position": self.position_now}
                if protocol == "maestro"
                else {}
            ),
        )
        self.received: list[Received] = []
        self.events: dict[int, list[Event]] = {}
        self.channel_speed: dict[int, float] = {}
        self.bytes_in = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def stats(self) -> DecoderStats:
        return self.decoder.stats

    def start(self) -> ServoControllerSim:
        self._thread = threading.Thread(target=self._loop, name="servo-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)

    def __enter__(self) -> ServoControllerSim:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _loop(self) -> None:
        while not self._stop.is_set():
            data, t = self.port.read(0.02, self.clock)
            if data:
                self.feed(data, t)

    def feed(self, data: bytes, t: float) -> list[Decoded]:
        """Decode bytes as if they arrived at time `t` (the reader thread calls this; tests
        may call it directly without a port)."""
        with self._lock:
            self.bytes_in += len(data)
            decoded = self.decoder.feed(data)
            for d in decoded:
                self._apply(d, t)
            return decoded

    def _apply(self, d: Decoded, t: float) -> None:
        self.channel_speed.update(d.speeds)
        for ch, target in d.targets.items():
            speed = self.servo_speed
            limit = self.channel_speed.get(ch, 0.0)
            if limit > 0:
                speed = min(speed, limit)
            evs = self.events.setdefault(ch, [])
            if d.move_time and evs:
                here = servo_positions(evs, np.array([t]))[0]
                speed = min(speed, max(abs(target - here) / d.move_time, 1e-6))
            evs.append(Event(t, target, speed))
        if d.targets:
            self.received.append(Received(t, dict(d.targets), dict(d.info)))

    def position_now(self, channel: int) -> float:
        evs = self.events.get(channel)
        if not evs:
            return 0.0
        return float(servo_positions(evs, np.array([self.clock()]))[0])

    def trajectory(
        self, channel: int, rate: float = 100.0, until: float | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(times, commanded target, simulated position) sampled at `rate` Hz from the
        channel's first command to its last (or `until`)."""
        with self._lock:
            evs = list(self.events.get(channel, []))
        if not evs:
            return np.array([]), np.array([]), np.array([])
        end = until if until is not None else evs[-1].t + 0.5
        times = np.arange(evs[0].t, end, 1.0 / rate)
        idx = np.searchsorted([e.t for e in evs], times, side="right") - 1
        targets = np.array([e.target for e in evs])[idx]
        return times, targets, servo_positions(evs, times)

    def last_targets(self) -> dict[int, float]:
        with self._lock:
            return {ch: evs[-1].target for ch, evs in self.events.items() if evs}

    def summary(self) -> dict[str, object]:
        s = self.stats
        return {
            "protocol": self.protocol,
            "bytes": self.bytes_in,
            "frames": s.frames,
            "crc_errors": s.crc_errors,
            "bad_headers": s.bad_headers,
            "truncated": s.truncated,
            "bad_commands": s.bad_commands,
            "skipped_bytes": s.skipped_bytes,
            "plugs": self.port.plugs,
            "channels": sorted(self.events),
        }

    def plot(
        self,
        path: str | Path,
        channels: Sequence[int] | None = None,
        labels: dict[int, str] | None = None,
        overlays: dict[int, tuple[np.ndarray, np.ndarray]] | None = None,
        title: str = "simulated servo controller",
    ) -> Path:
        """A PNG with one panel per channel: commanded target, simulated position and an
        optional overlay (e.g. the ground truth mapped to pulses), against time."""
        chans = list(channels) if channels is not None else sorted(self.events)
        t0 = min((self.events[c][0].t for c in chans if self.events.get(c)), default=0.0)
        panels = []
        for ch in chans:
            t, target, pos = self.trajectory(ch)
            series = [
                ("target", t - t0, target, (200, 170, 120), 1),
                ("position", t - t0, pos, (160, 60, 0), 2),
            ]
            if overlays and ch in overlays:
                ot, ov = overlays[ch]
                series.append(("truth", ot - t0, ov, (30, 30, 220), 1))
            name = (labels or {}).get(ch, "")
            panels.append((f"channel {ch} {name}".strip(), series))
        return plot_panels(path, panels, title)


# ---------------------------------------------------------------- plotting (OpenCV, no matplotlib)


def plot_panels(
    path: str | Path,
    panels: list[tuple[str, list]],
    title: str,
    width: int = 1100,
    panel_height: int = 210,
) -> Path:
    """Draw stacked time-series panels to a PNG. Each panel: (label, [(name, t, values,
    BGR colour, thickness), ...])."""
    import cv2

    left, right, top, gap = 80, 20, 40, 30
    height = top + len(panels) * (panel_height + gap) + 10
    img = np.full((height, width, 3), 255, np.uint8)
    cv2.putText(img, title, (left, 26), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 0), 1, cv2.LINE_AA)
    all_t = [s[1] for _, series in panels for s in series if len(s[1])]
    t_lo = min((float(np.nanmin(t)) for t in all_t), default=0.0)
    t_hi = max((float(np.nanmax(t)) for t in all_t), default=1.0)
    t_hi = t_hi if t_hi > t_lo else t_lo + 1.0
    for k, (label, series) in enumerate(panels):
        y0 = top + k * (panel_height + gap)
        x1, y1 = width - right, y0 + panel_height
        vals = [v[np.isfinite(v)] for _, _, v, _, _ in series if len(v)]
        vals = [v for v in vals if len(v)]
        v_lo = min((float(v.min()) for v in vals), default=0.0)
        v_hi = max((float(v.max()) for v in vals), default=1.0)
        pad = max((v_hi - v_lo) * 0.08, 1.0)
        v_lo, v_hi = v_lo - pad, v_hi + pad
        cv2.rectangle(img, (left, y0), (x1, y1), (0, 0, 0), 1)

        def px(t, v, y0=y0, x1=x1, v_lo=v_lo, v_hi=v_hi):  # this panel's axes
            x = left + (t - t_lo) / (t_hi - t_lo) * (x1 - left)
            y = y0 + panel_height - (v - v_lo) / (v_hi - v_lo) * panel_height
            return x, y

        for frac in (0.0, 0.5, 1.0):  # y ticks
            v = v_lo + frac * (v_hi - v_lo)
            _, y = px(np.array([t_lo]), np.array([v]))
            cv2.line(img, (left, int(y[0])), (x1, int(y[0])), (225, 225, 225), 1)
            cv2.putText(
                img,
                f"{v:.0f}",
                (8, int(y[0]) + 4),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.4,
                (60, 60, 60),
                1,
                cv2.LINE_AA,
            )
        step = _nice_step(t_hi - t_lo)
        t = math.ceil(t_lo / step) * step
        while t <= t_hi:  # x ticks
            x, _ = px(np.array([t]), np.array([v_lo]))
            cv2.line(img, (int(x[0]), y0), (int(x[0]), y1), (235, 235, 235), 1)
            cv2.putText(
                img,
                f"{t:g}s",
                (int(x[0]) - 10, y1 + 14),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.4,
                (60, 60, 60),
                1,
                cv2.LINE_AA,
            )
            t += step
        legend_x = left + 8
        for name, ts, vs, colour, thick in series:
            ok = np.isfinite(vs)
            if ok.sum() >= 2:
                x, y = px(ts[ok], vs[ok])
                pts = np.stack([x, y], axis=1).round().astype(np.int32)
                cv2.polylines(img, [pts], False, colour, thick, cv2.LINE_AA)
            cv2.putText(
                img,
                name,
                (legend_x, y0 + 16),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.45,
                colour,
                1,
                cv2.LINE_AA,
            )
            legend_x += 12 + 9 * len(name)
        cv2.putText(
            img,
            label + " (us)",
            (x1 - 230, y0 + 16),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            (0, 0, 0),
            1,
            cv2.LINE_AA,
        )
    path = Path(path)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"{path}: cannot write the PNG")
    return path


def _nice_step(span: float) -> float:
    raw = span / 8
    mag = 10 ** math.floor(math.log10(raw)) if raw > 0 else 1.0
    for m in (1, 2, 5, 10):
        if m * mag >= raw:
            return m * mag
    return 10 * mag


def main(argv: list[str] | None = None) -> int:
    """Run a simulated controller for a person: `python -m hw_sim.serial_sim --plot s.png`,
    then `facear run --serial <the printed path> ...` in another terminal; Ctrl-C to stop."""
    import argparse
    import json

    p = argparse.ArgumentParser(prog="python -m hw_sim.serial_sim", description=main.__doc__)
    p.add_argument("--protocol", choices=("facear", "maestro", "ssc32"), default="facear")
    p.add_argument("--seconds", type=float, help="stop after this long (default: Ctrl-C)")
    p.add_argument("--plot", metavar="FILE.png", help="draw the trajectories when stopping")
    args = p.parse_args(argv)
    port = VirtualSerialPort()
    sim = ServoControllerSim(port, args.protocol).start()
    print(f"simulated {args.protocol} servo controller on {port.path}", flush=True)
    try:
        if args.seconds:
            time.sleep(args.seconds)
        else:
            threading.Event().wait()
    except KeyboardInterrupt:
        pass
    finally:
        sim.stop()
        print(json.dumps(sim.summary()))
        if args.plot and sim.events:
            print(f"plot: {sim.plot(args.plot)}")
        port.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
