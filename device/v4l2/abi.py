"""The V4L2 ABI of <linux/videodev2.h>, as ctypes structures, and the ioctl request numbers
computed from their sizes on the running architecture.

Nothing here is pasted from one machine: an ioctl number encodes the size of its argument,
and `struct v4l2_buffer` (a `struct timeval` inside) and `struct v4l2_format` (a union with
pointers inside) differ between 64-bit and 32-bit ABIs. The structures use `c_long`,
`c_ulong` and pointers exactly where the header has `long`, `unsigned long` and pointers, so
`ctypes.sizeof` gives the running ABI's layout and `_IOC` turns it into that ABI's request
number. On a 32-bit userland whose glibc uses a 64-bit time_t, `c_long` keeps the 32-bit
timeval: its request number is the kernel's "time32" variant (VIDIOC_DQBUF_TIME32), which every
kernel with 32-bit compat time serves, and the size and the number stay consistent by
construction.

`layout(long_t, ulong_t, ptr_t)` builds the same structures for another ABI; the
module-level names are the native ones. tests/test_v4l2_abi.py compiles
hw_sim/v4l2_abi_probe.c against the system's videodev2.h natively, and with the aarch64 and
armhf cross compilers (armhf twice: time32, and _TIME_BITS=64 where glibc's timeval, and so
the header's v4l2_buffer, grows to 80 bytes), and checks every size, offset and request
number here.

On that time64 armhf userland this module still sends the 68-byte v4l2_buffer and its
number, _IOWR('V', 17, 68) = 0xc0445611: that is the kernel's VIDIOC_DQBUF_TIME32. A 32-bit
ARM kernel translates it to its native VIDIOC_DQBUF (video_translate_cmd() in
v4l2-ioctl.c), an arm64 kernel serves it to 32-bit tasks as VIDIOC_DQBUF32_TIME32
(v4l2-compat-ioctl32.c); both need CONFIG_COMPAT_32BIT_TIME, which defaults to y (and is
set in Debian's kernels). Its 32-bit seconds are enough: V4L2 stamps are CLOCK_MONOTONIC (time
since boot), not wall-clock time, so they do not run out in 2038.
"""

import ctypes
import platform
from types import SimpleNamespace

# --- _IOC, per architecture (include/uapi/asm-generic/ioctl.h and the arch overrides) ------

_MACHINE = platform.machine().lower()
if _MACHINE.startswith(("ppc", "powerpc", "mips", "sparc", "alpha")):
    _IOC_SIZEBITS, _IOC_NONE, _IOC_WRITE, _IOC_READ = 13, 1, 4, 2
else:  # x86, x86_64, arm, aarch64, riscv, loongarch, s390: the generic layout
    _IOC_SIZEBITS, _IOC_NONE, _IOC_WRITE, _IOC_READ = 14, 0, 1, 2
_IOC_NRSHIFT = 0
_IOC_TYPESHIFT = 8
_IOC_SIZESHIFT = 16
_IOC_DIRSHIFT = _IOC_SIZESHIFT + _IOC_SIZEBITS


def _IOC(direction: int, kind: str, nr: int, size: int) -> int:  # noqa: N802 - the C name
    if not 0 <= size < (1 << _IOC_SIZEBITS):
        raise ValueError(f"ioctl argument of {size} bytes does not fit the size field")
    return (
        (direction << _IOC_DIRSHIFT)
        | (ord(kind) << _IOC_TYPESHIFT)
        | (nr << _IOC_NRSHIFT)
        | (size << _IOC_SIZESHIFT)
    )


def _IOR(kind: str, nr: int, size: int) -> int:  # noqa: N802
    return _IOC(_IOC_READ, kind, nr, size)


def _IOW(kind: str, nr: int, size: int) -> int:  # noqa: N802
    return _IOC(_IOC_WRITE, kind, nr, size)


def _IOWR(kind: str, nr: int, size: int) -> int:  # noqa: N802
    return _IOC(_IOC_READ | _IOC_WRITE, kind, nr, size)


# --- the structures ---------------------------------------------------------------------------

u8, u32, s32, s64 = ctypes.c_uint8, ctypes.c_uint32, ctypes.c_int32, ctypes.c_int64

# the structures the package uses, by C name, in the order the probe prints them
STRUCT_NAMES = (
    "timeval",
    "v4l2_capability",
    "v4l2_fmtdesc",
    "v4l2_frmsize_discrete",
    "v4l2_frmsize_stepwise",
    "v4l2_frmsizeenum",
    "v4l2_fract",
    "v4l2_frmival_stepwise",
    "v4l2_frmivalenum",
    "v4l2_pix_format",
    "v4l2_rect",
    "v4l2_clip",
    "v4l2_window",
    "v4l2_format",
    "v4l2_captureparm",
    "v4l2_outputparm",
    "v4l2_streamparm",
    "v4l2_requestbuffers",
    "v4l2_timecode",
    "v4l2_plane",
    "v4l2_buffer",
    "v4l2_queryctrl",
    "v4l2_querymenu",
    "v4l2_control",
)


def layout(
    long_t=ctypes.c_long, ulong_t=ctypes.c_ulong, ptr_t=ctypes.c_void_p, time_t=None
) -> SimpleNamespace:
    """The structures for an ABI whose `long`, `unsigned long` and pointers are the given
    ctypes types (native by default). Returns a namespace of Structure classes by C name.
    `time_t` (default `long_t`) is the timeval's field type: c_int64 gives the layout of a
    32-bit userland built with _TIME_BITS=64, which the tests compare, not one this sends."""
    time_t = long_t if time_t is None else time_t

    class timeval(ctypes.Structure):  # glibc: time_t and suseconds_t are long (or 64-bit)
        _fields_ = [("tv_sec", time_t), ("tv_usec", time_t)]

    class v4l2_capability(ctypes.Structure):
        _fields_ = [
            ("driver", u8 * 16),
            ("card", u8 * 32),
            ("bus_info", u8 * 32),
            ("version", u32),
            ("capabilities", u32),
            ("device_caps", u32),
            ("reserved", u32 * 3),
        ]

    class v4l2_fmtdesc(ctypes.Structure):
        _fields_ = [
            ("index", u32),
            ("type", u32),
            ("flags", u32),
            ("description", u8 * 32),
            ("pixelformat", u32),
            ("mbus_code", u32),
            ("reserved", u32 * 3),
        ]

    class v4l2_frmsize_discrete(ctypes.Structure):
        _fields_ = [("width", u32), ("height", u32)]

    class v4l2_frmsize_stepwise(ctypes.Structure):
        _fields_ = [
            ("min_width", u32),
            ("max_width", u32),
            ("step_width", u32),
            ("min_height", u32),
            ("max_height", u32),
            ("step_height", u32),
        ]

    class _frmsize_union(ctypes.Union):
        _fields_ = [("discrete", v4l2_frmsize_discrete), ("stepwise", v4l2_frmsize_stepwise)]

    class v4l2_frmsizeenum(ctypes.Structure):
        _anonymous_ = ("u",)
        _fields_ = [
            ("index", u32),
            ("pixel_format", u32),
            ("type", u32),
            ("u", _frmsize_union),
            ("reserved", u32 * 2),
        ]

    class v4l2_fract(ctypes.Structure):
        _fields_ = [("numerator", u32), ("denominator", u32)]

    class v4l2_frmival_stepwise(ctypes.Structure):
        _fields_ = [("min", v4l2_fract), ("max", v4l2_fract), ("step", v4l2_fract)]

    class _frmival_union(ctypes.Union):
        _fields_ = [("discrete", v4l2_fract), ("stepwise", v4l2_frmival_stepwise)]

    class v4l2_frmivalenum(ctypes.Structure):
        _anonymous_ = ("u",)
        _fields_ = [
            ("index", u32),
            ("pixel_format", u32),
            ("width", u32),
            ("height", u32),
            ("type", u32),
            ("u", _frmival_union),
            ("reserved", u32 * 2),
        ]

    class v4l2_pix_format(ctypes.Structure):
        _fields_ = [
            ("width", u32),
            ("height", u32),
            ("pixelformat", u32),
            ("field", u32),
            ("bytesperline", u32),
            ("sizeimage", u32),
            ("colorspace", u32),
            ("priv", u32),
            ("flags", u32),
            ("ycbcr_enc", u32),
            ("quantization", u32),
            ("xfer_func", u32),
        ]

    class v4l2_rect(ctypes.Structure):
        _fields_ = [("left", s32), ("top", s32), ("width", u32), ("height", u32)]

    class v4l2_clip(ctypes.Structure):
        _fields_ = [("c", v4l2_rect), ("next", ptr_t)]

    class v4l2_window(ctypes.Structure):
        _fields_ = [
            ("w", v4l2_rect),
            ("field", u32),
            ("chromakey", u32),
            ("clips", ptr_t),
            ("clipcount", u32),
            ("bitmap", ptr_t),
            ("global_alpha", u8),
        ]

    class _fmt_union(ctypes.Union):
        # `win` holds pointers: it gives the union (and v4l2_format) pointer alignment
        _fields_ = [("pix", v4l2_pix_format), ("win", v4l2_window), ("raw_data", u8 * 200)]

    class v4l2_format(ctypes.Structure):
        _fields_ = [("type", u32), ("fmt", _fmt_union)]

    class v4l2_captureparm(ctypes.Structure):
        _fields_ = [
            ("capability", u32),
            ("capturemode", u32),
            ("timeperframe", v4l2_fract),
            ("extendedmode", u32),
            ("readbuffers", u32),
            ("reserved", u32 * 4),
        ]

    class v4l2_outputparm(ctypes.Structure):
        _fields_ = [
            ("capability", u32),
            ("outputmode", u32),
            ("timeperframe", v4l2_fract),
            ("extendedmode", u32),
            ("writebuffers", u32),
            ("reserved", u32 * 4),
        ]

    class _parm_union(ctypes.Union):
        _fields_ = [
            ("capture", v4l2_captureparm),
            ("output", v4l2_outputparm),
            ("raw_data", u8 * 200),
        ]

    class v4l2_streamparm(ctypes.Structure):
        _fields_ = [("type", u32), ("parm", _parm_union)]

    class v4l2_requestbuffers(ctypes.Structure):
        _fields_ = [
            ("count", u32),
            ("type", u32),
            ("memory", u32),
            ("capabilities", u32),
            ("flags", u8),
            ("reserved", u8 * 3),
        ]

    class v4l2_timecode(ctypes.Structure):
        _fields_ = [
            ("type", u32),
            ("flags", u32),
            ("frames", u8),
            ("seconds", u8),
            ("minutes", u8),
            ("hours", u8),
            ("userbits", u8 * 4),
        ]

    class _plane_m(ctypes.Union):
        _fields_ = [("mem_offset", u32), ("userptr", ulong_t), ("fd", s32)]

    class v4l2_plane(ctypes.Structure):
        _fields_ = [
            ("bytesused", u32),
            ("length", u32),
            ("m", _plane_m),
            ("data_offset", u32),
            ("reserved", u32 * 11),
        ]

    class _buffer_m(ctypes.Union):
        _fields_ = [("offset", u32), ("userptr", ulong_t), ("planes", ptr_t), ("fd", s32)]

    class _buffer_req(ctypes.Union):
        _fields_ = [("request_fd", s32), ("reserved", u32)]

    class v4l2_buffer(ctypes.Structure):
        _anonymous_ = ("r",)
        _fields_ = [
            ("index", u32),
            ("type", u32),
            ("bytesused", u32),
            ("flags", u32),
            ("field", u32),
            ("timestamp", timeval),
            ("timecode", v4l2_timecode),
            ("sequence", u32),
            ("memory", u32),
            ("m", _buffer_m),
            ("length", u32),
            ("reserved2", u32),
            ("r", _buffer_req),
        ]

    class v4l2_queryctrl(ctypes.Structure):
        _fields_ = [
            ("id", u32),
            ("type", u32),
            ("name", u8 * 32),
            ("minimum", s32),
            ("maximum", s32),
            ("step", s32),
            ("default_value", s32),
            ("flags", u32),
            ("reserved", u32 * 2),
        ]

    class _menu_union(ctypes.Union):
        _pack_ = 1
        _fields_ = [("name", u8 * 32), ("value", s64)]

    class v4l2_querymenu(ctypes.Structure):  # __attribute__((packed)) in the header
        _pack_ = 1
        _anonymous_ = ("u",)
        _fields_ = [("id", u32), ("index", u32), ("u", _menu_union), ("reserved", u32)]

    class v4l2_control(ctypes.Structure):
        _fields_ = [("id", u32), ("value", s32)]

    found = locals()
    return SimpleNamespace(**{name: found[name] for name in STRUCT_NAMES})


def ioctl_numbers(ns: SimpleNamespace) -> dict[str, int]:
    """The VIDIOC_* request numbers for the structures of `ns` (a `layout()`)."""
    size = ctypes.sizeof
    i = ctypes.sizeof(ctypes.c_int)
    return {
        "VIDIOC_QUERYCAP": _IOR("V", 0, size(ns.v4l2_capability)),
        "VIDIOC_ENUM_FMT": _IOWR("V", 2, size(ns.v4l2_fmtdesc)),
        "VIDIOC_G_FMT": _IOWR("V", 4, size(ns.v4l2_format)),
        "VIDIOC_S_FMT": _IOWR("V", 5, size(ns.v4l2_format)),
        "VIDIOC_REQBUFS": _IOWR("V", 8, size(ns.v4l2_requestbuffers)),
        "VIDIOC_QUERYBUF": _IOWR("V", 9, size(ns.v4l2_buffer)),
        "VIDIOC_QBUF": _IOWR("V", 15, size(ns.v4l2_buffer)),
        "VIDIOC_DQBUF": _IOWR("V", 17, size(ns.v4l2_buffer)),
        "VIDIOC_STREAMON": _IOW("V", 18, i),
        "VIDIOC_STREAMOFF": _IOW("V", 19, i),
        "VIDIOC_G_PARM": _IOWR("V", 21, size(ns.v4l2_streamparm)),
        "VIDIOC_S_PARM": _IOWR("V", 22, size(ns.v4l2_streamparm)),
        "VIDIOC_G_CTRL": _IOWR("V", 27, size(ns.v4l2_control)),
        "VIDIOC_S_CTRL": _IOWR("V", 28, size(ns.v4l2_control)),
        "VIDIOC_QUERYCTRL": _IOWR("V", 36, size(ns.v4l2_queryctrl)),
        "VIDIOC_QUERYMENU": _IOWR("V", 37, size(ns.v4l2_querymenu)),
        "VIDIOC_G_INPUT": _IOR("V", 38, i),
        "VIDIOC_S_INPUT": _IOWR("V", 39, i),
        "VIDIOC_TRY_FMT": _IOWR("V", 64, size(ns.v4l2_format)),
        "VIDIOC_ENUM_FRAMESIZES": _IOWR("V", 74, size(ns.v4l2_frmsizeenum)),
        "VIDIOC_ENUM_FRAMEINTERVALS": _IOWR("V", 75, size(ns.v4l2_frmivalenum)),
    }


_native = layout()
timeval = _native.timeval
v4l2_capability = _native.v4l2_capability
v4l2_fmtdesc = _native.v4l2_fmtdesc
v4l2_frmsizeenum = _native.v4l2_frmsizeenum
v4l2_frmivalenum = _native.v4l2_frmivalenum
v4l2_fract = _native.v4l2_fract
v4l2_pix_format = _native.v4l2_pix_format
v4l2_format = _native.v4l2_format
v4l2_streamparm = _native.v4l2_streamparm
v4l2_requestbuffers = _native.v4l2_requestbuffers
v4l2_buffer = _native.v4l2_buffer
v4l2_queryctrl = _native.v4l2_queryctrl
v4l2_querymenu = _native.v4l2_querymenu
v4l2_control = _native.v4l2_control

IOCTLS = ioctl_numbers(_native)
VIDIOC_QUERYCAP = IOCTLS["VIDIOC_QUERYCAP"]
VIDIOC_ENUM_FMT = IOCTLS["VIDIOC_ENUM_FMT"]
VIDIOC_G_FMT = IOCTLS["VIDIOC_G_FMT"]
VIDIOC_S_FMT = IOCTLS["VIDIOC_S_FMT"]
VIDIOC_TRY_FMT = IOCTLS["VIDIOC_TRY_FMT"]
VIDIOC_REQBUFS = IOCTLS["VIDIOC_REQBUFS"]
VIDIOC_QUERYBUF = IOCTLS["VIDIOC_QUERYBUF"]
VIDIOC_QBUF = IOCTLS["VIDIOC_QBUF"]
VIDIOC_DQBUF = IOCTLS["VIDIOC_DQBUF"]
VIDIOC_STREAMON = IOCTLS["VIDIOC_STREAMON"]
VIDIOC_STREAMOFF = IOCTLS["VIDIOC_STREAMOFF"]
VIDIOC_G_PARM = IOCTLS["VIDIOC_G_PARM"]
VIDIOC_S_PARM = IOCTLS["VIDIOC_S_PARM"]
VIDIOC_G_CTRL = IOCTLS["VIDIOC_G_CTRL"]
VIDIOC_S_CTRL = IOCTLS["VIDIOC_S_CTRL"]
VIDIOC_QUERYCTRL = IOCTLS["VIDIOC_QUERYCTRL"]
VIDIOC_QUERYMENU = IOCTLS["VIDIOC_QUERYMENU"]
VIDIOC_G_INPUT = IOCTLS["VIDIOC_G_INPUT"]
VIDIOC_S_INPUT = IOCTLS["VIDIOC_S_INPUT"]
VIDIOC_ENUM_FRAMESIZES = IOCTLS["VIDIOC_ENUM_FRAMESIZES"]
VIDIOC_ENUM_FRAMEINTERVALS = IOCTLS["VIDIOC_ENUM_FRAMEINTERVALS"]

# --- constants (values from videodev2.h / v4l2-controls.h; the probe checks them too) -------

# enum v4l2_buf_type
V4L2_BUF_TYPE_VIDEO_CAPTURE = 1
V4L2_BUF_TYPE_VIDEO_OUTPUT = 2
# enum v4l2_memory
V4L2_MEMORY_MMAP = 1
# enum v4l2_field
V4L2_FIELD_ANY = 0
V4L2_FIELD_NONE = 1

V4L2_CAP_VIDEO_CAPTURE = 0x00000001
V4L2_CAP_VIDEO_OUTPUT = 0x00000002
V4L2_CAP_VIDEO_CAPTURE_MPLANE = 0x00001000
V4L2_CAP_VIDEO_OUTPUT_MPLANE = 0x00002000
V4L2_CAP_VIDEO_M2M_MPLANE = 0x00004000
V4L2_CAP_VIDEO_M2M = 0x00008000
V4L2_CAP_META_CAPTURE = 0x00800000
V4L2_CAP_READWRITE = 0x01000000
V4L2_CAP_STREAMING = 0x04000000
V4L2_CAP_DEVICE_CAPS = 0x80000000
V4L2_CAP_TIMEPERFRAME = 0x1000

V4L2_FMT_FLAG_COMPRESSED = 0x0001
V4L2_FMT_FLAG_EMULATED = 0x0002

V4L2_FRMSIZE_TYPE_DISCRETE = 1
V4L2_FRMSIZE_TYPE_CONTINUOUS = 2
V4L2_FRMSIZE_TYPE_STEPWISE = 3
V4L2_FRMIVAL_TYPE_DISCRETE = 1
V4L2_FRMIVAL_TYPE_CONTINUOUS = 2
V4L2_FRMIVAL_TYPE_STEPWISE = 3

V4L2_BUF_FLAG_MAPPED = 0x00000001
V4L2_BUF_FLAG_QUEUED = 0x00000002
V4L2_BUF_FLAG_DONE = 0x00000004
V4L2_BUF_FLAG_ERROR = 0x00000040
V4L2_BUF_FLAG_TIMESTAMP_MASK = 0x0000E000
V4L2_BUF_FLAG_TIMESTAMP_UNKNOWN = 0x00000000
V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC = 0x00002000
V4L2_BUF_FLAG_TIMESTAMP_COPY = 0x00004000

# enum v4l2_ctrl_type
V4L2_CTRL_TYPE_INTEGER = 1
V4L2_CTRL_TYPE_BOOLEAN = 2
V4L2_CTRL_TYPE_MENU = 3
V4L2_CTRL_TYPE_BUTTON = 4
V4L2_CTRL_TYPE_INTEGER64 = 5
V4L2_CTRL_TYPE_CTRL_CLASS = 6
V4L2_CTRL_TYPE_STRING = 7
V4L2_CTRL_TYPE_BITMASK = 8
V4L2_CTRL_TYPE_INTEGER_MENU = 9

V4L2_CTRL_FLAG_DISABLED = 0x0001
V4L2_CTRL_FLAG_GRABBED = 0x0002
V4L2_CTRL_FLAG_READ_ONLY = 0x0004
V4L2_CTRL_FLAG_INACTIVE = 0x0010
V4L2_CTRL_FLAG_WRITE_ONLY = 0x0040
V4L2_CTRL_FLAG_NEXT_CTRL = 0x80000000

V4L2_CID_BASE = 0x00980900
V4L2_CID_BRIGHTNESS = V4L2_CID_BASE + 0
V4L2_CID_CONTRAST = V4L2_CID_BASE + 1
V4L2_CID_SATURATION = V4L2_CID_BASE + 2
V4L2_CID_HUE = V4L2_CID_BASE + 3
V4L2_CID_AUTO_WHITE_BALANCE = V4L2_CID_BASE + 12
V4L2_CID_EXPOSURE = V4L2_CID_BASE + 17
V4L2_CID_AUTOGAIN = V4L2_CID_BASE + 18
V4L2_CID_GAIN = V4L2_CID_BASE + 19
V4L2_CID_POWER_LINE_FREQUENCY = V4L2_CID_BASE + 24
V4L2_CID_CAMERA_CLASS_BASE = 0x009A0900
V4L2_CID_EXPOSURE_AUTO = V4L2_CID_CAMERA_CLASS_BASE + 1
V4L2_CID_EXPOSURE_ABSOLUTE = V4L2_CID_CAMERA_CLASS_BASE + 2
V4L2_CID_FOCUS_ABSOLUTE = V4L2_CID_CAMERA_CLASS_BASE + 10
V4L2_CID_FOCUS_AUTO = V4L2_CID_CAMERA_CLASS_BASE + 12

CONSTANTS = {
    name: value
    for name, value in globals().items()
    if name.startswith(
        (
            "V4L2_BUF_",
            "V4L2_MEMORY_",
            "V4L2_FIELD_",
            "V4L2_CAP_",
            "V4L2_FMT_",
            "V4L2_FRM",
            "V4L2_CTRL_",
            "V4L2_CID_",
        )
    )
}


def fourcc(code: str) -> int:
    """'YUYV' -> the little-endian 32-bit code of v4l2_fourcc()."""
    b = code.encode("ascii").ljust(4)[:4]
    return b[0] | (b[1] << 8) | (b[2] << 16) | (b[3] << 24)


def fourcc_str(value: int) -> str:
    """The code back to its four characters ('Y16 ' keeps its space; big-endian flag shown)."""
    chars = "".join(chr((value >> s) & 0x7F) for s in (0, 8, 16, 24))
    return chars + ("-BE" if value & (1 << 31) else "")


def cstr(array: ctypes.Array) -> str:
    """A NUL-terminated __u8 array as text."""
    return bytes(array).split(b"\0", 1)[0].decode("utf-8", "replace")
