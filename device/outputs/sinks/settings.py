"""The [render] config section: the offscreen renderer and where its frames go."""

from dataclasses import dataclass
from typing import Any, ClassVar

from device.config import ConfigError, Section, key

SINK_NAMES = ("file", "video", "framebuffer", "mjpeg", "v4l2")
BACKEND_CHOICES = ("auto", "egl", "osmesa")
ANTIALIAS = ("auto", "msaa", "fxaa", "none")
V4L2_FORMATS = ("auto", "YUYV", "RGB24", "BGR24", "XBGR32", "RGB565")


def parse_size(value: Any, key: str = "--size") -> tuple[int, int]:
    """'640x480' -> (640, 480)."""
    if isinstance(value, str):
        w, sep, h = value.lower().partition("x")
        if sep and w.strip().isdigit() and h.strip().isdigit():
            size = (int(w), int(h))
            if 16 <= size[0] <= 8192 and 16 <= size[1] <= 8192:
                return size
    raise ConfigError(key, value, "WIDTHxHEIGHT, each 16 .. 8192 (e.g. 640x480)")


def _check_size(value: Any, key: str) -> str:
    parse_size(value, key)
    return str(value).lower().replace(" ", "")


def _check_sinks(value: Any, key: str) -> list[str]:
    if not isinstance(value, list) or any(v not in SINK_NAMES for v in value):
        raise ConfigError(key, value, "a list of " + ", ".join(repr(s) for s in SINK_NAMES))
    if len(set(value)) != len(value):
        raise ConfigError(key, value, "each sink at most once")
    return list(value)


def _check_name_map(value: Any, key: str) -> list[str]:
    if isinstance(value, dict):
        value = [f"{k}={v}" for k, v in value.items()]
    if not isinstance(value, list) or any(
        not isinstance(v, str)
        or "=" not in v
        or not v.split("=", 1)[0].strip()
        or not v.split("=", 1)[1].strip()
        for v in value
    ):
        raise ConfigError(key, value, 'a list of "RIGNAME=arkitName" strings (or a table)')
    return list(value)


def _check_stream_path(value: Any, key: str) -> str:
    if not isinstance(value, str) or not value.startswith("/") or " " in value:
        raise ConfigError(key, value, "a URL path starting with /")
    return value


@dataclass(frozen=True)
class RenderSettings(Section):
    NAME: ClassVar[str] = "render"
    DOC: ClassVar[str] = (
        "The offscreen face renderer (EGL, or OSMesa) and its sinks. It renders the newest\n"
        "weights at its own rate; a slow sink drops frames instead of stalling the pipeline."
    )

    rig: str = key(
        "builtin",
        "'builtin', a folder of OBJ files (neutral.obj + one per target)\n"
        "or a .gltf/.glb file with morph targets",
    )
    name_map: list[str] = key(
        [],
        'target names the rig uses -> ARKit names: ["Blink_L=eyeBlinkLeft"]',
        check=_check_name_map,
    )
    size: str = key("640x480", "frame size WIDTHxHEIGHT", check=_check_size)
    fps: float = key(30.0, "frames per second the renderer aims for", minimum=0.5, maximum=240.0)
    process: bool = key(
        True,
        "render in a child process: moderngl holds Python's lock while\n"
        "Mesa draws, which would stall the tracker (false = a thread, as before)",
    )
    backend: str = key("auto", "OpenGL context: auto = EGL, else OSMesa", choices=BACKEND_CHOICES)
    antialias: str = key(
        "auto",
        "edge smoothing: msaa, fxaa (a cheap post pass) or none;\n"
        "auto = msaa on a GPU, fxaa on a software renderer (llvmpipe)",
        choices=ANTIALIAS,
    )
    samples: int = key(4, "MSAA samples", minimum=2, maximum=16)
    sinks: list[str] = key(
        [],
        "where frames go, any of: " + ", ".join(SINK_NAMES) + "\n([] = the renderer is off)",
        check=_check_sinks,
    )
    file: str = key(
        "/run/facear/face.png",
        "file sink: image path (.png/.jpg); with {n} in it\n"
        "one file per frame, else the file is replaced by each frame",
    )
    video: str = key("face.mkv", "video sink: .avi/.mkv (MJPEG) or .mp4/.mov (MPEG-4)")
    framebuffer: str = key("/dev/fb0", "framebuffer sink: the /dev/fbN device")
    v4l2_device: str = key("/dev/video10", "V4L2 sink: the output node (v4l2loopback's)")
    v4l2_format: str = key("auto", "V4L2 sink pixel format", choices=V4L2_FORMATS)
    jpeg_quality: int = key(85, "JPEG quality of the stream and .jpg files", minimum=1, maximum=100)
    stream_path: str = key(
        "/stream.mjpg",
        "MJPEG sink: its path on the HTTP server ([http])\n"
        "(/frame.jpg serves the newest frame as one JPEG)",
        check=_check_stream_path,
    )
