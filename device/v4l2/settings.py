"""The [camera] config section: which V4L2 node and what to ask of it."""

from typing import Any

from device.config import Key, section
from device.core.errors import ConfigError
from device.v4l2.formats import PIXEL_FORMATS


def _check_controls(value: Any, key: str) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ConfigError(key, value, 'a list of "name=value" strings')
    for item in value:
        name, sep, number = item.partition("=")
        if not sep or not name.strip() or not _is_int(number):
            raise ConfigError(key, item, '"name=value" with an integer value, e.g. "gain=4"')
    return value


def _check_fov(value: Any, key: str) -> float:
    """0 (not known) or a field of view a camera can have, in degrees."""
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    if not ok or not (value == 0 or FOV_RANGE[0] <= value <= FOV_RANGE[1]):
        raise ConfigError(
            key, value, f"0 (not known) or degrees in [{FOV_RANGE[0]}, {FOV_RANGE[1]}]"
        )
    return float(value)


FOV_RANGE = (20, 170)  # narrower is a telephoto no face rig uses; 180 is no pinhole


def _is_int(text: str) -> bool:
    try:
        int(text.strip(), 0)
    except ValueError:
        return False
    return True


def parse_controls(items: list[str]) -> dict[str, int]:
    """["gain=4", "exposure = 0x20"] -> {"gain": 4, "exposure": 32}."""
    return {n.strip(): int(v.strip(), 0) for n, _, v in (i.partition("=") for i in items)}


section(
    "camera",
    "The V4L2 camera (`facear cameras` lists what each node offers).",
    (
        Key("device", "/dev/video0", "V4L2 capture node"),
        Key("width", 640, "frame width to ask for (the nearest offered size is used)",
            minimum=16, maximum=8192),
        Key("height", 480, "frame height to ask for", minimum=16, maximum=8192),
        Key("fps", 30.0, "frame rate to ask for (the nearest offered rate is used)",
            minimum=0.1, maximum=1000.0),
        Key("pixel_format", "auto", "fourcc to insist on, or auto (GREY, YUYV ... MJPEG)",
            choices=("auto", *(f.fourcc.strip() for f in PIXEL_FORMATS))),
        Key("buffers", 4, "mmap buffers: fewer = lower latency, more = fewer dropped frames",
            minimum=2, maximum=32),
        Key("timeout_s", 5.0, "no frame for this long = camera lost (reopened with backoff)",
            minimum=0.1, maximum=600.0),
        Key("horizontal_fov", 0.0, "the lens's field of view across the frame, in degrees: the\n"
            "head pose is then against the camera's axis anywhere in the frame (0 = not known:\n"
            "the mesh's against the line of sight to the face, dlib's for a 53-degree lens)",
            check=_check_fov),
        Key("controls", [], 'controls set on open, as "name=value": exposure, gain,\n'
            "brightness, focus, ... or any key `facear cameras --controls` shows",
            check=_check_controls),
    ),
)  # fmt: skip


def capture_settings(cfg) -> "CaptureSettings":  # noqa: F821 - imported below, kept lazy
    """CaptureSettings from a validated config's [camera] section."""
    from device.tracking.settings import wants_color  # noqa: PLC0415 - that module imports this one
    from device.v4l2.camera import CaptureSettings  # noqa: PLC0415

    c = cfg["camera"]
    return CaptureSettings(
        width=c["width"],
        height=c["height"],
        fps=c["fps"],
        pixel_format=c["pixel_format"],
        buffers=c["buffers"],
        timeout_s=c["timeout_s"],
        controls=parse_controls(c["controls"]),
        color=wants_color(cfg["tracking"]),
    )
