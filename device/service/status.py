"""What the service is doing, as frozen dataclasses: one `Status` read by the control
socket's status, the web console's /api/status, sd_notify STATUS= (status_line) and
`facear run --stats`. `to_json()` gives the documented JSON (docs/service.md), field for
field."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any


@dataclass
class RunStats:
    """The run loop's counters (updated by its threads; Status.run is a copy as a dict)."""

    captured: int = 0  # frames the camera delivered
    processed: int = 0  # frames the pipeline ran on
    dropped: int = 0  # frames replaced by a newer one before the pipeline took them
    faces: int = 0
    camera_lost: int = 0
    camera_reopens: int = 0
    pipeline_errors: int = 0
    hook_errors: int = 0
    first_frame_timestamp: float | None = None  # the camera's clock (monotonic for live ones)
    latency_s_mean: float | None = None  # monotonic now - frame timestamp, when handed out
    latency_s_max: float | None = None
    latency_s_recent: float | None = None  # the same, averaged over the last ~20 frames
    calibrated: bool = False


@dataclass(frozen=True)
class CameraStatus:
    state: str  # starting, opening, waiting, streaming, lost, ended
    name: str | None
    lost: int
    reopens: int
    error: str | None
    retry_in_s: float | None  # while lost: until the next re-open try


@dataclass(frozen=True)
class CalibrationProgress:
    """Cheap, for every weight update the console sends."""

    state: str  # calibrating, calibrated, defaults, uncalibrated (starting: no loop yet)
    collected: int
    needed: int
    takes: int | None = None  # completed takes (None while starting: not in the JSON)

    def to_json(self) -> dict[str, Any]:
        doc = asdict(self)
        if self.takes is None:
            del doc["takes"]
        return doc


@dataclass(frozen=True)
class CalibrationStatus:
    progress: CalibrationProgress
    source: str | None  # --calibration, the saved file's path, or None
    file: str | None
    saved: str | None  # the saved calibration's creation time
    error: str | None
    rejected: str | None  # where a bad saved file was moved
    last_take_s: float | None
    take_source: str | None

    @property
    def state(self) -> str:
        return self.progress.state

    def to_json(self) -> dict[str, Any]:
        doc = asdict(self)
        del doc["progress"]
        return {**self.progress.to_json(), **doc}


@dataclass(frozen=True)
class WebStatus:
    enabled: bool
    error: str | None
    url: str | None
    http: Mapping[str, Any] | None


@dataclass(frozen=True)
class ConfigStatus:
    source: str | None
    reloads: int
    rejected: int
    error: str | None  # why the last reload was rejected


@dataclass(frozen=True)
class Status:
    state: str  # created, starting, running, stopping, stopped
    pid: int
    uptime_s: float
    ready_after_s: float | None
    fps: float
    face: bool
    camera: CameraStatus | None  # None: no run loop yet
    calibration: CalibrationStatus | None
    health: str  # "ok" or what is stuck
    run: Mapping[str, Any]  # the loop's RunStats as a dict ({} before the loop)
    outputs: Mapping[str, Mapping[str, Any]]
    triggers: Sequence[Mapping[str, object]]  # each trigger's describe()
    render: Mapping[str, Any]
    web: WebStatus
    config: ConfigStatus
    control_socket: str | None

    @property
    def latency_ms(self) -> dict[str, Any]:
        return end_to_end(self.outputs)

    def to_json(self) -> dict[str, Any]:
        cal = self.calibration
        return {
            "state": self.state,
            "pid": self.pid,
            "uptime_s": self.uptime_s,
            "ready_after_s": self.ready_after_s,
            "fps": self.fps,
            "face": self.face,
            "camera": asdict(self.camera) if self.camera else {"state": "starting"},
            "calibration": cal.to_json() if cal else {"state": "uncalibrated"},
            "health": self.health,
            "run": dict(self.run),
            "outputs": dict(self.outputs),
            "latency_ms": self.latency_ms,
            "triggers": list(self.triggers),
            "render": dict(self.render),
            "web": asdict(self.web),
            "config": asdict(self.config),
            "control_socket": self.control_socket,
        }


def end_to_end(outputs: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """Per output, the camera-to-written latency percentiles (outputs that delivered any)."""
    return {name: st["latency_ms"] for name, st in outputs.items() if st.get("latency_ms")}


def latency_text(latency: Mapping[str, Mapping[str, Any]]) -> str:
    """'latency serial:/dev/ttyUSB0 12/30/41 ms' (p50/p95/p99 per output), or ''."""
    parts = [
        f"{name} {lat['p50_ms']:.0f}/{lat['p95_ms']:.0f}/{lat['p99_ms']:.0f}"
        for name, lat in latency.items()
    ]
    return "latency p50/p95/p99 ms " + ", ".join(parts) if parts else ""


def status_line(snap: Status) -> str:
    """The one line systemd shows (STATUS=): fps, face, camera, calibration, problems."""
    cam = snap.camera
    camera_state = cam.state if cam else "starting"
    camera = "ok" if camera_state == "streaming" else camera_state
    if cam is not None and cam.state == "lost" and cam.retry_in_s is not None:
        camera = f"lost, retry in {cam.retry_in_s:.1f} s"
    cal = snap.calibration
    calibration = cal.state if cal else "uncalibrated"
    if cal is not None and cal.state == "calibrating":
        calibration = f"calibrating {cal.progress.collected}/{cal.progress.needed}"
    parts = [
        f"{snap.fps:.1f} fps",
        f"face {'yes' if snap.face else 'no'}",
        f"camera {camera}",
        calibration,
    ]
    if snap.health != "ok":
        parts.append(f"STALLED: {snap.health}")
    if snap.config.error:
        parts.append("reload rejected")
    if cal is not None and cal.error:
        bad_file = cal.rejected or cal.state == "defaults"
        parts.append("bad saved file set aside" if bad_file else "calibration not saved")
    if text := latency_text(snap.latency_ms):
        parts.append(text)
    return ", ".join(parts)
