"""The Linux framebuffer (/dev/fbN) as a render sink.

Geometry and pixel layout come from FBIOGET_VSCREENINFO and FBIOGET_FSCREENINFO: the visible
resolution, the virtual one and its offsets, bits per pixel, the red/green/blue/transp
bit-fields and the line length. Any 16-, 24- or 32-bit packed layout the bit-fields
describe is written (RGB565, XRGB8888, BGR variants ...); the frame is scaled to fit with
its aspect kept (black bars) and copied row by row into the mmap'ed visible area.

A console on the same display draws its cursor over the face: `setterm --cursor off >
/dev/tty1` or `echo 0 > /sys/class/graphics/fbcon/cursor_blink` (see docs/rendering.md).
"""

from __future__ import annotations

import ctypes
import fcntl
import mmap
import os
from dataclasses import dataclass

import numpy as np

FBIOGET_VSCREENINFO = 0x4600
FBIOGET_FSCREENINFO = 0x4602


class FbBitfield(ctypes.Structure):
    _fields_ = [
        ("offset", ctypes.c_uint32),
        ("length", ctypes.c_uint32),
        ("msb_right", ctypes.c_uint32),
    ]


class FbVarScreeninfo(ctypes.Structure):
    _fields_ = [
        ("xres", ctypes.c_uint32),
        ("yres", ctypes.c_uint32),
        ("xres_virtual", ctypes.c_uint32),
        ("yres_virtual", ctypes.c_uint32),
        ("xoffset", ctypes.c_uint32),
        ("yoffset", ctypes.c_uint32),
        ("bits_per_pixel", ctypes.c_uint32),
        ("grayscale", ctypes.c_uint32),
        ("red", FbBitfield),
        ("green", FbBitfield),
        ("blue", FbBitfield),
        ("transp", FbBitfield),
        ("nonstd", ctypes.c_uint32),
        ("activate", ctypes.c_uint32),
        ("height", ctypes.c_uint32),
        ("width", ctypes.c_uint32),
        ("accel_flags", ctypes.c_uint32),
        ("pixclock", ctypes.c_uint32),
        ("left_margin", ctypes.c_uint32),
        ("right_margin", ctypes.c_uint32),
        ("upper_margin", ctypes.c_uint32),
        ("lower_margin", ctypes.c_uint32),
        ("hsync_len", ctypes.c_uint32),
        ("vsync_len", ctypes.c_uint32),
        ("sync", ctypes.c_uint32),
        ("vmode", ctypes.c_uint32),
        ("rotate", ctypes.c_uint32),
        ("colorspace", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32 * 4),
    ]


class FbFixScreeninfo(ctypes.Structure):
    _fields_ = [
        ("id", ctypes.c_char * 16),
        ("smem_start", ctypes.c_ulong),
        ("smem_len", ctypes.c_uint32),
        ("type", ctypes.c_uint32),
        ("type_aux", ctypes.c_uint32),
        ("visual", ctypes.c_uint32),
        ("xpanstep", ctypes.c_uint16),
        ("ypanstep", ctypes.c_uint16),
        ("ywrapstep", ctypes.c_uint16),
        ("line_length", ctypes.c_uint32),
        ("mmio_start", ctypes.c_ulong),
        ("mmio_len", ctypes.c_uint32),
        ("accel", ctypes.c_uint32),
        ("capabilities", ctypes.c_uint16),
        ("reserved", ctypes.c_uint16 * 2),
    ]


@dataclass(frozen=True)
class Channel:
    offset: int
    length: int


@dataclass(frozen=True)
class FbGeometry:
    xres: int
    yres: int
    bits_per_pixel: int
    red: Channel
    green: Channel
    blue: Channel
    transp: Channel = Channel(0, 0)
    line_length: int = 0  # bytes per line (0: xres_virtual * bytes per pixel)
    xres_virtual: int = 0
    yres_virtual: int = 0
    xoffset: int = 0
    yoffset: int = 0
    smem_len: int = 0
    id: str = ""

    @property
    def bytes_per_pixel(self) -> int:
        return (self.bits_per_pixel + 7) // 8

    @property
    def stride(self) -> int:
        return self.line_length or max(self.xres_virtual, self.xres) * self.bytes_per_pixel

    @property
    def map_size(self) -> int:
        need = self.stride * (self.yoffset + self.yres)
        return max(need, self.smem_len) if self.smem_len else need

    def describe(self) -> str:
        fmt = "".join(
            f"{n}{c.length}" for n, c in (("R", self.red), ("G", self.green), ("B", self.blue))
        )
        return (
            f"{self.id or 'fb'} {self.xres}x{self.yres} {self.bits_per_pixel} bpp "
            f"{fmt} (R@{self.red.offset} G@{self.green.offset} B@{self.blue.offset}), "
            f"{self.stride} bytes/line"
        )

    @classmethod
    def from_structs(cls, var: FbVarScreeninfo, fix: FbFixScreeninfo) -> FbGeometry:
        for bf in (var.red, var.green, var.blue):
            if bf.msb_right:
                raise ValueError("framebuffer with msb_right bit-fields is not supported")
        return cls(
            xres=var.xres,
            yres=var.yres,
            bits_per_pixel=var.bits_per_pixel,
            red=Channel(var.red.offset, var.red.length),
            green=Channel(var.green.offset, var.green.length),
            blue=Channel(var.blue.offset, var.blue.length),
            transp=Channel(var.transp.offset, var.transp.length),
            line_length=fix.line_length,
            xres_virtual=var.xres_virtual,
            yres_virtual=var.yres_virtual,
            xoffset=var.xoffset,
            yoffset=var.yoffset,
            smem_len=fix.smem_len,
            id=fix.id.decode(errors="replace"),
        )


RGB565 = dict(bits_per_pixel=16, red=Channel(11, 5), green=Channel(5, 6), blue=Channel(0, 5))
XRGB8888 = dict(
    bits_per_pixel=32,
    red=Channel(16, 8),
    green=Channel(8, 8),
    blue=Channel(0, 8),
    transp=Channel(24, 0),
)


def query(fd: int) -> FbGeometry:
    var = FbVarScreeninfo()
    fix = FbFixScreeninfo()
    fcntl.ioctl(fd, FBIOGET_VSCREENINFO, var)
    fcntl.ioctl(fd, FBIOGET_FSCREENINFO, fix)
    return FbGeometry.from_structs(var, fix)


def pack_pixels(rgb: np.ndarray, geo: FbGeometry) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (H, W * bytes per pixel) uint8 in the framebuffer's layout."""
    h, w, _ = rgb.shape
    bpp = geo.bits_per_pixel
    if bpp not in (16, 24, 32):
        raise ValueError(f"{bpp} bits per pixel is not supported (16, 24 or 32)")
    if (
        bpp == 32
        and geo.red == Channel(16, 8)
        and geo.green == Channel(8, 8)
        and geo.blue == Channel(0, 8)
    ):
        out = np.empty((h, w, 4), np.uint8)  # XRGB8888 little-endian: B G R X in memory
        out[..., 0] = rgb[..., 2]
        out[..., 1] = rgb[..., 1]
        out[..., 2] = rgb[..., 0]
        out[..., 3] = 255 if geo.transp.length else 0
        return out.reshape(h, w * 4)
    px: np.ndarray = np.zeros((h, w), np.uint32)
    for ch, bf in ((0, geo.red), (1, geo.green), (2, geo.blue)):
        if bf.length == 0:
            continue
        v: np.ndarray = rgb[..., ch].astype(np.uint32)
        v = v >> (8 - bf.length) if bf.length <= 8 else v << (bf.length - 8)
        px |= v << bf.offset
    if geo.transp.length:
        px |= np.uint32(((1 << geo.transp.length) - 1) << geo.transp.offset)
    if bpp == 16:
        return px.astype("<u2").view(np.uint8).reshape(h, w * 2)
    if bpp == 32:
        return px.astype("<u4").view(np.uint8).reshape(h, w * 4)
    return px.astype("<u4").view(np.uint8).reshape(h, w, 4)[..., :3].reshape(h, w * 3)


def fit(rgb: np.ndarray, width: int, height: int) -> np.ndarray:
    """`rgb` scaled to fit width x height with its aspect ratio, centred on black."""
    h, w = rgb.shape[:2]
    scale = min(width / w, height / h)
    nw, nh = max(1, round(w * scale)), max(1, round(h * scale))
    if (nw, nh) != (w, h):
        import cv2  # noqa: PLC0415 - OpenCV only for a frame that must be scaled

        interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
        rgb = cv2.resize(rgb, (nw, nh), interpolation=interp)
    if (nw, nh) == (width, height):
        return rgb
    canvas = np.zeros((height, width, 3), np.uint8)
    x0, y0 = (width - nw) // 2, (height - nh) // 2
    canvas[y0 : y0 + nh, x0 : x0 + nw] = rgb
    return canvas


def corner(rgb: np.ndarray, image: np.ndarray, margin: int = 8) -> np.ndarray:
    """`image` pasted into the bottom-right corner of a copy of `rgb` (cropped to fit)."""
    out = rgb.copy()
    h = min(image.shape[0], out.shape[0] - margin)
    w = min(image.shape[1], out.shape[1] - margin)
    if h > 0 and w > 0:
        y0, x0 = out.shape[0] - margin - h, out.shape[1] - margin - w
        out[y0 : y0 + h, x0 : x0 + w] = image[:h, :w]
    return out


class FramebufferSink:
    """Writes frames to /dev/fbN (or, with `geometry`, to any file laid out like one)."""

    def __init__(self, device: str = "/dev/fb0", geometry: FbGeometry | None = None) -> None:
        self.device = device
        # an RGB image drawn in the bottom-right corner of every frame (the web console's
        # address as a QR code, for a phone); None = none
        self.overlay: np.ndarray | None = None
        self.name = f"framebuffer:{device}"
        try:
            self.fd = os.open(device, os.O_RDWR)
        except OSError as e:
            raise OSError(e.errno, f"{device}: {e.strerror}") from None
        try:
            self.geometry = geometry if geometry is not None else query(self.fd)
            geo = self.geometry
            if geo.xres == 0 or geo.yres == 0:
                raise ValueError(f"{device}: framebuffer reports {geo.xres}x{geo.yres}")
            pack_pixels(np.zeros((1, 1, 3), np.uint8), geo)  # unsupported layouts fail here
            self.map: mmap.mmap | None = mmap.mmap(
                self.fd, geo.map_size, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE
            )
        except Exception:
            os.close(self.fd)
            raise
        self._rows = np.ndarray(
            (geo.yres, geo.stride), np.uint8, self.map, geo.yoffset * geo.stride
        )
        self._x0 = geo.xoffset * geo.bytes_per_pixel
        self._x1 = self._x0 + geo.xres * geo.bytes_per_pixel

    def write(self, frame: np.ndarray, index: int = 0) -> None:
        geo = self.geometry
        shown = fit(frame, geo.xres, geo.yres)
        if self.overlay is not None:
            shown = corner(shown, self.overlay)
        packed = pack_pixels(shown, geo)
        self._rows[:, self._x0 : self._x1] = packed

    def clear(self) -> None:
        self._rows[:, self._x0 : self._x1] = 0

    def close(self) -> None:
        mapped = getattr(self, "map", None)  # None too when __init__ failed before mapping
        if mapped is not None:
            del self._rows
            mapped.close()
            self.map = None
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def read_back(path: str, geo: FbGeometry) -> np.ndarray:
    """The visible area of a framebuffer (or file) as (H, W, 3) RGB, for tests and checks."""
    with open(path, "rb") as f:
        f.seek(geo.yoffset * geo.stride)
        raw = np.frombuffer(f.read(geo.yres * geo.stride), np.uint8).reshape(geo.yres, geo.stride)
    bpp = geo.bytes_per_pixel
    row = raw[:, geo.xoffset * bpp : (geo.xoffset + geo.xres) * bpp]
    if bpp == 2:
        px: np.ndarray = row.copy().view("<u2").astype(np.uint32)
    elif bpp == 4:
        px = row.copy().view("<u4").astype(np.uint32)
    else:
        b = row.reshape(geo.yres, geo.xres, 3).astype(np.uint32)
        px = b[..., 0] | (b[..., 1] << 8) | (b[..., 2] << 16)
    px = px.reshape(geo.yres, geo.xres)
    out = np.zeros((geo.yres, geo.xres, 3), np.uint8)
    for ch, bf in ((0, geo.red), (1, geo.green), (2, geo.blue)):
        v = (px >> bf.offset) & ((1 << bf.length) - 1)
        out[..., ch] = (v * 255 // ((1 << bf.length) - 1)).astype(np.uint8)
    return out
