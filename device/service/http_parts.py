"""The service's HTTP side: the one HTTP server (console and face stream), the renderer
and the web console. A part that cannot start is logged and reported; tracking goes on."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from device.config import ConfigError
from device.core.errors import FaceARError
from device.core.frame import Frame
from device.outputs.sample import Sample
from device.service.config import Config
from device.service.render import Render, render_sinks
from device.service.status import WebStatus
from device.tracking.pipeline import TrackResult
from device.web.console import ConsoleService, WebConsole
from device.web.http_server import HttpServer, from_config
from device.web.qr import image
from device.web.security import write_address

log = logging.getLogger("facear.run")


class HttpParts:
    def __init__(self) -> None:
        self.render: Render | None = None
        self.render_error: str | None = None
        self.http: HttpServer | None = None
        self.http_error: str | None = None
        self.web: WebConsole | None = None

    def start(self, cfg: Config, service: ConsoleService) -> None:
        """The HTTP server when the console or the mjpeg sink needs it, the renderer, the
        console."""
        self.http_error = None
        names = render_sinks(cfg)
        needed = cfg.web.enabled or "mjpeg" in names
        server = from_config(cfg.http, cfg.service.background_nice) if needed else None
        self._start_render(cfg, server, names)
        if server is None:
            return
        if cfg.web.enabled:
            face = cfg.render.stream_path if self.render and "mjpeg" in names else None
            try:
                self.web = WebConsole(service, server, cfg.web, cfg.http, face)
            except (OSError, ValueError) as e:
                self.http_error = f"web console off: {e}"
                log.error("%s", self.http_error)
        try:
            self.http = server.start()
        except OSError as e:
            where = f"{server.host}:{server.requested_port}"
            self.http_error = f"http server on {where}: {e.strerror or e}"
            log.error("%s (web console and face stream off)", self.http_error)
            self.web = None
            return
        if self.render is not None and "mjpeg" in names:
            log.info("rendered face streamed at %s", server.url(cfg.render.stream_path))
        if self.web is not None:
            self._announce_console(cfg, self.web)

    def _announce_console(self, cfg: Config, web: WebConsole) -> None:
        if web.token is None:
            log.info("web console at %s (loopback only: no token needed)", web.url())
        else:
            where = f"saved in {web.token_path}" if web.token_path else "not saved: no state_dir"
            if web.token_path is not None:
                self._record_console_address(web.token_path.parent)
            log.info(
                "web console at %s (token %s; `facear web-token --qr` shows it)", web.url(), where
            )
        if self.render is not None and cfg.web.qr_on_display:
            self.render.show_overlay(image(web.url(), web.url(with_token=False)))

    def _record_console_address(self, folder: Path) -> None:
        """Where this service listens, for `facear web-token` (it may differ from the config:
        --web HOST:PORT)."""
        assert self.http is not None
        try:
            write_address(folder, self.http.host, self.http.port)
        except OSError as e:
            log.warning("web console address not recorded in %s: %s", folder, e)

    def _start_render(self, cfg: Config, server: HttpServer | None, names: list[str]) -> None:
        if not names:
            return
        try:
            render = Render(cfg, server, names)
            render.start()
        except (FaceARError, ConfigError, RuntimeError, OSError) as e:
            self.render_error = str(e)
            log.error("rendering off: %s", e)
            return
        self.render, self.render_error = render, None

    def stop(self) -> None:
        if self.render is not None:
            self.render.stop()
            self.render = None
        if self.http is not None:
            self.http.stop()
            self.http = None
        self.web = None

    # -- frame hooks (the processing thread) --

    def render_hook(self, _frame: Frame, _result: TrackResult, sample: Sample) -> None:
        if self.render is not None:
            self.render.submit(sample)

    def web_hook(self, frame: Frame, result: TrackResult, sample: Sample) -> None:
        if self.web is not None:
            self.web.frame_hook(frame, result, sample)

    # -- reporting --

    def render_status(self) -> Mapping[str, Any]:
        return self.render.stats() if self.render else {"error": self.render_error}

    def web_status(self, enabled: bool) -> WebStatus:
        return WebStatus(
            enabled=enabled,
            error=self.http_error,
            url=self.web.url(with_token=False) if self.web else None,
            http=self.http.stats() if self.http else None,
        )
