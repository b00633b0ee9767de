"""A V4L2 video output device as a render sink: the rendered face becomes a webcam.

With v4l2loopback (`modprobe v4l2loopback video_nr=10 card_label=FaceAR exclusive_caps=1`)
other programs (browsers, OBS, video calls) open /dev/video10 as a camera. The sink sets the
output format with VIDIOC_S_FMT (YUYV first: what most webcam readers take; then RGB24,
BGR24, XBGR32, RGB565), takes the size the driver settles on, and writes each frame scaled
to it with its aspect kept, through mmap'ed streaming buffers (QBUF/DQBUF) where the device
offers streaming, else with write().
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import mmap
import os
import select
from dataclasses import dataclass

import numpy as np

from device.outputs.sinks.framebuffer import fit
from device.v4l2 import abi

FORMATS = ("YUYV", "RGB3", "BGR3", "XR24", "RGBP")  # fourccs, in order of preference
FORMAT_NAMES = {
    "YUYV": "YUYV",
    "RGB24": "RGB3",
    "BGR24": "BGR3",
    "XBGR32": "XR24",
    "RGB565": "RGBP",
}
V4L2_COLORSPACE_SRGB = 8


@dataclass(frozen=True)
class OutputFormat:
    width: int
    height: int
    fourcc: str
    bytesperline: int
    sizeimage: int


def convert(rgb: np.ndarray, fmt: OutputFormat) -> bytes:
    """An RGB frame of the format's size as the bytes of one image in that format."""
    h, w = rgb.shape[:2]
    if fmt.fourcc == "YUYV":
        import cv2  # noqa: PLC0415 - OpenCV only for a YUYV output

        data = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2YUV_YUY2).reshape(h, w * 2)
        bpp = 2
    elif fmt.fourcc == "RGB3":
        data, bpp = rgb.reshape(h, w * 3), 3
    elif fmt.fourcc == "BGR3":
        data, bpp = np.ascontiguousarray(rgb[:, :, ::-1]).reshape(h, w * 3), 3
    elif fmt.fourcc == "XR24":  # memory order B, G, R, X
        data = np.dstack([rgb[:, :, ::-1], np.full((h, w, 1), 255, np.uint8)]).reshape(h, w * 4)
        bpp = 4
    elif fmt.fourcc == "RGBP":
        r, g, b = (rgb[..., i].astype(np.uint16) for i in range(3))
        px = ((r >> 3) << 11) | ((g >> 2) << 5) | (b >> 3)
        data, bpp = px.astype("<u2").view(np.uint8).reshape(h, w * 2), 2
    else:
        raise ValueError(f"pixel format {fmt.fourcc} is not supported")
    line = fmt.bytesperline or w * bpp
    if line != w * bpp:
        padded = np.zeros((h, line), np.uint8)
        padded[:, : w * bpp] = data
        data = padded
    out = np.ascontiguousarray(data).tobytes()
    if fmt.sizeimage and len(out) < fmt.sizeimage:
        out += bytes(fmt.sizeimage - len(out))
    return out


class V4L2OutputSink:
    """Frames to /dev/videoN (a video output node)."""

    def __init__(
        self,
        device: str,
        size: tuple[int, int] = (640, 480),
        pixel_format: str = "auto",
        buffers: int = 3,
        io: str = "auto",
    ) -> None:
        """`io`: "auto" (mmap streaming where offered, else write()), "write" or "mmap"."""
        if io not in ("auto", "write", "mmap"):
            raise ValueError(f"io {io!r}: expected auto, write or mmap")
        self.device = device
        self.name = f"v4l2:{device}"
        self.fd = os.open(device, os.O_RDWR | os.O_NONBLOCK)
        self._maps: list[mmap.mmap] = []
        self._queued: set[int] = set()
        self._streaming = False
        self.frames = 0
        self.dropped = 0  # frames not queued: every buffer still with the driver
        try:
            cap = abi.v4l2_capability()
            fcntl.ioctl(self.fd, abi.VIDIOC_QUERYCAP, cap)
            caps = (
                cap.device_caps
                if cap.capabilities & abi.V4L2_CAP_DEVICE_CAPS
                else (cap.capabilities)
            )
            self.driver = abi.cstr(cap.driver)
            self.card = abi.cstr(cap.card)
            if not caps & abi.V4L2_CAP_VIDEO_OUTPUT:
                raise OSError(
                    errno.ENODEV,
                    f"{device} ({self.card}) is not a video output "
                    "device (for v4l2loopback: the node it created)",
                )
            wanted = (
                FORMATS
                if pixel_format == "auto"
                else (FORMAT_NAMES.get(pixel_format, pixel_format),)
            )
            self.format = self._set_format(size, wanted)
            can_write = bool(caps & abi.V4L2_CAP_READWRITE)
            if io == "write" and not can_write:
                raise OSError(errno.ENOTSUP, f"{device}: no write() (V4L2_CAP_READWRITE)")
            can_stream = bool(caps & abi.V4L2_CAP_STREAMING)
            if io == "auto":
                # streaming first: vivid (kernel 6.1) answers write() with EINVAL on its
                # interlaced S-Video output, v4l2loopback takes both
                self.use_write = can_write and not can_stream
            else:
                self.use_write = io == "write"
            if not self.use_write:
                if not caps & abi.V4L2_CAP_STREAMING:
                    raise OSError(errno.ENOTSUP, f"{device}: neither write() nor streaming")
                self._setup_mmap(buffers)
        except Exception:
            self.close()
            raise

    def _set_format(self, size: tuple[int, int], wanted: tuple[str, ...]) -> OutputFormat:
        last = None
        for code in wanted:
            f = abi.v4l2_format()
            f.type = abi.V4L2_BUF_TYPE_VIDEO_OUTPUT
            f.fmt.pix.width, f.fmt.pix.height = size
            f.fmt.pix.pixelformat = abi.fourcc(code)
            f.fmt.pix.field = abi.V4L2_FIELD_NONE
            f.fmt.pix.colorspace = V4L2_COLORSPACE_SRGB
            try:
                fcntl.ioctl(self.fd, abi.VIDIOC_S_FMT, f)
            except OSError as e:
                last = e
                continue
            got = abi.fourcc_str(f.fmt.pix.pixelformat)
            if got in FORMATS:
                return OutputFormat(
                    f.fmt.pix.width,
                    f.fmt.pix.height,
                    got,
                    f.fmt.pix.bytesperline,
                    f.fmt.pix.sizeimage,
                )
            last = OSError(errno.EINVAL, f"driver chose {got}")
        raise OSError(
            errno.EINVAL,
            f"{self.device}: no output format it accepts among {', '.join(wanted)} ({last})",
        )

    def _setup_mmap(self, count: int) -> None:
        req = abi.v4l2_requestbuffers()
        req.count = count
        req.type = abi.V4L2_BUF_TYPE_VIDEO_OUTPUT
        req.memory = abi.V4L2_MEMORY_MMAP
        fcntl.ioctl(self.fd, abi.VIDIOC_REQBUFS, req)
        for i in range(req.count):
            buf = abi.v4l2_buffer()
            buf.index = i
            buf.type = abi.V4L2_BUF_TYPE_VIDEO_OUTPUT
            buf.memory = abi.V4L2_MEMORY_MMAP
            fcntl.ioctl(self.fd, abi.VIDIOC_QUERYBUF, buf)
            self._maps.append(
                mmap.mmap(
                    self.fd,
                    buf.length,
                    mmap.MAP_SHARED,
                    mmap.PROT_READ | mmap.PROT_WRITE,
                    offset=buf.m.offset,
                )
            )

    def write(self, frame: np.ndarray, index: int = 0) -> None:
        fmt = self.format
        data = convert(fit(frame, fmt.width, fmt.height), fmt)
        if self.use_write:
            self._write_all(data)
        elif not self._queue(data):
            self.dropped += 1
            return
        self.frames += 1

    def _write_all(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            try:
                n = os.write(self.fd, view)
            except BlockingIOError:
                select.select([], [self.fd], [], 1.0)
                continue
            view = view[n:]

    def _queue(self, data: bytes) -> bool:
        free = [i for i in range(len(self._maps)) if i not in self._queued]
        if not free:
            buf = abi.v4l2_buffer()
            buf.type = abi.V4L2_BUF_TYPE_VIDEO_OUTPUT
            buf.memory = abi.V4L2_MEMORY_MMAP
            r, w, _ = select.select([], [self.fd], [], 1.0)
            if not w:
                return False  # the driver holds every buffer: drop this frame
            try:
                fcntl.ioctl(self.fd, abi.VIDIOC_DQBUF, buf)
            except BlockingIOError:
                return False
            self._queued.discard(buf.index)
            free = [buf.index]
        i = free[0]
        m = self._maps[i]
        n = min(len(data), len(m))
        m[:n] = data[:n]
        buf = abi.v4l2_buffer()
        buf.index = i
        buf.type = abi.V4L2_BUF_TYPE_VIDEO_OUTPUT
        buf.memory = abi.V4L2_MEMORY_MMAP
        buf.bytesused = n
        buf.field = abi.V4L2_FIELD_NONE
        fcntl.ioctl(self.fd, abi.VIDIOC_QBUF, buf)
        self._queued.add(i)
        if not self._streaming:
            fcntl.ioctl(self.fd, abi.VIDIOC_STREAMON, ctypes.c_int(abi.V4L2_BUF_TYPE_VIDEO_OUTPUT))
            self._streaming = True
        return True

    def close(self) -> None:
        if self.fd < 0:
            return
        if self._streaming:
            with contextlib.suppress(OSError):
                fcntl.ioctl(
                    self.fd, abi.VIDIOC_STREAMOFF, ctypes.c_int(abi.V4L2_BUF_TYPE_VIDEO_OUTPUT)
                )
        for m in self._maps:
            m.close()
        self._maps.clear()
        os.close(self.fd)
        self.fd = -1
