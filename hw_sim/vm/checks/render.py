"""Guest checks of the render sinks against real kernel drivers: the framebuffer sink on
bochs' /dev/fb0 and the V4L2 output sink on vivid's output node /dev/video1.

The frames are numpy test patterns (no OpenGL in the guest: the renderer itself is tested on
the host); tests/test_render_vm.py asserts on what these return.
"""

from typing import Any

from ..registry import guest_check

FB = "/dev/fb0"
OUTPUT = "/dev/video1"
WRITE_TRIES = 3000  # 60 s of writes 20 ms apart: only a guard against a driver that hangs


def _pattern(w: int, h: int):
    import numpy as np

    y, x = np.mgrid[0:h, 0:w]
    img = np.zeros((h, w, 3), np.uint8)
    img[..., 0] = (x * 255 // max(w - 1, 1)).astype(np.uint8)
    img[..., 1] = (y * 255 // max(h - 1, 1)).astype(np.uint8)
    img[..., 2] = np.where((x // 32 + y // 32) % 2 == 0, 200, 40).astype(np.uint8)
    return img


@guest_check("render_framebuffer", modules=("bochs",), timeout_s=150)
def framebuffer(ctx) -> dict:
    """Geometry from the ioctls; a full-size pattern written through mmap and read back from
    /dev/fb0; then a 4:3 frame scaled to the display with bars."""
    import numpy as np

    from device.outputs.sinks.framebuffer import FramebufferSink, read_back
    from hw_sim.vm.guestlib import wait_for

    wait_for(FB)
    sink = FramebufferSink(FB)
    geo = sink.geometry
    ctx.log(f"{FB}: {geo.describe()}")
    try:
        img = _pattern(geo.xres, geo.yres)
        sink.write(img)
        back = read_back(FB, geo)
        diff = np.abs(back.astype(int) - img.astype(int))
        small = np.zeros((300, 400, 3), np.uint8)
        small[:] = (250, 10, 10)
        sink.write(small)  # 4:3 into the display: scaled, centred, black bars
        scaled = read_back(FB, geo)
    finally:
        sink.close()
    red = (scaled[..., 0] > 200) & (scaled[..., 2] < 60)
    cols = np.flatnonzero(red[geo.yres // 2])
    rows = np.flatnonzero(red[:, geo.xres // 2])
    return {
        "id": geo.id,
        "xres": geo.xres,
        "yres": geo.yres,
        "bpp": geo.bits_per_pixel,
        "red": [geo.red.offset, geo.red.length],
        "green": [geo.green.offset, geo.green.length],
        "blue": [geo.blue.offset, geo.blue.length],
        "line_length": geo.line_length,
        "max_diff": int(diff.max()),
        "mean_diff": float(diff.mean()),
        "scaled_cols": [int(cols.min()), int(cols.max())] if len(cols) else None,
        "scaled_rows": [int(rows.min()), int(rows.max())] if len(rows) else None,
        "corner": scaled[2, 2].tolist(),
    }


def _dmesg_tail(n: int = 15) -> list[str]:
    import subprocess

    try:
        out = subprocess.run(["dmesg"], capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError) as e:
        return [f"dmesg: {e}"]
    return out.splitlines()[-n:]


@guest_check("render_v4l2_output", modules=("vivid",), timeout_s=300)
def v4l2_output(ctx) -> dict:
    """The V4L2 output sink on vivid's output node: format negotiation, then frames with the
    automatic choice, through mmap streaming and through write()."""
    import fcntl
    import time

    from device.outputs.sinks.v4l2out import V4L2OutputSink
    from device.v4l2 import abi
    from hw_sim.vm.guestlib import wait_for

    wait_for(OUTPUT)
    out: dict[str, dict[str, Any]] = {}
    for io in ("auto", "mmap", "write"):
        try:
            sink = V4L2OutputSink(OUTPUT, (640, 480), io=io)
        except OSError as e:
            out[io] = {"error": f"open: {e}", "dmesg": _dmesg_tail()}
            ctx.log(f"{io}: {e}")
            continue
        try:
            fmt = sink.format
            f = abi.v4l2_format()
            f.type = abi.V4L2_BUF_TYPE_VIDEO_OUTPUT
            fcntl.ioctl(sink.fd, abi.VIDIOC_G_FMT, f)
            cap = abi.v4l2_capability()
            fcntl.ioctl(sink.fd, abi.VIDIOC_QUERYCAP, cap)
            out[io] = {
                "driver": sink.driver,
                "card": sink.card,
                "fourcc": fmt.fourcc,
                "width": fmt.width,
                "height": fmt.height,
                "bytesperline": fmt.bytesperline,
                "sizeimage": fmt.sizeimage,
                "field": f.fmt.pix.field,
                "caps": hex(cap.capabilities),
                "device_caps": hex(cap.device_caps),
                "use_write": sink.use_write,
            }
            frame = _pattern(320, 240)
            try:
                # until 8 frames are queued: the driver takes buffers back at its own pace, so
                # a count decides, not a wall time (the tries only guard against a hang)
                for _ in range(WRITE_TRIES):
                    sink.write(frame)
                    if sink.frames == 8:
                        break
                    time.sleep(0.02)
            except OSError as e:
                out[io]["error"] = f"write: {e}"
                out[io]["dmesg"] = _dmesg_tail()
            out[io]["frames"] = sink.frames
            out[io]["dropped"] = sink.dropped
            ctx.log(f"{io}: {out[io]}")
        finally:
            sink.close()
    return out
