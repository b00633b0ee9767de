"""The web console: routes on the service's HTTP server (docs/web-console.md).

    GET  /                      the page (static/index.html); /?token=T sets the cookie
    GET  /static/NAME           the page's script and style (a fixed list: no file system)
    GET  /camera.mjpg           camera view: face box, landmarks, head-pose axes (MJPEG)
    GET  /camera.jpg            its newest frame
    GET  /api/status            the service's snapshot (JSON)
    GET  /api/events            Server-Sent Events: `sample` (weights, angles) at web.events_hz,
                                `status` once a second
    GET  /api/health            200 {"health": "ok"} or 503 with the reason
    GET  /api/calibration       the calibration in use (per-shape ranges) or the defaults
    POST /api/calibrate         start a take (the hardware button's); 202, or 409 if running
    POST /api/calibration/reset back to the profile's defaults (the saved file is kept aside)

The tracking loop only hands over references (a frame hook); drawing, JPEG encoding and JSON
happen on each client's thread, and a slow client skips frames.
"""

from __future__ import annotations

import json
import logging
import time
from functools import partial
from importlib import resources
from pathlib import Path
from typing import Any, Protocol

from device.core.frame import Frame
from device.outputs.sample import ROTATIONS, Sample
from device.tracking.pipeline import TrackResult
from device.web import overlay
from device.web.http_server import HttpError, HttpServer, MjpegStream, Request
from device.web.security import Guard, is_loopback, load_or_create_token, token_cookie
from device.web.settings import HttpSettings, WebSettings
from device.web.token import console_url

log = logging.getLogger("facear.web")

STATIC_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".svg": "image/svg+xml",
}
PAGE_HEADERS = {
    "X-Content-Type-Options": "nosniff",
    "X-Frame-Options": "DENY",
    "Referrer-Policy": "no-referrer",
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data:; "
    "frame-ancestors 'none'; form-action 'self'; base-uri 'none'",
}
STATUS_EVERY_S = 1.0
KEEPALIVE_S = 10.0


def load_static() -> dict[str, tuple[bytes, str]]:
    """The page's files, read once: name -> (bytes, content type). Requests can only name
    these: there is no path to traverse."""
    files: dict[str, tuple[bytes, str]] = {}
    for entry in resources.files(__package__).joinpath("static").iterdir():
        suffix = "." + entry.name.rpartition(".")[2]
        if entry.is_file() and suffix in STATIC_TYPES:
            files[entry.name] = (entry.read_bytes(), STATIC_TYPES[suffix])
    return files


def needs_token(web: WebSettings, http: HttpSettings) -> bool:
    return web.token == "always" or not is_loopback(http.host)


class Snapshot(Protocol):
    def to_json(self) -> dict[str, Any]: ...


class ConsoleService(Protocol):
    """What the console needs of the service (device.service.service.Service)."""

    @property
    def state_dir(self) -> Path | None:
        """Where the token is kept (None: not saved)."""

    def snapshot(self) -> Snapshot: ...

    def calibration_progress(self) -> dict[str, Any]: ...

    def calibration_doc(self) -> dict[str, Any]: ...

    def request_calibration(self, source: str) -> bool: ...

    def reset_calibration(self, source: str) -> tuple[bool, str]: ...


class WebConsole:
    def __init__(
        self,
        service: ConsoleService,
        server: HttpServer,
        w: WebSettings,
        http: HttpSettings,
        face_stream: str | None = None,
    ) -> None:
        self.service = service
        self.server = server
        self.face_stream = face_stream  # the renderer's MJPEG path, when it runs
        self.token_path: Path | None = None
        token = None
        if needs_token(w, http):
            token, self.token_path = load_or_create_token(service.state_dir)
        self.guard = Guard.build(token, w.allowed_hosts)
        self.interval = 1.0 / w.events_hz
        self.camera = MjpegStream(
            quality=75,
            max_fps=w.camera_fps,
            prepare=partial(overlay.draw, max_width=w.camera_width),
        )
        self.static = load_static()
        self._sample: Sample | None = None
        self._url: str | None = None
        self._status: tuple[float, dict[str, Any]] | None = None
        self.event_clients = 0
        self.events_sent = 0
        self._register(server)

    @property
    def token(self) -> str | None:
        return self.guard.token

    def url(self, with_token: bool = True) -> str:
        """The address a browser elsewhere uses (worked out once: it may look up the
        machine's own address)."""
        if self._url is None or not self._url.endswith(f":{self.server.port}/"):
            self._url = console_url(self.server.host, self.server.port)
        return self._url + (f"?token={self.token}" if with_token and self.token else "")

    def _register(self, server: HttpServer) -> None:
        server.add_check(self.guard.check)
        server.route("/", self.page)
        server.route("/favicon.ico", self.favicon)
        server.route("/static/", self.static_file, prefix=True)
        server.route("/camera.mjpg", self.camera.handle)
        server.route("/camera.jpg", self.camera.handle_snapshot)
        server.route("/api/status", self.api_status)
        server.route("/api/events", self.api_events)
        server.route("/api/health", self.api_health)
        server.route("/api/calibration", self.api_calibration)
        server.route("/api/calibrate", self.api_calibrate, methods=("POST",))
        server.route("/api/calibration/reset", self.api_reset, methods=("POST",))

    # -- the tracking loop's side: references only --------------------------------------

    def frame_hook(self, frame: Frame, result: TrackResult, sample: Sample) -> None:
        self._sample = sample
        obs = result.observation
        self.camera.publish(
            overlay.CameraView(
                frame.gray if frame.color is None else frame.color,
                obs.box if obs is not None else None,
                obs.landmarks if obs is not None else None,
                result.rotation,
            )
        )

    # -- the page -----------------------------------------------------------------------

    def page(self, req: Request) -> None:
        token = req.query.get("token")
        if token is not None and self.token is not None:
            if not self.guard.valid(token):
                raise HttpError(403, "wrong token: run `facear web-token` for the right address")
            # the cookie carries it from now on; the redirect takes it out of the address bar
            req.send(303, "", headers={"Location": "/", "Set-Cookie": token_cookie(token)})
            return
        body, ctype = self.static["index.html"]
        req.send(200, body, ctype, PAGE_HEADERS)

    def favicon(self, req: Request) -> None:
        body, ctype = self.static["favicon.svg"]
        req.send(200, body, ctype, PAGE_HEADERS)

    def static_file(self, req: Request) -> None:
        name = req.path[len("/static/") :]
        if name not in self.static:
            raise HttpError(404)
        body, ctype = self.static[name]
        req.send(200, body, ctype, PAGE_HEADERS)

    # -- the API ------------------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        """The service's snapshot plus the console's own counters, shared by every client
        for half a second (it walks every part of the service)."""
        now = time.monotonic()
        cached = self._status
        if cached is not None and now - cached[0] < 0.5:
            return cached[1]
        doc = self.service.snapshot().to_json()
        doc["web"] |= {  # the service's entry has enabled, error, url
            "token_required": self.token is not None,
            "face_stream": self.face_stream,
            "event_clients": self.event_clients,
            "events_sent": self.events_sent,
            "camera_view": {
                "clients": self.camera.clients,
                "sent": self.camera.sent,
                "dropped": self.camera.dropped,
            },
        }
        self._status = (now, doc)
        return doc

    def api_status(self, req: Request) -> None:
        req.send_json(self.status())

    def api_health(self, req: Request) -> None:
        snap = self.status()
        ok = snap["health"] == "ok" and snap["state"] == "running"
        req.send_json({"health": snap["health"], "state": snap["state"]}, 200 if ok else 503)

    def api_calibration(self, req: Request) -> None:
        req.send_json(self.service.calibration_doc())

    def api_calibrate(self, req: Request) -> None:
        _json_body(req)
        accepted = self.service.request_calibration("web")
        cal = self.service.snapshot().to_json()["calibration"]
        req.send_json({"accepted": accepted, "calibration": cal}, 202 if accepted else 409)

    def api_reset(self, req: Request) -> None:
        _json_body(req)
        done, message = self.service.reset_calibration("web")
        req.send_json({"reset": done, "message": message}, 200 if done else 409)

    def api_events(self, req: Request) -> None:
        out = req.start_stream("text/event-stream", {"X-Accel-Buffering": "no"})
        req.connection.settimeout(req.server.client_timeout)
        self.event_clients += 1
        last: Sample | None = None
        next_status = last_write = 0.0
        try:
            out.write(b"retry: 2000\n\n")
            while not req.stopping:
                now = time.monotonic()
                chunks = []
                if now >= next_status:
                    chunks.append(_event("status", self.status()))
                    next_status = now + STATUS_EVERY_S
                sample = self._sample
                if sample is not None and sample is not last:
                    chunks.append(_event("sample", self.sample_doc(sample)))
                    last = sample
                if not chunks and now - last_write > KEEPALIVE_S:
                    chunks.append(b": keepalive\n\n")
                if chunks:
                    out.write(b"".join(chunks))
                    out.flush()
                    self.events_sent += len(chunks)
                    last_write = now
                time.sleep(self.interval)
        except (TimeoutError, BrokenPipeError, ConnectionResetError, OSError):
            pass
        finally:
            self.event_clients -= 1

    def sample_doc(self, sample: Sample) -> dict[str, Any]:
        rot = sample.rotation
        cal = self.service.calibration_progress()
        return {
            "seq": sample.seq,
            "t": round(sample.t, 3),
            "face": sample.face,
            "weights": {k: round(v, 3) for k, v in sample.weights.items()},
            "rotation": {n: round(a, 2) for n, a in zip(ROTATIONS, rot, strict=True)}
            if rot is not None
            else None,
            "calibration": cal,
        }


def _event(name: str, doc: Any) -> bytes:
    return f"event: {name}\ndata: {json.dumps(doc, separators=(',', ':'))}\n\n".encode()


def _json_body(req: Request) -> dict[str, Any]:
    """The POST body: empty or a JSON object (what the page and scripts send)."""
    return parse_json_body(req.body(64 * 1024))


def parse_json_body(raw: bytes) -> dict[str, Any]:
    """Empty (or blank) -> {}; a JSON object -> it; anything else -> HttpError 400."""
    if not raw.strip():
        return {}
    try:
        doc = json.loads(raw)
    except (ValueError, UnicodeDecodeError):
        raise HttpError(400, "the body must be JSON (or empty)") from None
    except RecursionError:
        raise HttpError(400, "the body's JSON is nested too deeply") from None
    if not isinstance(doc, dict):
        raise HttpError(400, "the body must be a JSON object")
    return doc
