"""[web]: the web console's settings (it is served by the [http] server)."""

from typing import Any

from device.config import Key, section
from device.core.errors import ConfigError

TOKEN_POLICIES = ("auto", "always")


def _check_hosts(value: Any, key: str) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(h, str) and h for h in value):
        raise ConfigError(key, value, 'a list of host names, e.g. ["facear.lan"]')
    return value


section(
    "web",
    "The web console: camera view with landmarks, the rendered face, live weights, health and\n"
    "calibration from a browser, on the [http] server (docs/web-console.md). Off by default;\n"
    "`facear run --web HOST:PORT` turns it on. Bound to anything but 127.0.0.1 it needs the\n"
    "token that `facear web-token` shows.",
    (
        Key("enabled", False, "serve the console on [http] host:port"),
        Key("token", "auto", "auto = a token is required unless [http] host is loopback;\n"
            "always = required everywhere", choices=TOKEN_POLICIES),
        Key("allowed_hosts", [], "host names the browser may use besides IP addresses,\n"
            "localhost and this machine's name (DNS-rebinding check)", check=_check_hosts),
        Key("events_hz", 15.0, "weight updates per second to each open page",
            minimum=10.0, maximum=60.0),
        Key("camera_fps", 15.0, "most frames per second of the camera view",
            minimum=1.0, maximum=60.0),
        Key("camera_width", 640, "camera view width (scaled down to it)",
            minimum=160, maximum=1920),
        Key("face_stream", True, "add the renderer's mjpeg sink to render.sinks when the\n"
            "console is on (the rendered face beside the camera view)"),
        Key("qr_on_display", True, "draw the console's address (and token) as a QR code on\n"
            "the framebuffer sink's display"),
    ),
)  # fmt: skip
