"""The [camera] config section: which V4L2 node and what to ask of it."""

from dataclasses import dataclass
from typing import Any, ClassVar

from device.config import ConfigError, Section, key
from device.v4l2.camera import CaptureSettings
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


@dataclass(frozen=True)
class CameraSettings(Section):
    NAME: ClassVar[str] = "camera"
    DOC: ClassVar[str] = "The V4L2 camera (`facear cameras` lists what each node offers)."

    device: str = key("/dev/video0", "V4L2 capture node")
    width: int = key(
        640, "frame width to ask for (the nearest offered size is used)", minimum=16, maximum=8192
    )
    height: int = key(480, "frame height to ask for", minimum=16, maximum=8192)
    fps: float = key(
        30.0,
        "frame rate to ask for (the nearest offered rate is used)",
        minimum=0.1,
        maximum=1000.0,
    )
    pixel_format: str = key(
        "auto",
        "fourcc to insist on, or auto (GREY, YUYV ... MJPEG)",
        choices=("auto", *(f.fourcc.strip() for f in PIXEL_FORMATS)),
    )
    buffers: int = key(
        4, "mmap buffers: fewer = lower latency, more = fewer dropped frames", minimum=2, maximum=32
    )
    timeout_s: float = key(
        5.0,
        "no frame for this long = camera lost (reopened with backoff)",
        minimum=0.1,
        maximum=600.0,
    )
    horizontal_fov: float = key(
        0.0,
        "the lens's field of view across the frame, in degrees: the\n"
        "head pose is then against the camera's axis anywhere in the frame (0 = not known:\n"
        "the mesh's against the line of sight to the face, dlib's for a 53-degree lens)",
        check=_check_fov,
    )
    controls: list[str] = key(
        [],
        'controls set on open, as "name=value": exposure, gain,\n'
        "brightness, focus, ... or any key `facear cameras --controls` shows",
        check=_check_controls,
    )


def capture_settings(camera: CameraSettings, color: bool) -> CaptureSettings:
    """What to ask of the camera, from its section; `color`: the pipeline reads colour
    (TrackingSettings.wants_color)."""
    return CaptureSettings(
        width=camera.width,
        height=camera.height,
        fps=camera.fps,
        pixel_format=camera.pixel_format,
        buffers=camera.buffers,
        timeout_s=camera.timeout_s,
        controls=parse_controls(camera.controls),
        color=color,
    )
