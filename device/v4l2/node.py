"""One open /dev/video* node: the V4L2 ioctls as Python methods, and its mmap buffers.

`VideoNode` knows nothing of frames or the pipeline; the capture camera (camera.py) and the
video output writer are built on it. Errors from the kernel come back as `OSError`; `open`
turns the ones a user meets into `V4L2Error` messages that name the node.
"""

import contextlib
import ctypes
import errno
import fcntl
import gc
import glob
import mmap
import os
import re
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

from device.core.errors import InputError
from device.v4l2 import abi
from device.v4l2.abi import cstr, fourcc_str


class V4L2Error(InputError):
    """A V4L2 node that cannot be used as asked (absent, busy, not a camera, no such format)."""


# errors that mean the device itself is gone or broken: the camera raises CameraLost on them
LOST_ERRNOS = frozenset(
    {errno.ENODEV, errno.ENXIO, errno.EIO, errno.ESHUTDOWN, errno.EPIPE, errno.EBADF, errno.ENOENT}
)

CAP_NAMES = {
    abi.V4L2_CAP_VIDEO_CAPTURE: "video capture",
    abi.V4L2_CAP_VIDEO_OUTPUT: "video output",
    abi.V4L2_CAP_VIDEO_CAPTURE_MPLANE: "multi-planar video capture",
    abi.V4L2_CAP_VIDEO_OUTPUT_MPLANE: "multi-planar video output",
    abi.V4L2_CAP_VIDEO_M2M: "memory-to-memory",
    abi.V4L2_CAP_VIDEO_M2M_MPLANE: "multi-planar memory-to-memory",
    abi.V4L2_CAP_META_CAPTURE: "metadata capture",
    0x00000010: "VBI capture",
    0x00000020: "VBI output",
    0x00040000: "radio",
    0x00100000: "SDR capture",
    0x10000000: "touch",
}


@dataclass(frozen=True)
class Capability:
    driver: str
    card: str
    bus_info: str
    version: str
    capabilities: int
    device_caps: int

    @property
    def caps(self) -> int:
        """What this node does (device_caps where the driver sets it, else the whole device)."""
        if self.capabilities & abi.V4L2_CAP_DEVICE_CAPS:
            return self.device_caps
        return self.capabilities

    @property
    def is_capture(self) -> bool:
        return bool(self.caps & abi.V4L2_CAP_VIDEO_CAPTURE)

    @property
    def is_output(self) -> bool:
        return bool(self.caps & abi.V4L2_CAP_VIDEO_OUTPUT)

    @property
    def streaming(self) -> bool:
        return bool(self.caps & abi.V4L2_CAP_STREAMING)

    def kinds(self) -> list[str]:
        return [name for bit, name in CAP_NAMES.items() if self.caps & bit] or ["no video I/O"]


@dataclass(frozen=True)
class FormatDesc:
    fourcc: str
    code: int
    description: str
    flags: int

    @property
    def compressed(self) -> bool:
        return bool(self.flags & abi.V4L2_FMT_FLAG_COMPRESSED)

    @property
    def emulated(self) -> bool:
        return bool(self.flags & abi.V4L2_FMT_FLAG_EMULATED)


@dataclass(frozen=True)
class SizeRange:
    """A frame size the driver offers: discrete (min == max) or a stepwise/continuous range."""

    min_width: int
    max_width: int
    step_width: int
    min_height: int
    max_height: int
    step_height: int

    @property
    def discrete(self) -> bool:
        return self.min_width == self.max_width and self.min_height == self.max_height

    def __str__(self) -> str:
        if self.discrete:
            return f"{self.min_width}x{self.min_height}"
        return (
            f"{self.min_width}x{self.min_height} to {self.max_width}x{self.max_height} "
            f"in steps of {self.step_width}x{self.step_height}"
        )

    def nearest(self, width: int, height: int) -> tuple[int, int]:
        """The offered size nearest to width x height."""
        return (
            _snap(width, self.min_width, self.max_width, self.step_width),
            _snap(height, self.min_height, self.max_height, self.step_height),
        )


def _snap(value: int, lo: int, hi: int, step: int) -> int:
    value = min(max(value, lo), hi)
    step = max(step, 1)
    return lo + round((value - lo) / step) * step if value < hi else hi


@dataclass(frozen=True)
class IntervalRange:
    """Frame intervals (seconds per frame) the driver offers at one size: discrete
    (minimum == maximum) or a range. Rates are 1 / interval."""

    minimum: Fraction
    maximum: Fraction
    step: Fraction

    @property
    def discrete(self) -> bool:
        return self.minimum == self.maximum

    @property
    def max_fps(self) -> float:
        return float(1 / self.minimum) if self.minimum else 0.0

    @property
    def min_fps(self) -> float:
        return float(1 / self.maximum) if self.maximum else 0.0

    def __str__(self) -> str:
        if self.discrete:
            return _fps_text(self.max_fps)
        return f"{_fps_text(self.min_fps)} to {_fps_text(self.max_fps)}"


def _fps_text(fps: float) -> str:
    return f"{fps:.3f}".rstrip("0").rstrip(".")


@dataclass(frozen=True)
class PixFormat:
    """The format the driver has set (G_FMT / S_FMT's answer)."""

    width: int
    height: int
    fourcc: str
    code: int
    bytesperline: int
    sizeimage: int
    field: int

    def __str__(self) -> str:
        return f"{self.fourcc.strip()} {self.width}x{self.height}"


@dataclass(frozen=True)
class ControlInfo:
    id: int
    name: str
    type: int
    minimum: int
    maximum: int
    step: int
    default: int
    flags: int
    menu: dict[int, str] = field(default_factory=dict)

    @property
    def key(self) -> str:
        """The name as a config key: 'White Balance, Automatic' -> 'white_balance_automatic'."""
        return control_key(self.name)

    @property
    def read_only(self) -> bool:
        return bool(self.flags & abi.V4L2_CTRL_FLAG_READ_ONLY)

    @property
    def inactive(self) -> bool:
        return bool(self.flags & abi.V4L2_CTRL_FLAG_INACTIVE)

    @property
    def type_name(self) -> str:
        return {
            abi.V4L2_CTRL_TYPE_INTEGER: "int",
            abi.V4L2_CTRL_TYPE_BOOLEAN: "bool",
            abi.V4L2_CTRL_TYPE_MENU: "menu",
            abi.V4L2_CTRL_TYPE_BUTTON: "button",
            abi.V4L2_CTRL_TYPE_INTEGER64: "int64",
            abi.V4L2_CTRL_TYPE_STRING: "string",
            abi.V4L2_CTRL_TYPE_BITMASK: "bitmask",
            abi.V4L2_CTRL_TYPE_INTEGER_MENU: "intmenu",
        }.get(self.type, f"type {self.type}")

    @property
    def settable(self) -> bool:
        """Can S_CTRL (a 32-bit value) set it?"""
        return not self.read_only and self.type in (
            abi.V4L2_CTRL_TYPE_INTEGER,
            abi.V4L2_CTRL_TYPE_BOOLEAN,
            abi.V4L2_CTRL_TYPE_MENU,
            abi.V4L2_CTRL_TYPE_BUTTON,
            abi.V4L2_CTRL_TYPE_INTEGER_MENU,
            abi.V4L2_CTRL_TYPE_BITMASK,
        )

    def describe(self) -> str:
        if self.type == abi.V4L2_CTRL_TYPE_BUTTON:
            return "button"
        if self.type == abi.V4L2_CTRL_TYPE_BOOLEAN:
            text = f"bool, default {self.default}"
        elif self.menu:
            items = ", ".join(f"{k}={v}" for k, v in self.menu.items())
            text = f"menu {items}; default {self.default}"
        else:
            text = f"{self.type_name} {self.minimum}..{self.maximum}"
            text += f" step {self.step}" if self.step > 1 else ""
            text += f", default {self.default}"
        flags = [
            n
            for f, n in (
                (abi.V4L2_CTRL_FLAG_READ_ONLY, "read-only"),
                (abi.V4L2_CTRL_FLAG_INACTIVE, "inactive"),
            )
            if self.flags & f
        ]
        return text + (f" ({', '.join(flags)})" if flags else "")


def control_key(name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", name.lower()).strip("_")


class VideoNode:
    """An open V4L2 device node (opened non-blocking: DQBUF answers at once, poll waits)."""

    def __init__(self, path: str) -> None:
        self.path = str(path)
        self.fd = -1
        try:
            self.fd = os.open(self.path, os.O_RDWR | os.O_NONBLOCK | os.O_CLOEXEC)
        except OSError as e:
            raise open_error(self.path, e) from None
        try:
            self.cap = self.querycap()
        except OSError as e:
            self.close()
            if e.errno in (errno.ENOTTY, errno.EINVAL):
                raise V4L2Error(f"{self.path}: not a V4L2 device") from None
            raise open_error(self.path, e) from None

    # --- plumbing ---------------------------------------------------------------------------
    def ioctl(self, request: int, arg) -> None:
        """ioctl(fd, request, &arg), retried on EINTR; other errors raise OSError."""
        if self.fd < 0:
            raise OSError(errno.EBADF, "node is closed")
        while True:
            try:
                fcntl.ioctl(self.fd, request, arg, True)
                return
            except InterruptedError:
                continue

    def close(self) -> None:
        if self.fd >= 0:
            fd, self.fd = self.fd, -1
            os.close(fd)

    @property
    def closed(self) -> bool:
        return self.fd < 0

    def __enter__(self) -> "VideoNode":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- identity and formats ---------------------------------------------------------------
    def querycap(self) -> Capability:
        c = abi.v4l2_capability()
        self.ioctl(abi.VIDIOC_QUERYCAP, c)
        v = c.version
        return Capability(
            cstr(c.driver),
            cstr(c.card),
            cstr(c.bus_info),
            f"{v >> 16}.{(v >> 8) & 0xFF}.{v & 0xFF}",
            c.capabilities,
            c.device_caps,
        )

    def formats(self, buf_type: int = abi.V4L2_BUF_TYPE_VIDEO_CAPTURE) -> list[FormatDesc]:
        out = []
        for index in range(1000):
            d = abi.v4l2_fmtdesc(index=index, type=buf_type)
            if not self._enum(abi.VIDIOC_ENUM_FMT, d):
                break
            out.append(
                FormatDesc(fourcc_str(d.pixelformat), d.pixelformat, cstr(d.description), d.flags)
            )
        return out

    def frame_sizes(self, code: int) -> list[SizeRange]:
        out = []
        for index in range(1000):
            s = abi.v4l2_frmsizeenum(index=index, pixel_format=code)
            if not self._enum(abi.VIDIOC_ENUM_FRAMESIZES, s):
                break
            if s.type == abi.V4L2_FRMSIZE_TYPE_DISCRETE:
                w, h = s.discrete.width, s.discrete.height
                out.append(SizeRange(w, w, 1, h, h, 1))
            else:
                sw = s.stepwise
                step_w = sw.step_width if s.type == abi.V4L2_FRMSIZE_TYPE_STEPWISE else 1
                step_h = sw.step_height if s.type == abi.V4L2_FRMSIZE_TYPE_STEPWISE else 1
                out.append(
                    SizeRange(
                        sw.min_width,
                        sw.max_width,
                        step_w or 1,
                        sw.min_height,
                        sw.max_height,
                        step_h or 1,
                    )
                )
                break  # a range is the only entry
        return out

    def frame_intervals(self, code: int, width: int, height: int) -> list[IntervalRange]:
        out = []
        for index in range(1000):
            i = abi.v4l2_frmivalenum(index=index, pixel_format=code, width=width, height=height)
            if not self._enum(abi.VIDIOC_ENUM_FRAMEINTERVALS, i):
                break
            if i.type == abi.V4L2_FRMIVAL_TYPE_DISCRETE:
                f = _fraction(i.discrete)
                if f is not None:
                    out.append(IntervalRange(f, f, Fraction(0)))
            else:
                lo, hi = _fraction(i.stepwise.min), _fraction(i.stepwise.max)
                step = _fraction(i.stepwise.step) or Fraction(0)
                if lo is not None and hi is not None:
                    out.append(IntervalRange(lo, hi, step))
                break
        return out

    def _enum(self, request: int, arg) -> bool:
        """One step of an ENUM_* loop: False at the end of the list (EINVAL)."""
        try:
            self.ioctl(request, arg)
            return True
        except OSError as e:
            if e.errno in (errno.EINVAL, errno.ENOTTY):
                return False
            raise

    def get_format(self, buf_type: int = abi.V4L2_BUF_TYPE_VIDEO_CAPTURE) -> PixFormat:
        f = abi.v4l2_format(type=buf_type)
        self.ioctl(abi.VIDIOC_G_FMT, f)
        return _pix(f)

    def set_format(
        self,
        width: int,
        height: int,
        code: int,
        buf_type: int = abi.V4L2_BUF_TYPE_VIDEO_CAPTURE,
        *,
        try_only: bool = False,
        bytesperline: int = 0,
    ) -> PixFormat:
        """S_FMT (or TRY_FMT): the driver answers with what it will really do."""
        f = abi.v4l2_format(type=buf_type)
        self.ioctl(abi.VIDIOC_G_FMT, f)  # start from the current one: colorspace, field
        p = f.fmt.pix
        p.width, p.height, p.pixelformat = width, height, code
        p.field = abi.V4L2_FIELD_NONE
        p.bytesperline, p.sizeimage = bytesperline, 0
        self.ioctl(abi.VIDIOC_TRY_FMT if try_only else abi.VIDIOC_S_FMT, f)
        return _pix(f)

    def get_interval(self, buf_type: int = abi.V4L2_BUF_TYPE_VIDEO_CAPTURE) -> Fraction | None:
        """The frame interval in force, or None where the driver cannot tell."""
        p = abi.v4l2_streamparm(type=buf_type)
        try:
            self.ioctl(abi.VIDIOC_G_PARM, p)
        except OSError as e:
            if e.errno in (errno.EINVAL, errno.ENOTTY):
                return None
            raise
        parm = p.parm.capture if buf_type == abi.V4L2_BUF_TYPE_VIDEO_CAPTURE else p.parm.output
        return _fraction(parm.timeperframe)

    def set_interval(
        self, interval: Fraction, buf_type: int = abi.V4L2_BUF_TYPE_VIDEO_CAPTURE
    ) -> Fraction | None:
        """S_PARM with a frame interval; returns the one the driver chose (None: it cannot)."""
        p = abi.v4l2_streamparm(type=buf_type)
        try:
            self.ioctl(abi.VIDIOC_G_PARM, p)
        except OSError as e:
            if e.errno in (errno.EINVAL, errno.ENOTTY):
                return None
            raise
        parm = p.parm.capture if buf_type == abi.V4L2_BUF_TYPE_VIDEO_CAPTURE else p.parm.output
        if not parm.capability & abi.V4L2_CAP_TIMEPERFRAME:
            return _fraction(parm.timeperframe)
        parm.timeperframe.numerator = interval.numerator
        parm.timeperframe.denominator = interval.denominator
        self.ioctl(abi.VIDIOC_S_PARM, p)
        return _fraction(parm.timeperframe)

    def get_input(self) -> int:
        i = ctypes.c_int(0)
        self.ioctl(abi.VIDIOC_G_INPUT, i)
        return i.value

    def set_input(self, index: int) -> None:
        self.ioctl(abi.VIDIOC_S_INPUT, ctypes.c_int(index))

    # --- controls ---------------------------------------------------------------------------
    def controls(self) -> list[ControlInfo]:
        """Every control of the node, in the driver's order (class headings left out)."""
        out = []
        q = abi.v4l2_queryctrl(id=abi.V4L2_CTRL_FLAG_NEXT_CTRL)
        while self._enum(abi.VIDIOC_QUERYCTRL, q):
            if (
                q.type != abi.V4L2_CTRL_TYPE_CTRL_CLASS
                and not q.flags & abi.V4L2_CTRL_FLAG_DISABLED
            ):
                menu = {}
                if q.type in (abi.V4L2_CTRL_TYPE_MENU, abi.V4L2_CTRL_TYPE_INTEGER_MENU):
                    menu = self._menu(q)
                out.append(
                    ControlInfo(
                        q.id,
                        cstr(q.name),
                        q.type,
                        q.minimum,
                        q.maximum,
                        q.step,
                        q.default_value,
                        q.flags,
                        menu,
                    )
                )
            q = abi.v4l2_queryctrl(id=q.id | abi.V4L2_CTRL_FLAG_NEXT_CTRL)
        return out

    def _menu(self, q) -> dict[int, str]:
        items = {}
        for index in range(q.minimum, q.maximum + 1):
            m = abi.v4l2_querymenu(id=q.id, index=index)
            try:
                self.ioctl(abi.VIDIOC_QUERYMENU, m)
            except OSError:
                continue  # holes in a menu are allowed
            items[index] = cstr(m.name) if q.type == abi.V4L2_CTRL_TYPE_MENU else str(m.value)
        return items

    def get_control(self, cid: int) -> int:
        c = abi.v4l2_control(id=cid)
        self.ioctl(abi.VIDIOC_G_CTRL, c)
        return c.value

    def set_control(self, cid: int, value: int) -> None:
        self.ioctl(abi.VIDIOC_S_CTRL, abi.v4l2_control(id=cid, value=value))

    # --- buffers and streaming --------------------------------------------------------------
    def request_buffers(self, count: int, buf_type: int = abi.V4L2_BUF_TYPE_VIDEO_CAPTURE) -> int:
        r = abi.v4l2_requestbuffers(count=count, type=buf_type, memory=abi.V4L2_MEMORY_MMAP)
        self.ioctl(abi.VIDIOC_REQBUFS, r)
        return r.count

    def query_buffer(self, index: int, buf_type: int = abi.V4L2_BUF_TYPE_VIDEO_CAPTURE):
        b = abi.v4l2_buffer(index=index, type=buf_type, memory=abi.V4L2_MEMORY_MMAP)
        self.ioctl(abi.VIDIOC_QUERYBUF, b)
        return b

    def queue(
        self, index: int, buf_type: int = abi.V4L2_BUF_TYPE_VIDEO_CAPTURE, bytesused: int = 0
    ) -> None:
        b = abi.v4l2_buffer(
            index=index, type=buf_type, memory=abi.V4L2_MEMORY_MMAP, bytesused=bytesused
        )
        self.ioctl(abi.VIDIOC_QBUF, b)

    def dequeue(self, buf_type: int = abi.V4L2_BUF_TYPE_VIDEO_CAPTURE):
        """The next filled buffer (a v4l2_buffer), or None when none is ready yet."""
        b = abi.v4l2_buffer(type=buf_type, memory=abi.V4L2_MEMORY_MMAP)
        try:
            self.ioctl(abi.VIDIOC_DQBUF, b)
        except BlockingIOError:
            return None
        return b

    def stream(self, on: bool, buf_type: int = abi.V4L2_BUF_TYPE_VIDEO_CAPTURE) -> None:
        request = abi.VIDIOC_STREAMON if on else abi.VIDIOC_STREAMOFF
        self.ioctl(request, ctypes.c_int(buf_type))

    def map_buffers(
        self, count: int, buf_type: int = abi.V4L2_BUF_TYPE_VIDEO_CAPTURE, writable: bool = False
    ) -> "MappedBuffers":
        return MappedBuffers(self, count, buf_type, writable)


class MappedBuffers:
    """REQBUFS + QUERYBUF + mmap of each buffer; `close()` unmaps them and frees them in the
    driver (REQBUFS 0). Indexable: buffers[i] is buffer i's mmap."""

    def __init__(self, node: VideoNode, count: int, buf_type: int, writable: bool) -> None:
        self.node = node
        self.buf_type = buf_type
        self.maps: list[mmap.mmap] = []
        self.lengths: list[int] = []
        granted = node.request_buffers(count, buf_type)
        try:
            if granted < 1:
                raise OSError(errno.ENOMEM, "the driver granted no buffers")
            prot = mmap.PROT_READ | (mmap.PROT_WRITE if writable else 0)
            for index in range(granted):
                b = node.query_buffer(index, buf_type)
                self.maps.append(
                    mmap.mmap(node.fd, b.length, mmap.MAP_SHARED, prot, offset=b.m.offset)
                )
                self.lengths.append(b.length)
        except BaseException:
            self.close()
            raise

    def __len__(self) -> int:
        return len(self.maps)

    def __getitem__(self, index: int) -> mmap.mmap:
        return self.maps[index]

    def close(self) -> None:
        """Unmap every buffer, then free them in the driver (ignored if the node is gone)."""
        maps, self.maps = self.maps, []
        for m in maps:
            try:
                m.close()
            except BufferError:  # a view still pins it: collect, then try once more
                gc.collect()
                m.close()
        if not self.node.closed:
            with contextlib.suppress(OSError):
                self.node.request_buffers(0, self.buf_type)


def _fraction(f) -> Fraction | None:
    return Fraction(f.numerator, f.denominator) if f.numerator and f.denominator else None


def _pix(f) -> PixFormat:
    p = f.fmt.pix
    return PixFormat(
        p.width,
        p.height,
        fourcc_str(p.pixelformat),
        p.pixelformat,
        p.bytesperline,
        p.sizeimage,
        p.field,
    )


def node_names() -> list[str]:
    """/dev/video* in numeric order."""

    def number(path: str) -> int:
        m = re.search(r"(\d+)$", path)
        return int(m.group(1)) if m else 1 << 30

    return sorted(glob.glob("/dev/video*"), key=number)


def sysfs_name(path: str) -> str | None:
    """The driver's name for a node from sysfs, without opening it."""
    try:
        return Path("/sys/class/video4linux", Path(path).name, "name").read_text().strip()
    except OSError:
        return None


def present_nodes() -> str:
    nodes = [f"{p} ({sysfs_name(p) or '?'})" for p in node_names()]
    return ", ".join(nodes) if nodes else "none (no /dev/video* node exists)"


def open_error(path: str, e: OSError) -> V4L2Error:
    """A user's message for an error that opening or first using a node gave."""
    if e.errno == errno.ENOENT:
        return V4L2Error(f"{path}: no such device; V4L2 nodes here: {present_nodes()}")
    if e.errno in (errno.EACCES, errno.EPERM):
        return V4L2Error(f"{path}: permission denied (is this user in the 'video' group?)")
    if e.errno == errno.EBUSY:
        return V4L2Error(f"{path}: busy: another program is using it (see `fuser -v {path}`)")
    if e.errno in (errno.ENODEV, errno.ENXIO):
        return V4L2Error(
            f"{path}: the device is gone (unplugged or its driver unbound); "
            f"V4L2 nodes here: {present_nodes()}"
        )
    return V4L2Error(f"{path}: {e.strerror or e}")
