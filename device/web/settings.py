"""[web]: the web console's settings (it is served by the [http] server)."""

from dataclasses import dataclass
from typing import Any, ClassVar

from device.config import ConfigError, Section, key

TOKEN_POLICIES = ("auto", "always")


def _check_hosts(value: Any, key: str) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(h, str) and h for h in value):
        raise ConfigError(key, value, 'a list of host names, e.g. ["facear.lan"]')
    return value


@dataclass(frozen=True)
class WebSettings(Section):
    NAME: ClassVar[str] = "web"
    DOC: ClassVar[str] = (
        "The web console: camera view with landmarks, the rendered face, live weights, health and\n"
        "calibration from a browser, on the [http] server (docs/web-console.md). Off by default;\n"
        "`facear run --web HOST:PORT` turns it on. Bound to anything but 127.0.0.1 it needs the\n"
        "token that `facear web-token` shows."
    )

    enabled: bool = key(False, "serve the console on [http] host:port")
    token: str = key(
        "auto",
        "auto = a token is required unless [http] host is loopback;\nalways = required everywhere",
        choices=TOKEN_POLICIES,
    )
    allowed_hosts: list[str] = key(
        [],
        "host names the browser may use besides IP addresses,\n"
        "localhost and this machine's name (DNS-rebinding check)",
        check=_check_hosts,
    )
    events_hz: float = key(
        15.0, "weight updates per second to each open page", minimum=10.0, maximum=60.0
    )
    camera_fps: float = key(
        15.0, "most frames per second of the camera view", minimum=1.0, maximum=60.0
    )
    camera_width: int = key(640, "camera view width (scaled down to it)", minimum=160, maximum=1920)
    face_stream: bool = key(
        True,
        "add the renderer's mjpeg sink to render.sinks when the\n"
        "console is on (the rendered face beside the camera view)",
    )
    qr_on_display: bool = key(
        True,
        "draw the console's address (and token) as a QR code on\nthe framebuffer sink's display",
    )


@dataclass(frozen=True)
class HttpSettings(Section):
    NAME: ClassVar[str] = "http"
    DOC: ClassVar[str] = (
        "The device's HTTP server: the rendered face's MJPEG stream, later the web console."
    )

    host: str = key(
        "127.0.0.1",
        "address to bind; 127.0.0.1 keeps it off the network\n"
        "(0.0.0.0 = every interface: only on a trusted network)",
    )
    port: int = key(8080, "TCP port", minimum=1, maximum=65535)
    request_timeout: float = key(
        10.0,
        "seconds a client has to send a whole request (head\n"
        "and body) from connecting or from the previous answer",
        minimum=0.5,
        maximum=300,
    )
