"""Grey images from each pixel format's memory layout, and format/size/rate negotiation.
Buffers are real anonymous mmaps laid out as the V4L2 spec describes each format; the driver
side is tested against vivid in tests/test_v4l2_vm.py."""

import mmap
from fractions import Fraction

import cv2
import numpy as np
import pytest

from device.v4l2 import CaptureSettings, V4L2Error, choose_mode
from device.v4l2.formats import BY_FOURCC, FrameDecodeError, decode, lookup, to_gray
from device.v4l2.node import FormatDesc, IntervalRange, SizeRange

W, H = 64, 48
rng = np.random.default_rng(7)
Y = rng.integers(0, 256, (H, W), dtype=np.uint8)
U = rng.integers(0, 256, (H, W // 2), dtype=np.uint8)
V = rng.integers(0, 256, (H, W // 2), dtype=np.uint8)


def layout(fourcc: str, pad: int) -> tuple[bytes, int]:
    """The frame bytes of Y/U/V in `fourcc`, rows padded by `pad` bytes; and bytesperline."""

    def padded(rows: np.ndarray) -> np.ndarray:
        return np.pad(rows, ((0, 0), (0, pad)), constant_values=0xEE)

    if fourcc in ("YUYV", "YVYU", "UYVY", "VYUY"):
        packed = np.empty((H, 2 * W), np.uint8)
        c1, c2 = (U, V) if fourcc in ("YUYV", "UYVY") else (V, U)
        if fourcc in ("YUYV", "YVYU"):
            packed[:, 0::2], packed[:, 1::4], packed[:, 3::4] = Y, c1, c2
        else:
            packed[:, 1::2], packed[:, 0::4], packed[:, 2::4] = Y, c1, c2
        return padded(packed).tobytes(), 2 * W + pad
    if fourcc in ("GREY",):
        return padded(Y).tobytes(), W + pad
    if fourcc in ("NV12", "NV21", "YU12", "YV12"):  # 4:2:0: Y plane then chroma, same stride
        chroma = rng.integers(0, 256, (H // 2, W + pad), dtype=np.uint8)
        return padded(Y).tobytes() + chroma.tobytes(), W + pad
    raise ValueError(fourcc)


def in_mmap(data: bytes) -> mmap.mmap:
    m = mmap.mmap(-1, len(data) + 4096)  # a mapping longer than the frame, like a driver's
    m[: len(data)] = data
    return m


@pytest.mark.parametrize(
    "fourcc", ["YUYV", "YVYU", "UYVY", "VYUY", "GREY", "NV12", "NV21", "YU12", "YV12"]
)
@pytest.mark.parametrize("pad", [0, 16])
def test_luma_is_taken_from_each_layout(fourcc, pad):
    data, bpl = layout(fourcc, pad)
    m = in_mmap(data)
    gray = to_gray(BY_FOURCC[fourcc], m, len(data), W, H, bpl)
    assert gray.shape == (H, W) and gray.dtype == np.uint8
    assert gray.flags["C_CONTIGUOUS"] and gray.flags["OWNDATA"]
    np.testing.assert_array_equal(gray, Y)
    m.close()  # raises BufferError if the converter left a view on the mapping
    np.testing.assert_array_equal(gray, Y)  # the image outlives the buffer


def test_y16_takes_the_high_byte():
    y16 = (Y.astype(np.uint16) << 8) | 0x5A
    m = in_mmap(y16.astype("<u2").tobytes())
    np.testing.assert_array_equal(to_gray(BY_FOURCC["Y16"], m, H * W * 2, W, H, 2 * W), Y)
    m.close()


def test_rgb_and_bgr_give_the_bt601_weighted_grey():
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    expect = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(int)
    for fourcc, pixels in (("RGB3", rgb), ("BGR3", rgb[..., ::-1])):
        m = in_mmap(np.ascontiguousarray(pixels).tobytes())
        gray = to_gray(BY_FOURCC[fourcc], m, H * W * 3, W, H, 3 * W)
        assert np.abs(gray.astype(int) - expect).max() <= 1
        m.close()


def test_mjpeg_is_decoded_to_grey():
    ok, jpeg = cv2.imencode(".jpg", cv2.GaussianBlur(Y, (5, 5), 0), [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    m = in_mmap(jpeg.tobytes())
    gray = to_gray(BY_FOURCC["MJPG"], m, len(jpeg), W, H, 0)
    assert gray.shape == (H, W)
    assert np.abs(gray.astype(int) - cv2.GaussianBlur(Y, (5, 5), 0)).mean() < 3
    m.close()


def test_short_and_corrupt_frames_are_reported():
    data, bpl = layout("YUYV", 0)
    with pytest.raises(FrameDecodeError, match="short frame"):
        to_gray(BY_FOURCC["YUYV"], in_mmap(data), len(data) // 2, W, H, bpl)
    with pytest.raises(FrameDecodeError, match="corrupt JPEG"):
        to_gray(BY_FOURCC["MJPG"], in_mmap(b"\xff\xd8 not a jpeg"), 12, W, H, 0)


def test_formats_are_found_by_fourcc_or_v4l2_name():
    assert lookup("yuyv").fourcc == "YUYV"
    assert lookup("YUV420").fourcc == "YU12"
    assert lookup("MJPEG").fourcc == "MJPG"
    assert lookup("BA81") is None


# --- negotiation ----------------------------------------------------------------------------


def desc(fourcc: str, text: str = "") -> FormatDesc:
    code = (
        BY_FOURCC[fourcc].code if fourcc in BY_FOURCC else int.from_bytes(fourcc.encode(), "little")
    )
    return FormatDesc(fourcc, code, text or fourcc, 0)


def size(w: int, h: int, *fps: float):
    return (
        SizeRange(w, w, 1, h, h, 1),
        [
            IntervalRange(Fraction(1) / Fraction(f), Fraction(1) / Fraction(f), Fraction(0))
            for f in fps
        ],
    )


# a typical USB webcam: YUYV is limited by USB bandwidth at big sizes, MJPEG is not
WEBCAM = [
    (desc("YUYV", "YUYV 4:2:2"), [size(640, 480, 30, 15), size(1280, 720, 10, 5)]),
    (desc("MJPG", "Motion-JPEG"), [size(640, 480, 30), size(1280, 720, 30, 15)]),
]


def test_uncompressed_is_preferred_when_it_reaches_the_rate():
    mode = choose_mode(WEBCAM, CaptureSettings(640, 480, 30))
    assert (mode.format.fourcc, mode.width, mode.height, mode.fps) == ("YUYV", 640, 480, 30.0)


def test_mjpeg_is_chosen_when_only_it_reaches_the_rate():
    mode = choose_mode(WEBCAM, CaptureSettings(1280, 720, 30))
    assert (mode.format.fourcc, mode.width, mode.height, mode.fps) == ("MJPG", 1280, 720, 30.0)
    # asked for a slow rate, YUYV is fine again
    assert choose_mode(WEBCAM, CaptureSettings(1280, 720, 10)).format.fourcc == "YUYV"


def test_nearest_size_and_rate_are_chosen():
    mode = choose_mode(WEBCAM, CaptureSettings(800, 600, 24))
    assert (mode.width, mode.height) == (640, 480) and mode.fps == 30.0
    stepwise = [
        (
            desc("GREY"),
            [
                (
                    SizeRange(16, 1920, 16, 16, 1080, 8),
                    [IntervalRange(Fraction(1, 120), Fraction(1, 1), Fraction(0))],
                )
            ],
        )
    ]
    mode = choose_mode(stepwise, CaptureSettings(650, 490, 30))
    assert (mode.width, mode.height, mode.fps) == (656, 488, 30.0)


def test_a_requested_format_is_insisted_on():
    assert (
        choose_mode(WEBCAM, CaptureSettings(640, 480, 30, pixel_format="MJPG")).format.fourcc
        == "MJPG"
    )
    with pytest.raises(
        V4L2Error,
        match=r"cam0: does not offer pixel format GREY; it offers "
        r"YUYV \(YUYV 4:2:2\), MJPG \(Motion-JPEG\)",
    ):
        choose_mode(WEBCAM, CaptureSettings(pixel_format="GREY"), "cam0")


def test_a_camera_with_no_readable_format_is_named():
    bayer = [(desc("BA81", "8-bit Bayer BGBG/GRGR"), [size(640, 480, 30)])]
    with pytest.raises(V4L2Error, match=r"cam0: offers no pixel format FaceAR can read .*BA81"):
        choose_mode(bayer, CaptureSettings(), "cam0")


def test_capture_settings_are_checked_early():
    with pytest.raises(ValueError, match="pixel format 'H264'"):
        CaptureSettings(pixel_format="H264")
    with pytest.raises(ValueError, match="buffers 0"):
        CaptureSettings(buffers=0)
    with pytest.raises(ValueError, match="fps"):
        CaptureSettings(fps=0)


# Colour: a picture of solid 8x8 blocks (so chroma subsampling loses nothing), its BT.601
# Y / Cb / Cr from OpenCV, laid out per format; each layout must give the picture back.
BLOCKS = np.kron(
    rng.integers(30, 226, (H // 8, W // 8, 3), dtype=np.uint8), np.ones((8, 8, 1), np.uint8)
)
_I420 = cv2.cvtColor(BLOCKS, cv2.COLOR_BGR2YUV_I420)
CY, CU, CV = (
    _I420[:H],
    _I420[H : H + H // 4].reshape(H // 2, W // 2),
    _I420[H + H // 4 :].reshape(H // 2, W // 2),
)


def colour_layout(fourcc: str, pad: int) -> tuple[bytes, int]:
    """BLOCKS in `fourcc`, Y rows padded by `pad` bytes (chroma planes by half as much)."""
    u422, v422 = np.repeat(CU, 2, axis=0), np.repeat(CV, 2, axis=0)  # full-height chroma

    def rows(a: np.ndarray, p: int) -> bytes:
        return np.pad(a, ((0, 0), (0, p)), constant_values=0xEE).tobytes()

    def pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        out = np.empty((a.shape[0], 2 * a.shape[1]), np.uint8)
        out[:, 0::2], out[:, 1::2] = a, b
        return out

    if fourcc in ("YUYV", "YVYU", "UYVY", "VYUY"):
        c1, c2 = (u422, v422) if fourcc in ("YUYV", "UYVY") else (v422, u422)
        packed = np.empty((H, 2 * W), np.uint8)
        if fourcc in ("YUYV", "YVYU"):
            packed[:, 0::2], packed[:, 1::4], packed[:, 3::4] = CY, c1, c2
        else:
            packed[:, 1::2], packed[:, 0::4], packed[:, 2::4] = CY, c1, c2
        return rows(packed, pad), 2 * W + pad
    y = rows(CY, pad)
    chroma = {
        "NV12": rows(pairs(CU, CV), pad),
        "NV21": rows(pairs(CV, CU), pad),
        "YU12": rows(CU, pad // 2) + rows(CV, pad // 2),
        "YV12": rows(CV, pad // 2) + rows(CU, pad // 2),
        "NV16": rows(pairs(u422, v422), pad),
        "NV61": rows(pairs(v422, u422), pad),
        "422P": rows(u422, pad // 2) + rows(v422, pad // 2),
    }[fourcc]
    return y + chroma, W + pad


COLOUR_FORMATS = [
    "YUYV",
    "YVYU",
    "UYVY",
    "VYUY",
    "NV12",
    "NV21",
    "YU12",
    "YV12",
    "NV16",
    "NV61",
    "422P",
]


@pytest.mark.parametrize("fourcc", COLOUR_FORMATS)
@pytest.mark.parametrize("pad", [0, 16])
def test_colour_is_decoded_from_each_layout(fourcc, pad):
    data, bpl = colour_layout(fourcc, pad)
    m = in_mmap(data)
    gray, bgr = decode(BY_FOURCC[fourcc], m, len(data), W, H, bpl, color=True)
    np.testing.assert_array_equal(gray, CY)  # the grey image is the same with or without
    assert bgr.shape == (H, W, 3) and bgr.dtype == np.uint8 and bgr.flags["OWNDATA"]
    assert np.abs(bgr.astype(int) - BLOCKS).max() <= 3  # the BT.601 round trip's rounding
    m.close()  # raises BufferError if the converter left a view on the mapping
    assert decode(BY_FOURCC[fourcc], in_mmap(data), len(data), W, H, bpl)[1] is None  # not asked


def test_colour_of_rgb_mjpeg_and_grey_formats():
    for fourcc, pixels in (("RGB3", BLOCKS[..., ::-1]), ("BGR3", BLOCKS)):
        m = in_mmap(np.ascontiguousarray(pixels).tobytes())
        _, bgr = decode(BY_FOURCC[fourcc], m, H * W * 3, W, H, 3 * W, color=True)
        np.testing.assert_array_equal(bgr, BLOCKS)
        m.close()
    ok, jpeg = cv2.imencode(".jpg", BLOCKS, [cv2.IMWRITE_JPEG_QUALITY, 95])
    gray, bgr = decode(BY_FOURCC["MJPG"], in_mmap(jpeg.tobytes()), len(jpeg), W, H, 0, True)
    # JPEG's own chroma subsampling blurs the blocks' edges; grey would be ~40 levels off
    assert np.abs(bgr.astype(int) - BLOCKS).mean() < 10
    assert np.abs(gray.astype(int) - cv2.cvtColor(BLOCKS, cv2.COLOR_BGR2GRAY)).mean() < 4
    data, bpl = layout("GREY", 0)
    assert decode(BY_FOURCC["GREY"], in_mmap(data), len(data), W, H, bpl, color=True)[1] is None


def test_a_frame_too_short_for_its_colour_is_reported():
    data, bpl = colour_layout("NV12", 0)
    with pytest.raises(FrameDecodeError, match="short frame"):
        decode(BY_FOURCC["NV12"], in_mmap(data), W * H + 10, W, H, bpl, color=True)


@pytest.mark.parametrize(
    ("overrides", "color"),
    [
        ({"tracking.profile": "default"}, True),  # mesh + blazeface
        ({"tracking.profile": "seed"}, False),  # dlib + LBP: grey only, no conversion
        ({"tracking.profile": "seed", "tracking.landmarks": "mesh"}, True),
        ({"tracking.profile": "default", "tracking.landmarks": "dlib"}, False),
        ({"tracking.landmarks": "dlib", "tracking.detector": "blazeface"}, True),
    ],
)
def test_the_camera_converts_to_colour_only_for_the_parts_that_read_it(overrides, color):
    from device.service import config
    from device.v4l2.settings import capture_settings

    cfg = config.load(None, overrides)
    assert capture_settings(cfg.camera, cfg.tracking.wants_color).color is color
