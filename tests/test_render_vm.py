"""The render sinks against real drivers inside the qemu VM (hw_sim/vm/checks/render.py):
the framebuffer sink on bochs' /dev/fb0, the V4L2 output sink on vivid's output node."""

import pytest

pytestmark = pytest.mark.vm


def ok(vm, name: str) -> dict:
    r = vm.result(name)
    assert r.ok, r.describe()
    return r.value


def test_framebuffer_sink_on_dev_fb0(vm):
    v = ok(vm, "render_framebuffer")
    assert v["xres"] > 0 and v["yres"] > 0 and v["bpp"] in (16, 24, 32)
    if v["bpp"] == 32:  # bochs: XRGB8888
        assert (v["red"], v["green"], v["blue"]) == ([16, 8], [8, 8], [0, 8])
        assert v["max_diff"] == 0  # written through mmap, read back from the device exactly
    else:
        assert v["max_diff"] <= 8
    assert v["line_length"] >= v["xres"] * v["bpp"] // 8
    # a 400x300 frame on the display: scaled to its height, centred, black bars beside it
    h = v["yres"]
    w = round(400 * h / 300)
    if w > v["xres"]:  # a display narrower than 4:3 gets bars above and below
        w = v["xres"]
        h = round(300 * w / 400)
        assert v["scaled_cols"] == [0, v["xres"] - 1]
        assert abs(v["scaled_rows"][1] - v["scaled_rows"][0] + 1 - h) <= 2
    else:
        assert abs(v["scaled_cols"][1] - v["scaled_cols"][0] + 1 - w) <= 2
        assert abs(v["scaled_cols"][0] - (v["xres"] - w) // 2) <= 2
        assert v["scaled_rows"] == [0, v["yres"] - 1]
    assert v["corner"] == [0, 0, 0] or v["scaled_cols"][0] == 0


def test_v4l2_output_sink_on_vivid(vm):
    v = ok(vm, "render_v4l2_output")
    for io in ("auto", "mmap"):
        m = v[io]
        assert "error" not in m, m
        assert m["driver"] == "vivid" and m["use_write"] is False
        assert m["fourcc"] in ("YUYV", "RGB3", "BGR3", "XR24", "RGBP")
        assert m["width"] > 0 and m["height"] > 0
        assert m["sizeimage"] >= m["bytesperline"] * m["height"]
        # 3 buffers: 8 frames queued (the check writes until then, however long the driver
        # takes) means the driver took at least 5 back (DQBUF)
        assert m["frames"] == 8, m
    # vivid (6.1) refuses write() on its interlaced S-Video output with EINVAL although it
    # reports V4L2_CAP_READWRITE: why "auto" streams; the write() path is v4l2loopback's
    w = v["write"]
    assert w.get("frames") == 8 or "Invalid argument" in w.get("error", ""), w
