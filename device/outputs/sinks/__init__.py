"""Render sinks: where the offscreen renderer's frames go ([render] sinks).

Each sink has `name`, `write(frame, index)` (frame: (H, W, 3) uint8 RGB) and `close()`; the
render loop (headless_render.loop) runs each on its own thread behind a one-frame slot.

    file         PNG/JPEG files (one per frame with {n}, or one file replaced)
    video        a video file
    framebuffer  /dev/fbN, scaled to the display with the aspect kept
    mjpeg        multipart/x-mixed-replace on the HTTP server ([http]), /stream.mjpg
    v4l2         a V4L2 output node (v4l2loopback: the face as a webcam)
"""

from __future__ import annotations

from functools import partial
from typing import Any

from device.config import ConfigError
from device.core.errors import InputError
from device.outputs.sinks.files import FileSink, VideoSink
from device.outputs.sinks.framebuffer import FramebufferSink
from device.outputs.sinks.settings import SINK_NAMES, RenderSettings, parse_size
from device.outputs.sinks.v4l2out import V4L2OutputSink
from device.web.mjpeg import MjpegStream

__all__ = ["SINK_NAMES", "MjpegSink", "build_render_loop", "build_sinks", "parse_size"]


class MjpegSink:
    """Publishes frames to an MjpegStream served by the HTTP server."""

    def __init__(self, stream: Any, path: str = "/stream.mjpg") -> None:
        self.stream = stream
        self.name = f"mjpeg:{path}"

    def write(self, frame: Any, index: int = 0) -> None:
        self.stream.publish(frame)

    def wants_frames(self) -> bool:
        """Only while a client watches (or fetched /frame.jpg lately): rendering costs."""
        return bool(self.stream.watched)

    def close(self) -> None:
        pass


def add_stream_routes(server: Any, path: str = "/stream.mjpg", quality: int = 85) -> Any:
    """Register the MJPEG stream (and /frame.jpg) on `server`; returns the MjpegStream."""
    stream = MjpegStream(quality=quality)
    server.route(path, stream.handle)
    snap = "/frame.jpg"
    if snap != path:
        server.route(snap, stream.handle_snapshot)
    return stream


def build_sinks(r: RenderSettings, server: Any = None, names: list[str] | None = None) -> list[Any]:
    """The sinks `names` (default: render.sinks) of the [render] section. The mjpeg sink
    needs the HTTP server to add its routes to."""
    names = list(r.sinks if names is None else names)
    size = parse_size(r.size, "render.size")
    sinks: list[Any] = []
    try:
        for name in names:
            if name == "file":
                try:
                    sinks.append(FileSink(r.file, r.jpeg_quality))
                except (ValueError, FileNotFoundError) as e:
                    raise ConfigError(
                        "render.file", r.file, f"a writable image path ({e})"
                    ) from None
            elif name == "video":
                try:
                    sinks.append(VideoSink(r.video, r.fps))
                except ValueError as e:
                    raise ConfigError("render.video", r.video, str(e)) from None
            elif name == "framebuffer":
                try:
                    sinks.append(FramebufferSink(r.framebuffer))
                except (OSError, ValueError) as e:
                    raise InputError(f"render.framebuffer {r.framebuffer}: {e}") from None
            elif name == "v4l2":
                try:
                    sinks.append(V4L2OutputSink(r.v4l2_device, size, r.v4l2_format))
                except OSError as e:
                    raise InputError(f"render.v4l2_device {r.v4l2_device}: {e}") from None
            elif name == "mjpeg":
                if server is None:
                    raise ConfigError("render.sinks", names, "mjpeg only with the HTTP server")
                stream = add_stream_routes(server, r.stream_path, r.jpeg_quality)
                sinks.append(MjpegSink(stream, r.stream_path))
            else:
                raise ConfigError("render.sinks", name, "one of " + ", ".join(SINK_NAMES))
    except Exception:
        for s in sinks:
            s.close()
        raise
    return sinks


def build_render_loop(r: RenderSettings, sinks: list[Any], nice: int = 0) -> Any:
    """A headless_render.loop.RenderLoop for the [render] section's rig, size, rate and backend
    (not started). The service feeds it with loop.submit(result.weights, result.rotation)
    and lowers its priority by `nice`."""
    # the renderer's package only when rendering is configured
    from headless_render.loop import RenderLoop  # noqa: PLC0415
    from headless_render.names import parse_table  # noqa: PLC0415
    from headless_render.rig import load_rig  # noqa: PLC0415

    table = parse_table(r.name_map)
    return RenderLoop(
        partial(load_rig, r.rig, table),  # picklable: it may load in the render process
        sinks,
        parse_size(r.size),
        r.fps,
        r.backend,
        r.samples,
        r.antialias,
        nice=nice,
        process=r.process,
    )
