"""The framebuffer sink against files laid out like framebuffers, and its ioctl structs
against <linux/fb.h>."""

import ctypes
import subprocess

import numpy as np
import pytest
from helpers import need_tool

from device.outputs.sinks.framebuffer import (
    FBIOGET_FSCREENINFO,
    FBIOGET_VSCREENINFO,
    RGB565,
    XRGB8888,
    Channel,
    FbFixScreeninfo,
    FbGeometry,
    FbVarScreeninfo,
    FramebufferSink,
    fit,
    pack_pixels,
    read_back,
)


def fake_fb(tmp_path, geo: FbGeometry):
    path = tmp_path / "fb0"
    path.write_bytes(b"\xee" * geo.map_size)
    return str(path)


def test_pack_rgb565_and_xrgb8888_exactly():
    px = np.array([[[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 255]]], np.uint8)
    g565 = FbGeometry(4, 1, **RGB565)
    packed = pack_pixels(px, g565).view("<u2")[0]
    assert packed.tolist() == [0xF800, 0x07E0, 0x001F, 0xFFFF]
    g32 = FbGeometry(4, 1, **XRGB8888)
    packed = pack_pixels(px, g32).view("<u4")[0]
    assert packed.tolist() == [0x00FF0000, 0x0000FF00, 0x000000FF, 0x00FFFFFF]
    # ARGB with an alpha field: opaque; BGR order (red at bit 0) from the bit-fields
    g = FbGeometry(
        4, 1, 32, red=Channel(0, 8), green=Channel(8, 8), blue=Channel(16, 8), transp=Channel(24, 8)
    )
    assert pack_pixels(px, g).view("<u4")[0].tolist() == [
        0xFF0000FF,
        0xFF00FF00,
        0xFFFF0000,
        0xFFFFFFFF,
    ]
    g24 = FbGeometry(4, 1, 24, red=Channel(16, 8), green=Channel(8, 8), blue=Channel(0, 8))
    assert pack_pixels(px, g24)[0, :3].tolist() == [0, 0, 255]  # B G R in memory
    with pytest.raises(ValueError):
        pack_pixels(px, FbGeometry(4, 1, 8, Channel(0, 3), Channel(3, 3), Channel(6, 2)))


@pytest.mark.parametrize("layout", ["rgb565", "xrgb8888"])
def test_sink_writes_the_visible_area_scaled_with_aspect(tmp_path, layout):
    fmt = RGB565 if layout == "rgb565" else XRGB8888
    bpp = fmt["bits_per_pixel"] // 8
    # a 200x100 display inside a 256-pixel-wide, double-height virtual buffer, panned down
    geo = FbGeometry(
        200,
        100,
        line_length=256 * bpp + 8,
        xres_virtual=256,
        yres_virtual=200,
        yoffset=100,
        xoffset=0,
        **fmt,
    )
    path = fake_fb(tmp_path, geo)
    frame = np.zeros((60, 80, 3), np.uint8)  # 4:3 into 2:1: bars left and right
    frame[:, :40] = (255, 0, 0)
    frame[:, 40:] = (0, 0, 255)
    sink = FramebufferSink(path, geometry=geo)
    try:
        sink.write(frame)
    finally:
        sink.close()
    raw = np.fromfile(path, np.uint8)
    # the first (hidden) page and the line padding are untouched
    assert (raw[: 100 * geo.stride] == 0xEE).all()
    img = read_back(path, geo)
    # scaled 60x80 -> 100x133, centred: x 33 .. 166
    assert (img[:, :30] == 0).all() and (img[:, 170:] == 0).all()
    assert img[50, 50, 0] > 240 and img[50, 50, 2] < 10
    assert img[50, 150, 2] > 240 and img[50, 150, 0] < 10
    pad = raw[100 * geo.stride :].reshape(100, geo.stride)[:, 200 * bpp : 256 * bpp]
    assert (pad == 0xEE).all()


def test_fit_keeps_the_aspect():
    img = np.full((480, 640, 3), 200, np.uint8)
    out = fit(img, 800, 480)
    assert out.shape == (480, 800, 3)
    cols = np.flatnonzero(out[240, :, 0] > 0)
    assert cols.min() == 80 and cols.max() == 719
    out = fit(img, 320, 480)
    rows = np.flatnonzero(out[:, 160, 0] > 0)
    assert rows.min() == 120 and rows.max() == 359


def test_rendered_face_on_both_layouts(tmp_path):
    from headless_render.procedural import builtin_face
    from headless_render.renderer import render_once

    face = render_once(builtin_face(), {"mouthSmileLeft": 1}, size=(160, 120), backend="egl")
    for fmt in (RGB565, XRGB8888):
        geo = FbGeometry(160, 120, **fmt)
        path = fake_fb(tmp_path, geo)
        sink = FramebufferSink(path, geometry=geo)
        sink.write(face)
        sink.close()
        back = read_back(path, geo).astype(int)
        tol = 9 if fmt is RGB565 else 1
        assert np.abs(back - face.astype(int)).max() <= tol


def test_missing_device_is_a_clear_error(tmp_path):
    with pytest.raises(OSError, match="no-fb"):
        FramebufferSink(str(tmp_path / "no-fb"))
    # a regular file is no framebuffer: the ioctl fails
    (tmp_path / "plain").write_bytes(b"\0" * 16)
    with pytest.raises(OSError):
        FramebufferSink(str(tmp_path / "plain"))


PROBE = r"""
#include <stdio.h>
#include <stddef.h>
#include <linux/fb.h>
int main(void) {
    printf("%zu %zu %zu %zu %zu %zu\n", sizeof(struct fb_var_screeninfo),
           sizeof(struct fb_fix_screeninfo), offsetof(struct fb_var_screeninfo, red),
           offsetof(struct fb_var_screeninfo, transp), offsetof(struct fb_fix_screeninfo,
           line_length), offsetof(struct fb_fix_screeninfo, smem_len));
    printf("%lu %lu\n", (unsigned long)FBIOGET_VSCREENINFO, (unsigned long)FBIOGET_FSCREENINFO);
    return 0;
}
"""


def test_structs_match_linux_fb_h(tmp_path):
    gcc = need_tool("gcc", "gcc linux-libc-dev")
    src = tmp_path / "fbprobe.c"
    src.write_text(PROBE)
    exe = tmp_path / "fbprobe"
    subprocess.run([gcc, "-o", str(exe), str(src)], check=True)
    lines = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split(
        "\n"
    )
    sizes = [int(v) for v in lines[0].split()]
    assert sizes == [
        ctypes.sizeof(FbVarScreeninfo),
        ctypes.sizeof(FbFixScreeninfo),
        FbVarScreeninfo.red.offset,
        FbVarScreeninfo.transp.offset,
        FbFixScreeninfo.line_length.offset,
        FbFixScreeninfo.smem_len.offset,
    ]
    assert [int(v) for v in lines[1].split()] == [FBIOGET_VSCREENINFO, FBIOGET_FSCREENINFO]


def test_geometry_from_the_structs():
    var, fix = FbVarScreeninfo(), FbFixScreeninfo()
    var.xres, var.yres, var.xres_virtual, var.yres_virtual = 1024, 768, 1024, 1536
    var.bits_per_pixel = 16
    var.red.offset, var.red.length = 11, 5
    var.green.offset, var.green.length = 5, 6
    var.blue.offset, var.blue.length = 0, 5
    fix.line_length, fix.smem_len, fix.id = 2048, 2048 * 1536, b"bochs-drmdrmfb"
    geo = FbGeometry.from_structs(var, fix)
    assert geo.red == Channel(11, 5) and geo.stride == 2048 and geo.map_size == 2048 * 1536
    assert "1024x768 16 bpp R5G6B5" in geo.describe()
    var.red.msb_right = 1
    with pytest.raises(ValueError, match="msb_right"):
        FbGeometry.from_structs(var, fix)


def test_console_qr_code_in_the_corner_decodes_to_its_address(tmp_path):
    import cv2

    from device.web.qr import image

    url = "http://192.168.1.23:8080/?token=abcdefghijklmnopqrstuvwx"
    geo = FbGeometry(480, 320, **XRGB8888)
    path = fake_fb(tmp_path, geo)
    sink = FramebufferSink(path, geometry=geo)
    sink.overlay = image(url, "http://192.168.1.23:8080/")
    try:
        sink.write(np.full((320, 480, 3), 90, np.uint8))
    finally:
        sink.close()
    shown = read_back(path, geo)
    h, w = sink.overlay.shape[:2]
    assert (shown[-8 - h : -8, -8 - w : -8] == sink.overlay).all()  # bottom-right, 8 px margin
    assert (shown[:50, :50] == 90).all()  # the face elsewhere
    text, _, _ = cv2.QRCodeDetector().detectAndDecode(shown[:, :, ::-1].copy())
    assert text == url
