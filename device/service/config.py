"""The whole config: the [service] section, and every component's section composed into one
frozen Config (cfg.tracking.detector, cfg.serial.port, ...) with load(), the defaults and
the checks across keys. Only the service and the commands import this module; each
component takes its own section."""

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from device.config import (
    DEFAULT_PATH,
    DEFAULTS_SOURCE,
    ConfigError,
    Section,
    key,
    read_document,
)
from device.config import default_toml as _default_toml
from device.config import validate as validate_sections
from device.core.calibration import Calibration
from device.outputs.settings import OscSettings, SerialSettings
from device.outputs.sinks.settings import RenderSettings
from device.tracking.factory import build_pipeline
from device.tracking.pipeline import Pipeline
from device.tracking.settings import CalibrationSettings, TrackingSettings
from device.triggers import check_config as check_trigger_config
from device.triggers.settings import TriggerSettings
from device.v4l2.settings import CameraSettings
from device.web.settings import HttpSettings, WebSettings

__all__ = [
    "DEFAULT_PATH",
    "SECTIONS",
    "Config",
    "ServiceSettings",
    "changed_sections",
    "check_config",
    "default_toml",
    "load",
    "resolve_control_socket",
    "resolve_state_dir",
    "validate",
]


def _check_file_name(value: Any, key: str) -> str:
    if not isinstance(value, str) or not value or "/" in value or value in (".", ".."):
        raise ConfigError(key, value, "a file name (no folder: it lives in service.state_dir)")
    return value


@dataclass(frozen=True)
class ServiceSettings(Section):
    NAME: ClassVar[str] = "service"
    DOC: ClassVar[str] = (
        "`facear run` as the device's service: persistence, control socket, watchdog.\n"
        "See docs/service.md."
    )

    state_dir: str | None = key(
        None,
        "folder of the persisted calibration (default: $STATE_DIRECTORY,\n"
        "which systemd's StateDirectory= sets; neither = calibrations are not saved)",
        optional=True,
    )
    calibration_file: str = key(
        "calibration.json", "the calibration's file name in state_dir", check=_check_file_name
    )
    calibrate_at_start: str = key(
        "if_missing",
        "if_missing: with no calibration (persisted or\n"
        "--calibration), the first calibration.samples samples are a take; never: run on\n"
        "the profile's defaults until a trigger; always: a take at every start",
        choices=("if_missing", "never", "always"),
    )
    control_socket: str | None = key(
        None,
        "unix socket for `facear calibrate` (default:\n"
        "$RUNTIME_DIRECTORY/control.sock, from systemd's RuntimeDirectory=; neither = none)",
        optional=True,
    )
    wait_for_camera: bool = key(
        True,
        "a camera that cannot be opened at start is retried with\n"
        "backoff (a USB camera may enumerate after the service starts); false = exit 2",
    )
    camera_reopen_min_s: float = key(
        0.5, "first wait before re-opening a lost camera", minimum=0.05, maximum=60.0
    )
    camera_reopen_max_s: float = key(5.0, "the wait doubles up to this", minimum=0.1, maximum=600.0)
    stall_s: float = key(
        10.0,
        "a loop thread that makes no progress (and is in no known wait) for\n"
        "this long is hung: WATCHDOG=1 stops, systemd restarts the service (at least\n"
        "camera.timeout_s + 1 is used)",
        minimum=1.0,
        maximum=600.0,
    )
    start_watchdog_s: float = key(
        180.0,
        "while starting or reloading (models load, which can\n"
        "hold the interpreter for longer than WatchdogSec on a small board) the watchdog\n"
        "timeout is raised to this (sd_notify WATCHDOG_USEC=), then set back",
        minimum=1.0,
        maximum=3600.0,
    )
    background_nice: int = key(
        10,
        "nice value added to the renderer's and the HTTP server's\n"
        "threads (0..19): on a small board the tracking loop keeps its share of the CPU\n"
        "while a browser watches",
        minimum=0,
        maximum=19,
    )
    status_interval_s: float = key(
        2.0, "how often STATUS= and the calibration progress log update", minimum=0.2, maximum=60.0
    )


@dataclass(frozen=True)
class Config:
    """A validated config: one attribute per section, and where it came from. Made by
    load() or validate() only, which fill in every section and resolve its "auto" values."""

    service: ServiceSettings
    http: HttpSettings
    serial: SerialSettings
    osc: OscSettings
    render: RenderSettings
    triggers: TriggerSettings
    camera: CameraSettings
    web: WebSettings
    tracking: TrackingSettings
    calibration: CalibrationSettings
    source: str = field(default=DEFAULTS_SOURCE, compare=False)  # the same values are equal


# the sections in Config's order, which is also `facear config --print-default`'s
SECTIONS: tuple[type[Section], ...] = (
    ServiceSettings,
    HttpSettings,
    SerialSettings,
    OscSettings,
    RenderSettings,
    TriggerSettings,
    CameraSettings,
    WebSettings,
    TrackingSettings,
    CalibrationSettings,
)


def pipeline_for(
    cfg: Config, calibration: Calibration | None = None, stills: bool = False
) -> Pipeline:
    """The pipeline the whole config describes: its [tracking] and [calibration] sections and
    the camera's horizontal_fov (tracking.factory.build_pipeline)."""
    return build_pipeline(
        cfg.tracking, cfg.calibration, cfg.camera.horizontal_fov, calibration, stills
    )


def load(path: str | Path | None, overrides: dict[str, Any] | None = None) -> Config:
    """Read and validate `path` (None: the built-in defaults), then apply command-line
    overrides given as {"section.key": value} (None values are ignored)."""
    return validate(*read_document(path, overrides))


def validate(doc: dict[str, Any], source: str) -> Config:
    """The Config of a parsed TOML document (ConfigError naming `source`)."""
    sections = validate_sections(doc, source, SECTIONS)
    return Config(**sections, source=source)  # type: ignore[arg-type]


def default_toml() -> str:
    """The commented default config (`facear config --print-default`)."""
    return _default_toml(SECTIONS)


def check_config(cfg: Config) -> None:
    """Checks across keys, before anything is opened (ConfigError: exit 78)."""
    check_trigger_config(cfg.triggers)
    s = cfg.service
    if s.camera_reopen_min_s > s.camera_reopen_max_s:
        limit = f"at most service.camera_reopen_max_s ({s.camera_reopen_max_s})"
        raise ConfigError("service.camera_reopen_min_s", s.camera_reopen_min_s, limit)


def resolve_state_dir(service: ServiceSettings, environ: Mapping[str, str]) -> Path | None:
    folder = service.state_dir or environ.get("STATE_DIRECTORY", "").split(":")[0]
    return Path(folder) if folder else None


def resolve_control_socket(service: ServiceSettings, environ: Mapping[str, str]) -> Path | None:
    if service.control_socket:
        return Path(service.control_socket)
    runtime = environ.get("RUNTIME_DIRECTORY", "").split(":")[0]
    return Path(runtime) / "control.sock" if runtime else None


def changed_sections(old: Config, new: Config) -> list[str]:
    """The names of the sections whose values differ (a reload applies only those)."""
    return sorted(s.NAME for s in SECTIONS if getattr(old, s.NAME) != getattr(new, s.NAME))
