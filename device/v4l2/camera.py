"""A V4L2 capture node as a Camera: configure on open, stream on the first frames() call.

Low latency by design: a few mmap buffers (default 4), poll() with a timeout, and every
wake-up drains the queue and hands over only the newest frame (older ones go straight back
to the driver), so a slow consumer never works on a stale image. Frames dropped anywhere
(by the driver or by the drain) are counted from gaps in the driver's sequence numbers.

A camera that goes away mid-stream (ENODEV, EIO, poll error or hang-up, or no frame within
`timeout_s`) raises CameraLost after releasing everything it held, so the caller can simply
open the node again (with a backoff) without leaking descriptors or mappings.
"""

import contextlib
import logging
import math
import os
import select
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from fractions import Fraction

from device.core.frame import CameraLost, Frame
from device.v4l2 import abi
from device.v4l2.formats import (
    PIXEL_FORMATS,
    READABLE,
    FrameDecodeError,
    PixelFormat,
    decode,
    lookup,
)
from device.v4l2.node import (
    LOST_ERRNOS,
    ControlInfo,
    FormatDesc,
    IntervalRange,
    MappedBuffers,
    SizeRange,
    V4L2Error,
    VideoNode,
    control_key,
    open_error,
    present_nodes,
)

log = logging.getLogger("facear.v4l2")

# friendly control names -> the V4L2 control ids they may mean, first offered wins
CONTROL_ALIASES: dict[str, tuple[int, ...]] = {
    "exposure": (abi.V4L2_CID_EXPOSURE_ABSOLUTE, abi.V4L2_CID_EXPOSURE),
    "auto_exposure": (abi.V4L2_CID_EXPOSURE_AUTO,),
    "gain": (abi.V4L2_CID_GAIN,),
    "autogain": (abi.V4L2_CID_AUTOGAIN,),
    "brightness": (abi.V4L2_CID_BRIGHTNESS,),
    "contrast": (abi.V4L2_CID_CONTRAST,),
    "saturation": (abi.V4L2_CID_SATURATION,),
    "focus": (abi.V4L2_CID_FOCUS_ABSOLUTE,),
    "autofocus": (abi.V4L2_CID_FOCUS_AUTO,),
    "power_line_frequency": (abi.V4L2_CID_POWER_LINE_FREQUENCY,),
}


@dataclass(frozen=True)
class CaptureSettings:
    """What to ask of the camera; what it grants is in V4L2Camera.format / .fps."""

    width: int = 640
    height: int = 480
    fps: float = 30.0
    pixel_format: str = "auto"  # a fourcc ('YUYV', 'MJPG', 'GREY') or "auto"
    buffers: int = 4  # mmap buffers: fewer = less latency, more = fewer drops
    timeout_s: float = 5.0  # no frame for this long = CameraLost
    input: int | None = None  # VIDIOC_S_INPUT index (None: leave as is)
    controls: dict[str, int] = field(default_factory=dict)  # {"exposure": 200, "gain": 4}
    # Frame.color too, where the format has colour: for the mesh backend and BlazeFace, trained
    # on colour (settings.wants_color). It costs a conversion per frame and OpenCV in the
    # capture path: 640x480, one x86 thread, YUYV 0.10 -> 0.22 ms, MJPEG 0.50 -> 1.71 ms
    color: bool = False

    def __post_init__(self) -> None:
        if self.width < 1 or self.height < 1:
            raise ValueError(f"frame size {self.width}x{self.height} must be positive")
        if not (self.fps > 0 and math.isfinite(self.fps)):
            raise ValueError(f"fps {self.fps} must be a positive number")
        if not 1 <= self.buffers <= 32:
            raise ValueError(f"buffers {self.buffers} must be within 1..32")
        if self.pixel_format != "auto" and lookup(self.pixel_format) is None:
            raise ValueError(f"pixel format {self.pixel_format!r} is not one of auto, {READABLE}")


@dataclass
class CaptureStats:
    delivered: int = 0  # frames handed to the consumer
    dropped: int = 0  # frames never delivered: gaps in the driver's sequence numbers
    drained: int = 0  # of those, frames we skipped to hand over a newer one
    errors: int = 0  # buffers the driver flagged as bad or that would not decode


@dataclass(frozen=True)
class Mode:
    """A format, size and frame interval the camera offers."""

    format: PixelFormat
    width: int
    height: int
    interval: Fraction | None

    @property
    def fps(self) -> float | None:
        return float(1 / self.interval) if self.interval else None

    def __str__(self) -> str:
        rate = f" @ {self.fps:.3g} fps" if self.fps else ""
        return f"{self.format.fourcc.strip()} {self.width}x{self.height}{rate}"


Offers = list[tuple[FormatDesc, list[tuple[SizeRange, list[IntervalRange]]]]]


def choose_mode(offers: Offers, want: CaptureSettings, where: str = "camera") -> Mode:
    """Pick the format, size and rate to ask for, from what the camera offers: the size
    nearest the requested one first, then a rate that reaches the requested one, then our
    format preference (GREY, YUYV, ... MJPEG, RGB). A format we cannot read is never chosen;
    a requested pixel_format is the only one considered."""
    readable = {f.code: f for f in PIXEL_FORMATS}
    offered = ", ".join(f"{d.fourcc.strip()} ({d.description})" for d, _ in offers) or "nothing"
    if want.pixel_format != "auto":
        fmt = lookup(want.pixel_format)
        assert fmt is not None  # CaptureSettings checked it
        offers = [o for o in offers if o[0].code == fmt.code]
        if not offers:
            raise V4L2Error(
                f"{where}: does not offer pixel format {fmt.fourcc.strip()}; it offers {offered}"
            )
    offers = [o for o in offers if o[0].code in readable]
    if not offers:
        raise V4L2Error(
            f"{where}: offers no pixel format FaceAR can read (it offers "
            f"{offered}; readable: {READABLE})"
        )
    rank = {f.code: i for i, f in enumerate(PIXEL_FORMATS)}
    want_area = want.width * want.height
    want_interval = Fraction(1) / Fraction(want.fps).limit_denominator(1000)
    best: tuple[tuple, Mode] | None = None
    for desc, sizes in offers:
        fmt = readable[desc.code]
        if not sizes:  # driver does not enumerate sizes: ask for the wanted one
            sizes = [(SizeRange(want.width, want.width, 1, want.height, want.height, 1), [])]
        for size, intervals in sizes:
            w, h = size.nearest(want.width, want.height)
            size_cost = round(abs(math.log((w * h) / want_area)), 2) + round(
                abs(math.log((w / h) / (want.width / want.height))), 2
            )
            interval, shortfall = _nearest_interval(intervals, want_interval)
            key = (size_cost, shortfall, rank[desc.code], -(w * h))
            if best is None or key < best[0]:
                best = (key, Mode(fmt, w, h, interval))
    assert best is not None
    return best[1]


def _nearest_interval(
    intervals: list[IntervalRange], want: Fraction
) -> tuple[Fraction | None, float]:
    """The offered interval nearest `want`, and how far its rate falls short (0 = reaches it)."""
    if not intervals:
        return None, 0.0
    best: tuple[float, Fraction] | None = None
    for r in intervals:
        if r.discrete:
            candidate = r.minimum
        else:
            candidate = min(max(want, r.minimum), r.maximum)
            if r.step:
                candidate = r.minimum + round((candidate - r.minimum) / r.step) * r.step
        fps, want_fps = float(1 / candidate), float(1 / want)
        cost = max(0.0, want_fps - fps) * 10 + abs(fps - want_fps)  # short is worse than fast
        if best is None or cost < best[0]:
            best = (cost, candidate)
    assert best is not None
    chosen = best[1]
    return chosen, round(max(0.0, float(1 / want) - float(1 / chosen)), 1)


class V4L2Camera:
    """A V4L2 capture node. Opening configures it (format, size, rate, controls) and maps
    its buffers; frames() starts streaming and yields Frames; close() releases everything."""

    def __init__(self, path: str, settings: CaptureSettings | None = None) -> None:
        self.path = self.name = str(path)
        self.settings = settings or CaptureSettings()
        self.frame_count: int | None = None  # a live camera has no end
        self.counters = CaptureStats()
        self.lost = False
        self._node: VideoNode | None = None
        self._buffers: MappedBuffers | None = None
        self._streaming = False
        self._last_seq: int | None = None
        # close() may come from another thread while frames() waits in poll(): it sets
        # _closing and writes to the wake pipe; the reader releases what it was using
        self._lock = threading.Lock()
        self._idle = threading.Condition(self._lock)
        self._reader: int | None = None
        self._closing = False
        self._wake_r, self._wake_w = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
        try:
            self._node = VideoNode(self.path)
            self._configure()
        except BaseException:
            self.close()  # whatever was opened or mapped so far
            raise

    # --- set-up -----------------------------------------------------------------------------
    def _configure(self) -> None:
        node = self._require_node()
        cap = node.cap
        self.capability = cap
        if not cap.is_capture:
            hint = ""
            if cap.caps & abi.V4L2_CAP_VIDEO_CAPTURE_MPLANE:
                hint = " (multi-planar capture is not supported yet)"
            raise V4L2Error(
                f"{self.path}: is not a video capture device{hint}: {cap.card} "
                f"({cap.driver}) is {', '.join(cap.kinds())}; V4L2 nodes here: "
                f"{present_nodes()}"
            )
        if not cap.streaming:
            raise V4L2Error(f"{self.path}: {cap.card} does not support streaming (mmap) I/O")
        s = self.settings
        try:
            if s.input is not None:
                node.set_input(s.input)
            self.offers = self.list_offers()
            mode = choose_mode(self.offers, s, self.path)
            self.format = node.set_format(mode.width, mode.height, mode.format.code)
            chosen = lookup(self.format.fourcc)
            if chosen is None or self.format.code != mode.format.code:
                raise V4L2Error(
                    f"{self.path}: asked for {mode}, the driver set {self.format} instead"
                )
            self.pixel_format: PixelFormat = chosen
            self.interval = node.get_interval()
            if mode.interval is not None or self.interval is not None:
                target = mode.interval or Fraction(1) / Fraction(s.fps).limit_denominator(1000)
                self.interval = node.set_interval(target) or self.interval
            for name, value in s.controls.items():
                self.set_control(name, value)
            self._buffers = node.map_buffers(s.buffers)
        except OSError as e:
            raise open_error(self.path, e) from None
        log.info(
            "%s: %s (%s): %s%s, %d buffers",
            self.path,
            cap.card,
            cap.driver,
            self.format,
            f" @ {self.fps:.3g} fps" if self.fps else "",
            len(self._buffers),
        )

    def list_offers(self) -> Offers:
        """Every format with its sizes and, per size, its frame intervals."""
        node = self._require_node()
        offers: Offers = []
        for desc in node.formats():
            sizes = []
            for size in node.frame_sizes(desc.code):
                w, h = size.min_width, size.min_height
                if not size.discrete:
                    w, h = size.nearest(self.settings.width, self.settings.height)
                sizes.append((size, node.frame_intervals(desc.code, w, h)))
            offers.append((desc, sizes))
        return offers

    @property
    def fps(self) -> float | None:
        """The frame rate the driver set (None where it cannot say)."""
        return float(1 / self.interval) if self.interval else None

    # --- controls ---------------------------------------------------------------------------
    def controls(self) -> list[ControlInfo]:
        return self._require_node().controls()

    def find_control(self, name: str | int) -> ControlInfo:
        """A control by friendly name ('exposure', 'gain', 'focus'), by its V4L2 name as a key
        ('white_balance_automatic'), or by id (int or '0x00980900')."""
        controls = self.controls()
        by_id = {c.id: c for c in controls}
        if isinstance(name, int) or str(name).lower().startswith("0x"):
            cid = name if isinstance(name, int) else int(str(name), 16)
            if cid in by_id:
                return by_id[cid]
        else:
            key = control_key(str(name))
            for cid in CONTROL_ALIASES.get(key, ()):
                if cid in by_id:
                    return by_id[cid]
            for c in controls:
                if c.key == key:
                    return c
        names = ", ".join(c.key for c in controls) or "none"
        raise V4L2Error(f"{self.path}: has no control {name!r}; it has: {names}")

    def get_control(self, name: str | int) -> int:
        c = self.find_control(name)
        return self._require_node().get_control(c.id)

    def set_control(self, name: str | int, value: int) -> int:
        """Set a control and return the value read back (the driver may round it)."""
        c = self.find_control(name)
        if not c.settable:
            raise V4L2Error(f"{self.path}: control {c.key} ({c.type_name}) cannot be set")
        if c.type not in (abi.V4L2_CTRL_TYPE_BUTTON, abi.V4L2_CTRL_TYPE_BITMASK) and not (
            c.minimum <= value <= c.maximum
        ):
            raise V4L2Error(
                f"{self.path}: control {c.key} = {value} is out of range {c.minimum}..{c.maximum}"
            )
        if c.menu and value not in c.menu:
            raise V4L2Error(
                f"{self.path}: control {c.key} = {value} is not one of "
                f"{', '.join(f'{k} ({v})' for k, v in c.menu.items())}"
            )
        node = self._require_node()
        try:
            node.set_control(c.id, int(value))
        except OSError as e:
            if e.errno in LOST_ERRNOS and self._streaming:
                self._lose(f"setting {c.key}", e)
            raise V4L2Error(
                f"{self.path}: control {c.key} = {value} refused: {e.strerror}"
                + (" (inactive: an automatic mode may own it)" if c.inactive else "")
            ) from None
        if c.type == abi.V4L2_CTRL_TYPE_BUTTON or c.flags & abi.V4L2_CTRL_FLAG_WRITE_ONLY:
            return int(value)
        return node.get_control(c.id)

    # --- streaming --------------------------------------------------------------------------
    def start(self) -> None:
        """Queue every buffer and start streaming (frames() does this itself)."""
        if self._streaming:
            return
        node, buffers = self._require_node(), self._buffers
        assert buffers is not None
        try:
            for index in range(len(buffers)):
                node.queue(index)
            node.stream(True)
        except OSError as e:
            if e.errno in LOST_ERRNOS:
                self._lose("starting the stream", e)
            raise open_error(self.path, e) from None
        self._streaming = True
        self._poll = select.poll()
        self._poll.register(node.fd, select.POLLIN | select.POLLPRI)
        self._poll.register(self._wake_r, select.POLLIN)

    def frames(self) -> Iterator[Frame]:
        """The newest frame each time the consumer asks, until close() or CameraLost."""
        self.start()
        while not self._closing:
            frame = self.read()
            if frame is not None:
                yield frame

    def read(self) -> Frame | None:
        """Wait for the next frame and return the newest one. None: a bad buffer was skipped,
        or close() was called meanwhile (`closed` tells)."""
        with self._lock:
            if self._closing:
                return None
            self._reader = threading.get_ident()
        try:
            self.start()
            return self._read()
        finally:
            with self._lock:
                self._reader = None
                if self._closing:  # close() from another thread waits for us to let go
                    self._release()
                self._idle.notify_all()

    def _read(self) -> Frame | None:
        node, buffers = self._require_node(), self._buffers
        assert buffers is not None
        buf = self._newest_buffer(node)
        if buf is None:
            return None
        if self._stale(buf):
            # the queue had run dry while the consumer was busy, so even the newest filled
            # buffer is old: give it back and take the next one, which is fresh
            self._requeue(node, buf.index)
            self.counters.drained += 1
            buf = self._newest_buffer(node)
            if buf is None:
                return None
        try:
            if buf.flags & abi.V4L2_BUF_FLAG_ERROR:
                self.counters.errors += 1
                return None
            f = self.format
            try:
                gray, color = decode(
                    self.pixel_format,
                    buffers[buf.index],
                    buf.bytesused,
                    f.width,
                    f.height,
                    f.bytesperline,
                    self.settings.color,
                )
            except FrameDecodeError as e:
                self.counters.errors += 1
                log.debug("%s: frame %d skipped: %s", self.path, buf.sequence, e)
                return None
        finally:
            self._requeue(node, buf.index)
        # a driver without monotonic timestamps gets ours, taken at dequeue
        timestamp = _seconds(buf) if self._monotonic(buf) else time.monotonic()
        seq = buf.sequence
        if self._last_seq is not None and seq > self._last_seq + 1:
            self.counters.dropped += seq - self._last_seq - 1
        self._last_seq = seq
        self.counters.delivered += 1
        return Frame(gray, timestamp, seq, color)

    def _stale(self, buf) -> bool:
        """Older than 1.5 frame intervals (judged only on a monotonic driver clock)."""
        if not self.interval or not self._monotonic(buf):
            return False
        age = time.monotonic() - _seconds(buf)
        return 1.5 * float(self.interval) + 0.01 < age < 10.0

    @staticmethod
    def _monotonic(buf) -> bool:
        flags = buf.flags & abi.V4L2_BUF_FLAG_TIMESTAMP_MASK
        return flags == abi.V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC

    def _newest_buffer(self, node: VideoNode):
        """Wait up to timeout_s for a filled buffer; drain the queue, requeue all but the
        newest, return that one (None: close() woke us)."""
        deadline = time.monotonic() + self.settings.timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self._lose(f"no frame within {self.settings.timeout_s:g} s", None)
            try:
                events = dict(self._poll.poll(max(1, int(remaining * 1000))))
            except InterruptedError:
                continue
            if self._closing or self._wake_r in events:
                return None
            if not events:
                continue
            revents = events.get(node.fd, 0)
            newest = None
            while True:
                try:
                    b = node.dequeue()
                except OSError as e:
                    if newest is not None:
                        self._requeue(node, newest.index)
                    self._lose("dequeuing a frame", e)
                if b is None:
                    break
                if newest is not None:
                    self._requeue(node, newest.index)
                    self.counters.drained += 1
                newest = b
            if newest is not None:
                return newest
            if revents & (select.POLLERR | select.POLLHUP | select.POLLNVAL):
                self._lose(f"poll reported {_poll_text(revents)}", None)

    def _requeue(self, node: VideoNode, index: int) -> None:
        try:
            node.queue(index)
        except OSError as e:
            self._lose("requeuing a buffer", e)

    def _lose(self, what: str, e: OSError | None):
        """Release everything, then raise CameraLost naming what failed."""
        reason = f"{e.strerror} (errno {e.errno})" if e is not None else ""
        if e is not None and e.errno not in LOST_ERRNOS:
            reason += ", treated as a lost camera"
        self.lost = True
        self.close()
        raise CameraLost(
            f"{self.path}: camera lost while {what}" + (f": {reason}" if reason else "")
        )

    def stats(self) -> dict[str, int]:
        """delivered, dropped (sequence gaps), drained (skipped as stale), errors."""
        return dict(self.counters.__dict__)

    # --- tear-down --------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._node is None

    def close(self) -> None:
        """Stop streaming, unmap and free the buffers, close the node. Safe to call twice,
        after the device has gone (its errors are ignored), and from another thread while
        frames() waits: the reader is woken and releases everything itself (close() waits up
        to 2 s for that), so no buffer is unmapped under it."""
        with self._lock:
            self._closing = True
            reader = self._reader
            if reader is not None and reader != threading.get_ident():
                with contextlib.suppress(OSError):  # full: a wake-up is already pending
                    os.write(self._wake_w, b"x")
                self._idle.wait_for(lambda: self._reader is None, timeout=2.0)
                return
            self._release()

    def _release(self) -> None:
        wake, self._wake_r, self._wake_w = (self._wake_r, self._wake_w), -1, -1
        for fd in wake:
            if fd >= 0:
                os.close(fd)
        node, self._node = self._node, None
        if node is None:
            return
        if self._streaming:
            self._streaming = False
            with contextlib.suppress(OSError):  # the device may be gone
                node.stream(False)
        if self._buffers is not None:
            buffers, self._buffers = self._buffers, None
            buffers.close()
        node.close()
        c = self.counters
        if c.delivered:
            log.info(
                "%s: closed after %d frames (%d dropped, %d skipped as stale, %d bad)",
                self.path,
                c.delivered,
                c.dropped,
                c.drained,
                c.errors,
            )

    def _require_node(self) -> VideoNode:
        if self._node is None:
            if self.lost:
                raise CameraLost(f"{self.path}: camera is closed")
            raise V4L2Error(f"{self.path}: camera is closed")
        return self._node

    def __enter__(self) -> "V4L2Camera":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # never raise from a finaliser
            self.close()

    def describe(self) -> str:
        rate = f" @ {self.fps:.3g} fps" if self.fps else ""
        return (
            f"{self.path}: {self.capability.card} ({self.capability.driver}), {self.format}{rate}"
        )


def _seconds(buf) -> float:
    return buf.timestamp.tv_sec + buf.timestamp.tv_usec * 1e-6


def _poll_text(revents: int) -> str:
    names = [
        n
        for bit, n in (
            (select.POLLERR, "an error"),
            (select.POLLHUP, "a hang-up"),
            (select.POLLNVAL, "an invalid descriptor"),
        )
        if revents & bit
    ]
    return " and ".join(names) or f"events {revents:#x}"


def open_v4l2_camera(path: str, settings: CaptureSettings | None = None, **overrides) -> V4L2Camera:
    """Open a V4L2 capture node as a Camera, e.g. open_v4l2_camera('/dev/video0', fps=15)."""
    if overrides:
        base = settings or CaptureSettings()
        settings = CaptureSettings(**{**base.__dict__, **overrides})
    return V4L2Camera(path, settings)
