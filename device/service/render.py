"""The render thread: the renderer and its sinks, fed from a frame hook."""

from __future__ import annotations

from typing import Any

from device.outputs.sample import Sample
from device.outputs.sinks import build_render_loop, build_sinks
from device.service.config import Config
from device.web.http_server import HttpServer


class Render:
    """The renderer and its sinks, fed from a frame hook, never blocking the loop. The mjpeg
    sink's routes go on the service's HTTP server. (build_render_loop defers GL itself.)"""

    def __init__(self, cfg: Config, server: HttpServer | None, names: list[str]) -> None:
        self.server = server if "mjpeg" in names else None
        self.sinks = build_sinks(cfg.render, self.server, names)
        self.loop = build_render_loop(cfg.render, self.sinks, cfg.service.background_nice)
        self.stream_path = cfg.render.stream_path

    def start(self) -> None:
        try:
            self.loop.start()
        except RuntimeError:
            self.loop.stop(1.0)
            raise

    def show_overlay(self, image: Any) -> None:
        """An image (the console's QR code) in a corner of the sinks that show one."""
        for sink in self.sinks:
            if hasattr(sink, "overlay"):
                sink.overlay = image

    def submit(self, sample: Sample) -> None:
        self.loop.submit(sample.weights, sample.rotation)

    def stop(self) -> None:
        self.loop.stop(1.0)

    def stats(self) -> dict[str, Any]:
        st: dict[str, Any] = self.loop.stats()
        if self.server is not None:
            st["url"] = self.server.url(self.stream_path)
        return st


def render_sinks(cfg: Config) -> list[str]:
    """render.sinks, plus the mjpeg sink when the web console shows the rendered face."""
    names = list(cfg.render.sinks)
    web = cfg.web
    if web.enabled and web.face_stream and "mjpeg" not in names:
        names.append("mjpeg")
    return names
