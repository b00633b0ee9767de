"""File, video, MJPEG and V4L2 output sinks (the V4L2 device itself: the VM checks)."""

import errno

import cv2
import numpy as np
import pytest

from device.config import ConfigError
from device.core.errors import InputError
from device.outputs.sinks import MjpegSink, build_sinks
from device.outputs.sinks.files import FileSink, VideoSink
from device.outputs.sinks.v4l2out import OutputFormat, V4L2OutputSink, convert
from device.service import config


def frame(w=64, h=48, value=(200, 100, 50)):
    f = np.zeros((h, w, 3), np.uint8)
    f[:] = value
    f[: h // 2, : w // 2] = (10, 220, 30)
    return f


def test_file_sink_replaces_one_file_atomically(tmp_path):
    sink = FileSink(str(tmp_path / "face.png"))
    sink.write(frame(), 1)
    sink.write(frame(value=(0, 0, 255)), 2)
    img = cv2.imread(str(tmp_path / "face.png"))[:, :, ::-1]
    assert tuple(img[-1, -1]) == (0, 0, 255)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["face.png"]  # no temp files left


def test_file_sink_sequence_and_jpeg(tmp_path):
    sink = FileSink(str(tmp_path / "f-{n:03d}.jpg"), jpeg_quality=95)
    for i in range(3):
        sink.write(frame(), i)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f-000.jpg", "f-001.jpg", "f-002.jpg"]
    img = cv2.imread(str(tmp_path / "f-001.jpg"))[:, :, ::-1].astype(int)
    assert np.abs(img[-1, -1] - (200, 100, 50)).max() < 8
    with pytest.raises(ValueError):
        FileSink(str(tmp_path / "x.gif"))
    with pytest.raises(FileNotFoundError):
        FileSink(str(tmp_path / "no" / "x.png"))


def test_video_sink(tmp_path):
    path = tmp_path / "face.avi"
    sink = VideoSink(str(path), fps=10)
    for _ in range(5):
        sink.write(frame(), 0)
    sink.write(frame(32, 24), 0)  # another size is scaled
    sink.close()
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 6
    with pytest.raises(ValueError):
        VideoSink(str(tmp_path / "x.gif"))


def test_yuyv_conversion_round_trips():
    img = frame(64, 48)
    fmt = OutputFormat(64, 48, "YUYV", 128, 64 * 48 * 2)
    data = convert(img, fmt)
    assert len(data) == 64 * 48 * 2
    yuyv = np.frombuffer(data, np.uint8).reshape(48, 64, 2)
    back = cv2.cvtColor(yuyv, cv2.COLOR_YUV2RGB_YUY2).astype(int)
    assert np.abs(back - img.astype(int))[2:-2, 2:-2].max() < 12


def test_other_output_formats_and_padding():
    img = frame(4, 2)
    rgb = convert(img, OutputFormat(4, 2, "RGB3", 16, 0))
    assert len(rgb) == 32 and rgb[:3] == bytes([10, 220, 30]) and rgb[12:16] == b"\0" * 4
    bgr = convert(img, OutputFormat(4, 2, "BGR3", 12, 0))
    assert bgr[:3] == bytes([30, 220, 10])
    x = convert(img, OutputFormat(4, 2, "XR24", 16, 0))
    assert x[:4] == bytes([30, 220, 10, 255])
    p = convert(img, OutputFormat(4, 2, "RGBP", 8, 0))
    assert int.from_bytes(p[:2], "little") == ((10 >> 3) << 11) | ((220 >> 2) << 5) | (30 >> 3)


def test_v4l2_sink_refuses_what_is_not_a_video_output(tmp_path):
    (tmp_path / "not-a-device").write_bytes(b"")
    with pytest.raises(OSError) as e:
        V4L2OutputSink(str(tmp_path / "not-a-device"))
    assert e.value.errno in (errno.ENOTTY, errno.EINVAL)
    with pytest.raises(FileNotFoundError):
        V4L2OutputSink(str(tmp_path / "video99"))


def test_build_sinks_from_config(tmp_path):
    cfg = config.load(
        None,
        {
            "render.sinks": ["file", "video"],
            "render.file": str(tmp_path / "f.png"),
            "render.video": str(tmp_path / "v.avi"),
        },
    )
    sinks = build_sinks(cfg.render)
    assert [s.name for s in sinks] == [f"file:{tmp_path / 'f.png'}", f"video:{tmp_path / 'v.avi'}"]
    for s in sinks:
        s.close()
    with pytest.raises(ConfigError):
        config.load(None, {"render.sinks": ["hologram"]})
    with pytest.raises(ConfigError):
        config.load(None, {"render.size": "big"})
    cfg = config.load(None, {"render.sinks": ["mjpeg"]})
    with pytest.raises(ConfigError, match="HTTP server"):
        build_sinks(cfg.render)
    cfg = config.load(
        None, {"render.sinks": ["framebuffer"], "render.framebuffer": str(tmp_path / "fb9")}
    )
    with pytest.raises(InputError, match="fb9"):
        build_sinks(cfg.render)


def test_mjpeg_sink_publishes():
    from device.web.http_server import MjpegStream

    stream = MjpegStream()
    sink = MjpegSink(stream)
    sink.write(frame(), 0)
    seq, data = stream.jpeg()
    assert seq == 1 and data[:2] == b"\xff\xd8"


def test_render_section_defaults_and_docs():
    text = config.default_toml()
    assert "[render]" in text and "[http]" in text
    cfg = config.load(None)
    assert cfg.render.sinks == [] and cfg.http.host == "127.0.0.1"
    assert cfg.render.rig == "builtin"
    cfg = config.load(None, {"render.name_map": ["Blink_L=eyeBlinkLeft"]})
    assert cfg.render.name_map == ["Blink_L=eyeBlinkLeft"]
