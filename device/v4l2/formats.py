"""Pixel formats the camera layer reads, and the grey image taken from a mapped buffer.

Each converter reads the driver's buffer through a strided numpy view (no intermediate copy)
and returns ONE new contiguous uint8 array of shape (height, width): the luma bytes of YUYV /
UYVY picked with a stride of 2, the Y plane of NV12 / YUV420 and the other planar formats,
GREY row by row (dropping any row padding). That one copy is deliberate: the buffer goes back
to the driver as soon as the frame is taken, so the pipeline must own its pixels (it keeps the
previous image for tracking, outputs read it from other threads), and OpenCV wants contiguous
rows anyway. MJPEG is decoded straight to grey by OpenCV, imported only when a camera actually
delivers MJPEG (the capture path itself needs only numpy).
"""

from dataclasses import dataclass

import numpy as np

from .abi import fourcc


class FrameDecodeError(Exception):
    """One buffer could not be turned into an image (truncated, corrupt JPEG); the camera
    skips it and counts it."""


@dataclass(frozen=True)
class PixelFormat:
    fourcc: str  # 'YUYV'
    name: str  # V4L2_PIX_FMT_ name without the prefix
    kind: str  # how the grey image is taken: see _CONVERTERS
    bytes_per_pixel: float  # of the first plane's row, for drivers that leave bytesperline 0

    @property
    def code(self) -> int:
        return fourcc(self.fourcc)

    @property
    def compressed(self) -> bool:
        return self.kind == "jpeg"


# In order of preference when the camera offers several at the requested size and rate:
# formats whose grey image is a plane of the buffer first, JPEG (a decode per frame) late,
# RGB (arithmetic per pixel) last.
PIXEL_FORMATS: tuple[PixelFormat, ...] = (
    PixelFormat("GREY", "GREY", "plane", 1),
    PixelFormat("YUYV", "YUYV", "luma_even", 2),
    PixelFormat("UYVY", "UYVY", "luma_odd", 2),
    PixelFormat("YVYU", "YVYU", "luma_even", 2),
    PixelFormat("VYUY", "VYUY", "luma_odd", 2),
    PixelFormat("NV12", "NV12", "plane", 1),
    PixelFormat("NV21", "NV21", "plane", 1),
    PixelFormat("YU12", "YUV420", "plane", 1),
    PixelFormat("YV12", "YVU420", "plane", 1),
    PixelFormat("NV16", "NV16", "plane", 1),
    PixelFormat("NV61", "NV61", "plane", 1),
    PixelFormat("422P", "YUV422P", "plane", 1),
    PixelFormat("Y16 ", "Y16", "y16", 2),
    PixelFormat("MJPG", "MJPEG", "jpeg", 0),
    PixelFormat("JPEG", "JPEG", "jpeg", 0),
    PixelFormat("RGB3", "RGB24", "rgb", 3),
    PixelFormat("BGR3", "BGR24", "bgr", 3),
)
BY_CODE: dict[int, PixelFormat] = {f.code: f for f in PIXEL_FORMATS}
BY_FOURCC: dict[str, PixelFormat] = {f.fourcc.strip(): f for f in PIXEL_FORMATS}
READABLE = ", ".join(f.fourcc.strip() for f in PIXEL_FORMATS)


def lookup(name: str) -> PixelFormat | None:
    """A format by fourcc ('YUYV', 'Y16') or V4L2 name ('YUV420', 'MJPEG'), any case."""
    key = name.strip().upper()
    return BY_FOURCC.get(key) or next((f for f in PIXEL_FORMATS if f.name == key), None)


def to_gray(
    fmt: PixelFormat, buf, bytesused: int, width: int, height: int, bytesperline: int
) -> np.ndarray:
    """The grey image of one frame in `buf` (an mmap or any buffer), as a new array."""
    bpl = bytesperline or int(width * fmt.bytes_per_pixel)
    if fmt.kind == "jpeg":
        return _decode_jpeg(buf, bytesused)
    need = bpl * (height - 1) + int(width * fmt.bytes_per_pixel)
    if bytesused and bytesused < need:
        raise FrameDecodeError(f"short frame: {bytesused} bytes, {need} needed")
    rows = None
    try:
        if fmt.kind == "y16":
            rows16 = np.frombuffer(buf, "<u2", count=height * bpl // 2).reshape(height, -1)
            try:
                return (rows16[:, :width] >> 8).astype(np.uint8)
            finally:
                del rows16
        rows = np.frombuffer(buf, np.uint8, count=min(len(buf), height * bpl))
        if rows.size < height * bpl:  # the last row may lack its padding
            rows = np.concatenate([rows, np.zeros(height * bpl - rows.size, np.uint8)])
        rows = rows.reshape(height, bpl)
        if fmt.kind == "plane":
            return rows[:, :width].copy()
        if fmt.kind == "luma_even":
            return rows[:, 0 : 2 * width : 2].copy()
        if fmt.kind == "luma_odd":
            return rows[:, 1 : 2 * width : 2].copy()
        if fmt.kind in ("rgb", "bgr"):
            px = rows[:, : 3 * width].reshape(height, width, 3).astype(np.uint16)
            r, b = (px[..., 0], px[..., 2]) if fmt.kind == "rgb" else (px[..., 2], px[..., 0])
            return ((77 * r + 150 * px[..., 1] + 29 * b + 128) >> 8).astype(np.uint8)
        raise ValueError(f"no converter for {fmt.kind}")
    finally:
        # views into an mmap pin it (mmap.close() refuses while a view exists): drop ours
        # here, before any exception carries this frame's locals away
        del rows


def _decode_jpeg(buf, bytesused: int) -> np.ndarray:
    import cv2  # noqa: PLC0415 - only MJPEG cameras need OpenCV in the capture path

    data = np.frombuffer(buf, np.uint8, count=bytesused or len(buf))
    try:
        image = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE)
    finally:
        del data
    if image is None:
        raise FrameDecodeError(f"corrupt JPEG frame ({bytesused} bytes)")
    return image
