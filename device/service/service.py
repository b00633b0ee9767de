"""`facear run` as the device's service: the run loop (loop.py, capture.py) plus what a device
service needs around it, started, reloaded and stopped here. The parts live beside it:
calibration.py and take.py (takes), store.py (the persisted calibration), reload.py,
status.py, heartbeat.py (WATCHDOG=1, STATUS=), http_parts.py and render.py (HTTP server,
renderer, web console), controls.py (control socket, triggers, LED), notify.py (sd_notify)."""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

from device.config import ConfigError
from device.core.calibration import Calibration
from device.core.errors import FaceARError
from device.core.frame import Camera
from device.outputs import build_outputs
from device.outputs.worker import Output
from device.service.calibration import Calibrator, requirements_for
from device.service.config import (
    Config,
    changed_sections,
    check_config,
    pipeline_for,
    resolve_control_socket,
    resolve_state_dir,
)
from device.service.controls import Controls
from device.service.heartbeat import Heartbeat
from device.service.http_parts import HttpParts
from device.service.loop import FrameHook, RunLoop
from device.service.notify import Notifier
from device.service.reload import Builders, apply_to_loop, prepare
from device.service.status import ConfigStatus, Status
from device.service.store import CalibrationStore
from device.service.take import Outcome
from device.tracking.pipeline import Pipeline

log = logging.getLogger("facear.run")


def _outputs_for(cfg: Config) -> list[Output]:
    return build_outputs(cfg.serial, cfg.osc, cfg.tracking.mirror)


class _StartAborted(BaseException):
    """SIGTERM/SIGINT while starting (loading models can take long); a BaseException, so
    that no `except Exception` on the way swallows it."""


class Service:
    """`facear run`: the run loop plus what a device service needs around it.

    - systemd: READY=1 once initialised (config valid, models loaded, outputs started, the
      camera open or its re-open loop running), WATCHDOG=1 while the loop is healthy
      (RunLoop.health), STATUS= every status_interval_s, RELOADING=1 / READY=1 around a
      reload, STOPPING=1 on the way out.
    - calibration: loaded from the state folder (or --calibration); a take starts on SIGUSR1,
      a GPIO or evdev button or the control socket; each completed take is saved atomically.
    - signals: SIGTERM/SIGINT stop (servos to neutral), SIGHUP reloads the config (a bad one
      is rejected and the running one kept), SIGUSR1 starts a take.

    Everything that changes the pipeline runs on the loop's processing thread (call_soon);
    everything else (signals, reloads, saves, notifications) on the main thread, which wakes
    every 0.2 s or when a trigger or the control socket wakes it (signal handlers only set
    flags: they must not take a lock the interrupted main thread may hold).
    """

    def __init__(
        self,
        cfg: Config,
        make_opener: Callable[[Config], Callable[[], Camera]],
        *,
        load_config: Callable[[], Config] | None = None,
        make_pipeline: Callable[[Config, Calibration | None], Pipeline] | None = None,
        make_outputs: Callable[[Config], list[Output]] | None = None,
        calibration: Calibration | None = None,
        notifier: Notifier | None = None,
        duration: float | None = None,
        environ: Mapping[str, str] | None = None,
        gpiod_module: Any | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        check_config(cfg)
        self.cfg = cfg
        self.build = Builders(
            make_pipeline or pipeline_for, make_outputs or _outputs_for, make_opener
        )
        self.load_config = load_config
        self.explicit_calibration = calibration
        self.notifier = notifier or Notifier(None)
        self.duration = duration
        self.environ = dict(os.environ if environ is None else environ)
        self.clock = clock
        self._wake = threading.Event()
        store = CalibrationStore(
            resolve_state_dir(cfg.service, self.environ), cfg.service.calibration_file
        )
        self.calibrator = Calibrator(store, clock, self._wake.set)
        self.frame_hooks: list[FrameHook] = []  # added to the loop at start (record, ...)
        self.loop: RunLoop | None = None
        self.parts = HttpParts()
        self.controls = Controls(self.handle_control, self._on_press, gpiod_module)
        self.state = "created"
        self.started_at = clock()
        self.ready_at: float | None = None
        self.reloads = 0
        self.reloads_rejected = 0
        self.reload_error: str | None = None
        self.heartbeat = Heartbeat(self.notifier, clock)
        self._reload_requested = False
        self._stop_reason: str | None = None
        self._starting = False

    @property
    def state_dir(self) -> Path | None:
        """The state folder (the persisted calibration, the console's token)."""
        return resolve_state_dir(self.cfg.service, self.environ)

    # ------------------------------------------------------------------ lifecycle

    def run(self, handle_signals: bool = True) -> str:
        """Start, serve until --duration, a signal, the end of a video or a fatal error,
        stop. Returns the reason it stopped."""
        previous: dict[int, Any] = {}
        if handle_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP, signal.SIGUSR1):
                previous[sig] = signal.signal(sig, self._on_signal)
        try:
            try:
                self.start()
            except _StartAborted:
                return self._stop_reason or "stopped"
            self._serve()
        finally:
            self.stop()
            for signum, handler in previous.items():
                signal.signal(signum, handler)
        return self.reason

    @property
    def reason(self) -> str:
        if self.loop is not None and self.loop.reason:
            return self.loop.reason
        return self._stop_reason or "stopped"

    def start(self) -> None:
        self.state = "starting"
        self._starting = True
        # loading the models can hold Python's GIL in C code for longer than WatchdogSec on a
        # small board: a known wait, bounded by TimeoutStartSec, so the watchdog is relaxed
        self.notifier.extend_watchdog(self.cfg.service.start_watchdog_s)
        try:
            self._start_parts()
        finally:
            self._starting = False
        self.state = "running"
        self.ready_at = self.clock()
        self._tick(force_status=True)
        self.notifier.ready(self.heartbeat.text)
        self.notifier.restore_watchdog()
        self.heartbeat.last_ping = self.clock()
        log.info("ready in %.1f s: %s", self.ready_at - self.started_at, self.heartbeat.text)

    def _start_parts(self) -> None:
        cfg = self.cfg
        cal = self.calibrator
        self.notifier.status("starting: loading the tracker")
        calibration = self.explicit_calibration
        if calibration is not None:
            cal.source = "--calibration"
        else:
            calibration = cal.store.load(requirements_for(cfg))
            if calibration is not None:
                cal.source = str(cal.store.path)
        pipeline = self.build.pipeline(cfg, calibration)
        cal.use_pipeline(pipeline)
        policy = cfg.service.calibrate_at_start
        if policy == "always" or (policy == "if_missing" and calibration is None):
            cal.start_take(pipeline, cfg.calibration.samples, "start")
        outputs = self.build.outputs(cfg)
        if not outputs:
            log.warning("no output configured (set --serial and/or --osc): tracking only")
        self.loop = loop = RunLoop(
            self.build.opener(cfg),
            pipeline,
            outputs,
            reopen_min_s=cfg.service.camera_reopen_min_s,
            reopen_max_s=cfg.service.camera_reopen_max_s,
            clock=self.clock,
            camera_required=not cfg.service.wait_for_camera,
        )
        cal.attach(loop)
        loop.add_frame_hook(self.parts.render_hook)
        loop.add_frame_hook(self.parts.web_hook)
        for hook in self.frame_hooks:
            loop.add_frame_hook(hook)
        self.notifier.status("starting: opening the camera and the outputs")
        self.parts.start(cfg, self)
        loop.start()
        self.controls.start_control(resolve_control_socket(cfg.service, self.environ))
        self.controls.start_triggers(cfg)

    def stop(self, reason: str | None = None) -> None:
        """Servos to neutral and everything closed, within about 2 s."""
        if self.state == "stopped":
            return
        self.state = "stopping"
        why = reason or self.reason
        self.notifier.stopping(f"stopping ({why})")
        if self.loop is not None:
            self.loop.stop(reason or self._stop_reason or "stopped")
        self.controls.close()
        self.parts.stop()
        self.notifier.close()
        self.state = "stopped"

    def request_stop(self, reason: str, wake: bool = True) -> None:
        self._stop_reason = self._stop_reason or reason
        if self.loop is not None:
            self.loop.request_stop(reason)
        if wake:  # not from a signal handler: the main thread may hold _wake's lock
            self._wake.set()

    # ------------------------------------------------------------------ the main thread

    def _serve(self) -> None:
        assert self.loop is not None
        deadline = self.clock() + self.duration if self.duration else None
        while not self.loop.stopping:
            self._wake.wait(0.2)
            self._wake.clear()
            if deadline is not None and self.clock() >= deadline:
                self.loop.request_stop("duration")
                break
            if self._reload_requested:
                self._reload_requested = False
                self.reload()
            self.calibrator.handle_requests(self.cfg.calibration.samples)
            self.calibrator.persist()
            self._tick()

    def _on_signal(self, signum: int, _frame: Any) -> None:
        """Flags only (and the loop's stop, whose locks this thread never holds); the main
        loop acts within 0.2 s. No _wake.set() here: this thread may be inside _wake.wait()."""
        name = signal.Signals(signum).name
        if signum in (signal.SIGTERM, signal.SIGINT):
            self.request_stop(name, wake=False)
            if self._starting:
                raise _StartAborted(name)
        elif signum == signal.SIGHUP:
            self._reload_requested = True
        elif signum == signal.SIGUSR1:
            if self.cfg.triggers.signal:
                self.request_calibration("SIGUSR1", wake=False)
            else:
                self.calibrator.ignore("SIGUSR1")

    def _tick(self, force_status: bool = False) -> None:
        assert self.loop is not None
        now = self.clock()
        beat = self.heartbeat
        beat.watchdog(self.loop.health(self._stall_s()), now)
        if force_status or beat.status_due(now, self.cfg.service.status_interval_s):
            beat.count_frames(now, self.loop.stats.processed)
            beat.publish(self.snapshot(), force_status)
        self.controls.show(self._led_pattern())

    def _stall_s(self) -> float:
        return max(self.cfg.service.stall_s, self.cfg.camera.timeout_s + 1.0)

    def _led_pattern(self) -> str:
        assert self.loop is not None
        if self.calibrator.calibrating:
            return "blink"
        return "on" if self.loop.camera_state == "streaming" else "slow"

    # ------------------------------------------------------------------ requests

    def request_calibration(self, source: str, wake: bool = True) -> bool:
        """Ask for a take (any thread; a signal handler with wake=False). False if one is
        already running."""
        return self.calibrator.request(source, wake) is Outcome.ACCEPTED

    def _on_press(self, source: str) -> None:
        """A trigger was pressed (its thread)."""
        self.request_calibration(source)

    def reset_calibration(self, source: str) -> tuple[bool, str]:
        """Back to the profile's built-in defaults (any thread); see Calibrator.reset."""
        return self.calibrator.reset(source)

    def calibration_progress(self) -> dict[str, Any]:
        """State and samples collected / needed: cheap, for every weight update."""
        return self.calibrator.progress(self.cfg.calibration.samples).to_json()

    def calibration_doc(self) -> dict[str, Any]:
        """The calibration in use: its per-shape ranges, or the profile's defaults."""
        return self.calibrator.doc(self.cfg.calibration.samples)

    def handle_control(self, doc: dict[str, Any]) -> dict[str, Any]:
        """A control-socket request (the control thread)."""
        cmd = doc.get("cmd")
        if cmd == "status":
            return {"ok": True, "status": self.snapshot().to_json()}
        if cmd == "calibrate":
            accepted = self.request_calibration("control")
            calibration = self.snapshot().to_json()["calibration"]
            return {"ok": True, "accepted": accepted, "calibration": calibration}
        return {
            "ok": False,
            "error": f"unknown command {cmd!r}; expected calibrate or status",
        }

    # ------------------------------------------------------------------ reload

    def request_reload(self) -> None:
        self._reload_requested = True
        self._wake.set()

    def reload(self) -> bool:
        """Re-read the config; apply what changed. A config that does not validate (or whose
        parts cannot be built) is rejected whole and the running one kept."""
        assert self.loop is not None
        self.notifier.reloading()
        self.notifier.extend_watchdog(self.cfg.service.start_watchdog_s)  # models load
        try:
            if self.load_config is None:
                raise ConfigError("--config", None, "a config file to reload")
            new = self.load_config()
            changes = changed_sections(self.cfg, new)
            check_config(new)
            where = self.calibrator.source or "the calibration in use"
            plan = prepare(self.cfg, new, changes, self.loop, self.build, where)
        except (FaceARError, ValueError, OSError) as e:
            self.notifier.restore_watchdog()
            self.reloads_rejected += 1
            self.reload_error = str(e)
            log.error("reload rejected, keeping the running config: %s", e)
            self._tick(force_status=True)
            self.notifier.ready(self.heartbeat.text)
            return False
        apply_to_loop(self.loop, plan, new, self.calibrator)
        self._apply_around(new, changes)
        self.notifier.restore_watchdog()
        self.reloads += 1
        self.reload_error = None
        what = "changed " + ", ".join(changes) if changes else "nothing changed"
        log.info("config reloaded from %s: %s", new.source, what)
        self._tick(force_status=True)
        self.notifier.ready(self.heartbeat.text)
        return True

    def _apply_around(self, new: Config, changes: list[str]) -> None:
        """The parts around the loop: HTTP side, control socket, triggers."""
        self.cfg = new
        if {"render", "http", "web"} & set(changes):
            self.parts.stop()
            self.parts.start(new, self)
        if "service" in changes:
            self.controls.move_control(resolve_control_socket(new.service, self.environ))
        if "triggers" in changes:
            self.controls.restart_triggers(new)

    # ------------------------------------------------------------------ reporting

    def snapshot(self) -> Status:
        """What the service is doing, for STATUS=, `facear calibrate --status` and logs."""
        loop = self.loop
        now = self.clock()
        camera = None
        run: dict[str, Any] = {}
        outputs: dict[str, Any] = {}
        health = None
        face = False
        if loop is not None:
            camera = loop.camera_status(now)
            run = asdict(loop.stats)
            outputs = {o.name: o.stats() for o in loop.outputs}
            health = loop.health(self._stall_s())
            face = loop.last_face_at is not None and now - loop.last_face_at < 1.0
        return Status(
            state=self.state,
            pid=os.getpid(),
            uptime_s=round(now - self.started_at, 2),
            ready_after_s=round(self.ready_at - self.started_at, 2) if self.ready_at else None,
            fps=round(self.heartbeat.fps, 2),
            face=face,
            camera=camera,
            calibration=self.calibrator.status(self.cfg.calibration.samples),
            health=health or "ok",
            run=run,
            outputs=outputs,
            triggers=self.controls.describe(),
            render=self.parts.render_status(),
            web=self.parts.web_status(self.cfg.web.enabled),
            config=ConfigStatus(
                self.cfg.source, self.reloads, self.reloads_rejected, self.reload_error
            ),
            control_socket=str(path) if (path := self.controls.control_path) else None,
        )
