"""Pixel formats the camera layer reads, and the grey image taken from a mapped buffer.

Each converter reads the driver's buffer through a strided numpy view (no intermediate copy)
and returns ONE new contiguous uint8 array of shape (height, width): the luma bytes of YUYV /
UYVY picked with a stride of 2, the Y plane of NV12 / YUV420 and the other planar formats,
GREY row by row (dropping any row padding). That one copy is deliberate: the buffer goes back
to the driver as soon as the frame is taken, so the pipeline must own its pixels (it keeps the
previous image for tracking, outputs read it from other threads), and OpenCV wants contiguous
rows anyway. MJPEG is decoded straight to grey by OpenCV, imported only when a camera actually
delivers MJPEG (the capture path itself needs only numpy).

Colour (`decode(..., color=True)`, for the `mesh` backend, whose models were trained on
colour): every format but GREY and Y16 also gives the frame as BGR, converted by OpenCV from
the buffer's own layout (BT.601 for the YUV formats). It costs a conversion per frame, so the
camera does it only when asked. MJPEG is then decoded once, in colour, and its grey image
taken from that.
"""

from dataclasses import dataclass

import numpy as np

from device.v4l2.abi import fourcc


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


def _decode_jpeg(buf, bytesused: int, color: bool = False) -> np.ndarray:
    import cv2  # noqa: PLC0415 - only MJPEG cameras need OpenCV in the capture path

    data = np.frombuffer(buf, np.uint8, count=bytesused or len(buf))
    try:
        image = cv2.imdecode(data, cv2.IMREAD_COLOR if color else cv2.IMREAD_GRAYSCALE)
    finally:
        del data
    if image is None:
        raise FrameDecodeError(f"corrupt JPEG frame ({bytesused} bytes)")
    return image


def decode(
    fmt: PixelFormat,
    buf,
    bytesused: int,
    width: int,
    height: int,
    bytesperline: int,
    color: bool = False,
) -> tuple[np.ndarray, np.ndarray | None]:
    """The grey image of one frame and, with `color`, the frame in colour (BGR; None for a
    format without colour: GREY, Y16), both new arrays."""
    if not color or fmt.fourcc in GREY_ONLY:
        return to_gray(fmt, buf, bytesused, width, height, bytesperline), None
    import cv2  # noqa: PLC0415 - colour is asked for by a consumer that has OpenCV anyway

    if fmt.kind == "jpeg":
        bgr = _decode_jpeg(buf, bytesused, color=True)
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), bgr
    gray = to_gray(fmt, buf, bytesused, width, height, bytesperline)
    return gray, to_color(fmt, buf, bytesused, width, height, bytesperline)


GREY_ONLY = ("GREY", "Y16 ")
# fourcc -> <name> of OpenCV's COLOR_YUV2BGR_<name>, by how the chroma is laid out
_PACKED = {"YUYV": "YUYV", "UYVY": "UYVY", "YVYU": "YVYU"}  # 4:2:2 interleaved with Y
_YUV420 = {"NV12": "NV12", "NV21": "NV21", "YU12": "I420", "YV12": "YV12"}  # after the Y plane


def to_color(
    fmt: PixelFormat, buf, bytesused: int, width: int, height: int, bytesperline: int
) -> np.ndarray | None:
    """The frame in colour as a new (height, width, 3) BGR array; None for GREY and Y16.
    The 4:2:0 and 4:2:2 formats need an even width (and height, 4:2:0), as V4L2's do."""
    import cv2  # noqa: PLC0415 - colour is asked for by a consumer that has OpenCV anyway

    if fmt.fourcc in GREY_ONLY:
        return None
    if fmt.kind == "jpeg":
        return _decode_jpeg(buf, bytesused, color=True)
    bpl = bytesperline or int(width * fmt.bytes_per_pixel)
    code = fmt.fourcc.strip()
    h, w, cw = height, width, width // 2
    # the whole frame in V4L2's single-planar layouts: the Y (or only) plane, then for the
    # 4:2:0 / 4:2:2 formats their chroma, whose planes have half the Y plane's bytesperline
    total = h * bpl
    if fmt.kind == "plane":
        total = 2 * total if code in ("NV16", "NV61", "422P") else 3 * total // 2
    need = total - (bpl - int(width * fmt.bytes_per_pixel))  # the last row's padding may lack
    if bytesused and bytesused < need:
        raise FrameDecodeError(f"short frame: {bytesused} bytes, {need} needed for colour")
    # views into the mmap, each dropped in `finally` (hence Optional)
    y: np.ndarray | None
    chroma: np.ndarray | None
    packed: np.ndarray | None
    px: np.ndarray | None
    c: np.ndarray | None
    frame: np.ndarray | None
    data: np.ndarray | None
    data = np.frombuffer(buf, np.uint8, count=min(len(buf), total))
    try:
        if data.size < total:
            data = np.concatenate([data, np.zeros(total - data.size, np.uint8)])
        y = data[: h * bpl].reshape(h, bpl)
        chroma = data[h * bpl :]
        if code in _PACKED or code == "VYUY":
            packed = y[:, : 2 * w].reshape(h, w, 2)
            if code == "VYUY":  # V Y0 U Y1 -> U Y0 V Y1, which OpenCV reads
                packed = y[:, : 2 * w].reshape(h, cw, 4)[:, :, (2, 1, 0, 3)].reshape(h, w, 2)
                code = "UYVY"
            return cv2.cvtColor(packed, getattr(cv2, f"COLOR_YUV2BGR_{_PACKED[code]}"))
        if fmt.kind in ("rgb", "bgr"):
            px = y[:, : 3 * w].reshape(h, w, 3)
            return cv2.cvtColor(px, cv2.COLOR_RGB2BGR) if fmt.kind == "rgb" else px.copy()
        if code in _YUV420:
            # OpenCV reads the frame as 3h/2 rows of w: Y rows, then the chroma packed tight
            # (already so when the rows have no padding)
            if bpl == w:
                frame = data.reshape(3 * h // 2, w)
            elif code in ("NV12", "NV21"):  # h/2 rows of interleaved chroma pairs
                frame = np.concatenate([y[:, :w], chroma.reshape(h // 2, bpl)[:, :w]])
            else:  # two planes of h/2 rows of w/2, one after the other
                c = chroma.reshape(h, bpl // 2)[:, :cw]
                frame = np.concatenate([y[:, :w].ravel(), c.ravel()]).reshape(3 * h // 2, w)
            return cv2.cvtColor(frame, getattr(cv2, f"COLOR_YUV2BGR_{_YUV420[code]}"))
        # 4:2:2 planar and semi-planar: interleaved into YUYV (or YVYU), which OpenCV reads
        packed = np.empty((h, w, 2), np.uint8)
        packed[:, :, 0] = y[:, :w]
        if code in ("NV16", "NV61"):  # h rows of interleaved chroma pairs
            packed[:, :, 1] = chroma.reshape(h, bpl)[:, :w]
        else:  # 422P: a U plane, then a V plane, each of h rows of w/2
            c = chroma.reshape(2, h, bpl // 2)[:, :, :cw]
            packed[:, 0::2, 1], packed[:, 1::2, 1] = c[0], c[1]
        return cv2.cvtColor(
            packed, cv2.COLOR_YUV2BGR_YVYU if code == "NV61" else cv2.COLOR_YUV2BGR_YUYV
        )
    finally:
        # views into an mmap pin it (as in to_gray): drop every one before leaving
        y = chroma = packed = px = c = frame = data = None  # noqa: F841
