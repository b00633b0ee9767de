"""The run loop: camera -> pipeline -> outputs, with threads, timing and recovery.

    capture thread ──(one-slot mailbox: newest frame)──► processing thread ──► outputs
                                                         (pipeline, hooks)     (each its own
                                                                                mailbox+thread)

- The capture thread reads the camera as fast as it delivers and keeps only the newest frame,
  so a slow pipeline drops frames instead of falling behind. A lost camera (CameraLost) is
  re-opened with exponential backoff; the outputs' failsafe meanwhile eases servos to neutral.
- The processing thread runs the pipeline on the newest frame, calls the per-frame hooks and
  hands a Sample to every output; `send` never blocks.
- stop() (or SIGTERM/SIGINT in run()) stops both threads and closes the outputs in parallel:
  serial outputs ramp to neutral within their shutdown time (at most 1 s), and the whole stop
  is bounded (about 2 s).

For the service around it (systemd notify and watchdog, calibration triggers and persistence,
SIGHUP reload) the loop also offers: `call_soon(fn)` (run on the processing thread between
frames: the pipeline is not thread-safe), `calibration_hooks` (a take completed),
`replace_outputs` / `replace_camera` (a reload), `health(stall_s)` (is every thread making
progress or in a known wait?) and `camera_state`. `Service` below is `facear run`.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from device.config import ConfigError
from device.core.calibration import Calibration, Requirements, load_calibration, stale_temp_files
from device.core.errors import CalibrationFileError, FaceARError
from device.core.frame import Camera, CameraLost, Frame
from device.core.profiles import requirements
from device.core.retry import Backoff
from device.outputs.sample import Sample
from device.outputs.worker import Mailbox, Output
from device.service.control import ControlServer
from device.service.notify import Notifier
from device.service.settings import (
    Config,
    changed_sections,
    check_config,
    resolve_control_socket,
    resolve_state_dir,
)
from device.tracking.pipeline import Pipeline, TrackResult
from device.triggers import build_led, build_triggers

if TYPE_CHECKING:
    from device.web.console import WebConsole
    from device.web.http_server import HttpServer

log = logging.getLogger("facear.run")

FrameHook = Callable[[Frame, TrackResult, Sample], None]
CalibrationHook = Callable[[Calibration], None]


@dataclass
class RunStats:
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


class RunLoop:
    def __init__(
        self,
        open_camera: Callable[[], Camera],
        pipeline: Pipeline,
        outputs: Sequence[Output] = (),
        *,
        duration: float | None = None,
        reopen_min_s: float = 0.5,
        reopen_max_s: float = 5.0,
        stop_timeout_s: float = 1.5,
        clock: Callable[[], float] = time.monotonic,
        camera_required: bool = True,
    ) -> None:
        self.open_camera = open_camera
        self.camera_required = camera_required  # False: a failed first open is retried
        self.pipeline = pipeline
        self.outputs = list(outputs)
        self.duration = duration
        self.reopen = Backoff(reopen_min_s, reopen_max_s)
        self.stop_timeout_s = stop_timeout_s
        self.clock = clock
        self.stats = RunStats()
        self.reason: str | None = None  # why it stopped
        self.error: BaseException | None = None
        self.hooks: list[FrameHook] = []
        self._frames: Mailbox[Frame] = Mailbox()
        self._stop = threading.Event()
        self._camera: Camera | None = None
        self._last_camera: Camera | None = None  # for its counters after close
        self._camera_lock = threading.Lock()
        self._threads: list[threading.Thread] = []
        self._latency_sum = 0.0
        self._latency_n = 0
        self._started = False
        self._closed = False
        self._signalled: str | None = None
        self.calibration_hooks: list[CalibrationHook] = []
        self._calls: deque[Callable[[], None]] = deque()
        self._switch_camera = threading.Event()
        # liveness: when each thread last made progress or was in a known wait
        self.beats = {"capture": clock(), "process": clock()}
        # starting, opening, waiting (no frame yet), streaming, lost (re-open backoff), ended
        self.camera_state = "starting"
        self.camera_error: str | None = None
        self.next_reopen_at: float | None = None
        self.last_frame_at: float | None = None
        self.last_face_at: float | None = None

    # -- control --

    def add_frame_hook(self, hook: FrameHook) -> None:
        """Called on the processing thread after each frame (exceptions are logged)."""
        self.hooks.append(hook)

    def start(self) -> None:
        """Open the camera (errors surface here, in the caller), start outputs and threads."""
        if self._started:
            return
        self.camera_state = "opening"
        try:
            self._camera = self._last_camera = self.open_camera()
            self.camera_state = "waiting"
        except Exception as e:
            if self.camera_required:
                raise
            self._camera_failed(e)  # the capture thread retries with backoff
            log.warning("camera: %s; retrying with backoff", e)
        for out in self.outputs:
            out.start()
        for name, target in (("capture", self._capture), ("process", self._process)):
            t = threading.Thread(target=target, name=f"run-{name}", daemon=True)
            t.start()
            self._threads.append(t)
        self._started = True
        until = f", for {self.duration:g} s" if self.duration else ""
        name = getattr(self._camera, "name", "not open yet")
        log.info("running: camera %s, %d output(s)%s", name, len(self.outputs), until)

    def request_stop(self, reason: str) -> None:
        """Ask the loop to stop (safe from signal handlers and any thread)."""
        if self.reason is None:
            self.reason = reason
        self._stop.set()
        self._frames.close()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        """Wait until a stop is requested; True if it was."""
        return self._stop.wait(timeout)

    def call_soon(self, fn: Callable[[], None]) -> None:
        """Run `fn` on the processing thread before its next frame (within 0.2 s): the one
        place where the pipeline may be changed (a take started, a new pipeline swapped in)."""
        self._calls.append(fn)

    def replace_outputs(self, outputs: Sequence[Output], close_timeout: float = 1.0) -> None:
        """Swap in a new set of outputs: those not in it are closed first (a serial port is
        released, its servos eased to neutral), then the new ones start."""
        new, old = list(outputs), self.outputs
        gone = [o for o in old if all(o is not n for n in new)]
        closers = [threading.Thread(target=o.close, args=(close_timeout,)) for o in gone]
        for c in closers:
            c.start()
        for c in closers:
            c.join(close_timeout + 0.5)
        for o in new:
            if all(o is not k for k in old):
                o.start()
        self.outputs = new  # the processing thread picks up the new list at its next frame

    def replace_camera(self, open_camera: Callable[[], Camera]) -> None:
        """Use another camera opener: the current camera is closed and the new one opened."""
        self.open_camera = open_camera
        self._switch_camera.set()
        with self._camera_lock:
            if self._camera is not None:
                self._camera.close()

    def health(self, stall_s: float) -> str | None:
        """None while every thread makes progress or waits on something known (a frame from
        the camera, a re-open backoff); otherwise what is stuck."""
        if not self._started or self.stopping:
            return None
        now = self.clock()
        for name, t in self.beats.items():
            if now - t > stall_s:
                return f"{name} thread stalled for {now - t:.1f} s"
        for t in self._threads:
            if not t.is_alive():
                return f"{t.name} thread ended"
        return None

    def _beat(self, name: str) -> None:
        self.beats[name] = self.clock()

    def stop(self, reason: str = "stopped") -> None:
        """Stop everything within a bounded time; servos end at neutral."""
        self.request_stop(reason)
        if self._closed:
            return
        self._closed = True
        deadline = self.clock() + self.stop_timeout_s
        closers = [
            threading.Thread(target=o.close, args=(self.stop_timeout_s,), daemon=True)
            for o in self.outputs
        ]
        for c in closers:  # in parallel: each output's own shutdown (e.g. a neutral ramp)
            c.start()
        with self._camera_lock:
            if self._camera is not None:
                self._camera.close()
        for t in self._threads + closers:
            t.join(max(0.0, deadline - self.clock()))
        late = [t for t in self._threads if t.is_alive()]
        if late:  # a frame still in dlib or cv2 (a slow or busy board): the servos are at
            # neutral; wait for it, so that nobody exits under a thread in native code
            log.info("waiting for %s to finish its frame", ", ".join(t.name for t in late))
            for t in late:
                t.join(LATE_THREAD_S)
        self.stats.calibrated = self.pipeline.calibration is not None
        log.info("stopped (%s): %s", self.reason, self.summary())

    def run(self, handle_signals: bool = True) -> str:
        """start(), wait for the duration, a signal or the end of the input, stop(). Returns
        the reason it stopped ("duration", "SIGTERM", "SIGINT", "camera ended", ...)."""
        previous: dict[int, Any] = {}
        if handle_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                previous[sig] = signal.signal(sig, self._on_signal)
        try:
            try:
                self.start()
            except BaseException:
                self.request_stop("start failed")
                raise
            deadline = self.clock() + self.duration if self.duration else None
            # sleep, not Event.wait: a signal handler must not need a lock this thread holds
            while not self.stopping and self._signalled is None:
                if deadline is not None and self.clock() >= deadline:
                    self.request_stop("duration")
                    break
                time.sleep(0.05)
            if self._signalled is not None:
                self.request_stop(self._signalled)
        finally:
            self.stop()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        return self.reason or "stopped"

    def _on_signal(self, signum: int, _frame: Any) -> None:
        self._signalled = signal.Signals(signum).name  # acted on by run(), outside the handler

    # -- threads --

    def _capture(self) -> None:
        self.reopen.reset()
        while not self.stopping:
            self._beat("capture")
            camera = self._camera
            if camera is None:  # not opened at start, or switched by replace_camera
                self._reopen(wait_first=not self._take_switch())
                continue
            try:
                for frame in camera.frames():
                    if self.stopping:
                        return
                    self._beat("capture")
                    self.camera_state = "streaming"
                    self.last_frame_at = self.clock()
                    self.stats.captured += 1
                    if self.stats.first_frame_timestamp is None:
                        self.stats.first_frame_timestamp = frame.timestamp
                    before = self._frames.replaced
                    self._frames.put(frame)
                    self.stats.dropped += self._frames.replaced - before
                    self.reopen.reset()
                if self._switching():
                    continue
                if not self.stopping:
                    self.camera_state = "ended"
                    self.request_stop("camera ended")
                return
            except CameraLost as e:
                if self.stopping:
                    return
                if self._switching():
                    continue
                self.stats.camera_lost += 1
                self._camera_failed(e)
                log.warning("camera lost (%s); re-opening with backoff", e)
            except Exception as e:  # an unexpected camera error ends the run visibly
                if self._switching():
                    continue
                if not self.stopping:
                    log.exception("camera failed")
                    self.error = e
                    self.request_stop("camera error")
                return
            self._reopen()

    def _camera_failed(self, e: BaseException) -> None:
        self.camera_state = "lost"
        self.camera_error = str(e)

    def _take_switch(self) -> bool:
        if self._switch_camera.is_set():
            self._switch_camera.clear()
            return True
        return False

    def _switching(self) -> bool:
        """The camera ended because replace_camera closed it: drop it, open the new one."""
        if not self._take_switch():
            return False
        with self._camera_lock:
            if self._camera is not None:
                self._camera.close()
            self._camera = None
        self._switch_camera.set()  # seen again at the top: open at once, no backoff
        return True

    def _reopen(self, wait_first: bool = True) -> None:
        with self._camera_lock:
            if self._camera is not None:
                self._camera.close()
                self._camera = None
        wait = self.reopen.delay if wait_first else 0.0
        count = wait_first and self._last_camera is not None  # a re-open after a loss
        while not self.stopping:
            if self._wait_known(wait):
                return
            self._beat("capture")
            self.camera_state = "opening"
            try:
                camera = self.open_camera()
            except Exception as e:
                wait = self.reopen.grow()
                self._camera_failed(e)
                log.warning("camera re-open failed (%s); next try in %.1f s", e, wait)
                continue
            with self._camera_lock:
                if self.stopping:
                    camera.close()
                    return
                self._camera = self._last_camera = camera
            self.next_reopen_at = None
            self.camera_state = "waiting"
            self.camera_error = None
            if count:
                self.stats.camera_reopens += 1
            log.info("camera %s", "re-opened" if count else "opened")
            return

    def _wait_known(self, seconds: float) -> bool:
        """A backoff wait that counts as progress (beats) and ends early for a stop or a
        camera switch. True if the loop is stopping."""
        self.next_reopen_at = self.clock() + seconds
        end = self.next_reopen_at
        while (left := end - self.clock()) > 0:
            if self._stop.wait(min(left, 0.5)):
                return True
            self._beat("capture")
            if self._switch_camera.is_set():
                self._switch_camera.clear()
                break
        return self.stopping

    def _process(self) -> None:
        while not self.stopping:
            self._beat("process")
            self._run_calls()
            frame = self._frames.take(0.2)
            if frame is None:
                continue
            pipeline = self.pipeline
            take = pipeline.take
            try:
                result = pipeline.process(frame)
            except Exception as e:
                self.stats.pipeline_errors += 1
                log.exception("pipeline failed on frame %d", frame.seq)
                self.error = e
                self.request_stop("pipeline error")
                return
            sample = Sample.from_result(
                result, calibrating=pipeline.take is not None, captured=frame.timestamp
            )
            self.stats.processed += 1
            self.stats.faces += result.face
            if result.face:
                self.last_face_at = self.clock()
            self._note_latency(frame)
            if take is not None and pipeline.take is None and pipeline.calibration is not None:
                self._calibrated(pipeline.calibration)
            for hook in self.hooks:
                try:
                    hook(frame, result, sample)
                except Exception:
                    self.stats.hook_errors += 1
                    log.exception("frame hook %r failed", hook)
            for out in self.outputs:
                out.send(sample)

    def _run_calls(self) -> None:
        while self._calls:
            fn = self._calls.popleft()
            try:
                fn()
            except Exception:
                self.stats.hook_errors += 1
                log.exception("call %r failed", fn)

    def _calibrated(self, calibration: Calibration) -> None:
        for hook in self.calibration_hooks:
            try:
                hook(calibration)
            except Exception:
                self.stats.hook_errors += 1
                log.exception("calibration hook %r failed", hook)

    def _note_latency(self, frame: Frame) -> None:
        lat = self.clock() - frame.timestamp
        if not 0 <= lat < 60:  # not a monotonic-clock camera (a video position): skip
            return
        self._latency_sum += lat
        self._latency_n += 1
        self.stats.latency_s_mean = self._latency_sum / self._latency_n
        self.stats.latency_s_max = max(self.stats.latency_s_max or 0.0, lat)
        recent = self.stats.latency_s_recent
        self.stats.latency_s_recent = lat if recent is None else recent + 0.05 * (lat - recent)

    # -- reporting --

    def report(self) -> dict[str, Any]:
        camera = self._camera_stats()
        outputs = {o.name: o.stats() for o in self.outputs}
        return {
            "reason": self.reason,
            "run": asdict(self.stats),
            **({"camera": camera} if camera else {}),
            "outputs": outputs,
            "latency_ms": end_to_end(outputs),
        }

    def _camera_stats(self) -> dict[str, Any]:
        stats = getattr(self._last_camera, "stats", None)
        return stats() if callable(stats) else {}

    def summary(self) -> str:
        s = self.stats
        camera = self._camera_stats()
        # frames the camera itself skipped (late: file camera) or lost (V4L2 sequence gaps,
        # stale buffers drained) never reach `captured`; they are dropped frames all the same
        by_camera = sum(int(camera.get(k, 0)) for k in ("skipped", "dropped", "drained"))
        parts = [
            f"{s.captured} frames captured, {s.processed} processed, "
            f"{s.dropped + by_camera} dropped ({by_camera} by the camera, {s.dropped} waiting "
            f"for the pipeline), {s.faces} with a face"
        ]
        if s.camera_lost:
            parts.append(f"camera lost {s.camera_lost}x, re-opened {s.camera_reopens}x")
        for o in self.outputs:
            st = o.stats()
            parts.append(
                f"{o.name}: sent {st['sent']}, dropped {st['dropped']}, "
                f"reconnects {st['reconnects']}"
            )
        return "; ".join(parts)


# ================================================================ the service


class CalibrationStore:
    """The persisted calibration: one JSON file in the state folder, written atomically
    (temp file, fsync, rename, fsync of the folder). A file that is corrupt, truncated, of
    another schema or does not fit the profile is reported once and moved aside to
    NAME.rejected-TIMESTAMP (never deleted; the next start does not meet it again); temp
    files of a save that was killed are removed."""

    def __init__(self, folder: Path | None, name: str = "calibration.json") -> None:
        self.path = folder / name if folder is not None else None
        self.error: str | None = None  # why the last load or save failed
        self.saved_at: str | None = None
        self.rejected: Path | None = None  # where the last rejected file was moved

    def load(self, requirements: Requirements) -> Calibration | None:
        if self.path is None:
            return None
        for leftover in stale_temp_files(self.path):
            log.warning("removing %s (left by a save that did not finish)", leftover)
            with contextlib.suppress(OSError):
                leftover.unlink()
        if not self.path.exists():
            log.info("no saved calibration at %s", self.path)
            return None
        try:
            calibration = load_calibration(self.path, requirements)
        except CalibrationFileError as e:
            self.reject(str(e))
            return None
        log.info("calibration loaded from %s (%s)", self.path, calibration.created)
        return calibration

    def reject(self, why: str) -> None:
        """Report a saved file that cannot be used (one line) and move it aside."""
        self.error = why
        try:
            self.rejected = self._move_aside(f"rejected-{datetime.now(UTC):%Y%m%dT%H%M%SZ}")
        except OSError as e:
            log.warning("ignoring the saved calibration: %s (could not move it aside: %s)",
                        why, e.strerror or e)  # fmt: skip
            return
        moved = f"; moved to {self.rejected}" if self.rejected else ""
        log.warning("ignoring the saved calibration: %s%s", why, moved)

    def _move_aside(self, suffix: str) -> Path | None:
        if self.path is None or not self.path.exists():
            return None
        aside = self.path.with_name(f"{self.path.name}.{suffix}")
        n = 1
        while aside.exists():  # two rejections in one second: keep both
            n += 1
            aside = self.path.with_name(f"{self.path.name}.{suffix}-{n}")
        os.replace(self.path, aside)
        return aside

    def set_aside(self) -> Path | None:
        """Move the saved file to NAME.previous (a reset keeps the person's last take)."""
        if self.path is None or not self.path.exists():
            return None
        previous = self.path.with_name(self.path.name + ".previous")
        os.replace(self.path, previous)
        self.saved_at = None
        log.info("saved calibration moved to %s", previous)
        return previous

    def save(self, calibration: Calibration) -> bool:
        if self.path is None:
            return False
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            calibration.save(self.path)
        except OSError as e:
            self.error = f"{self.path}: {e.strerror or e}"
            self.rejected = None  # the error shown is this one
            log.error("calibration not saved: %s", self.error)
            return False
        self.error = None
        self.saved_at = calibration.created
        log.info("calibration saved to %s", self.path)
        return True


def end_to_end(outputs: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """Per output, the camera-to-written latency percentiles (outputs that delivered any)."""
    return {name: st["latency_ms"] for name, st in outputs.items() if st.get("latency_ms")}


def latency_text(latency: Mapping[str, Mapping[str, Any]]) -> str:
    """'latency serial:/dev/ttyUSB0 12/30/41 ms' (p50/p95/p99 per output), or ''."""
    parts = [f"{name} {lat['p50_ms']:.0f}/{lat['p95_ms']:.0f}/{lat['p99_ms']:.0f}"
             for name, lat in latency.items()]  # fmt: skip
    return "latency p50/p95/p99 ms " + ", ".join(parts) if parts else ""


def status_line(snap: Mapping[str, Any]) -> str:
    """The one line systemd shows (STATUS=): fps, face, camera, calibration, problems."""
    cam = snap["camera"]
    camera = "ok" if cam["state"] == "streaming" else cam["state"]
    if cam["state"] == "lost" and cam.get("retry_in_s") is not None:
        camera = f"lost, retry in {cam['retry_in_s']:.1f} s"
    cal = snap["calibration"]
    if cal["state"] == "calibrating":
        calibration = f"calibrating {cal['collected']}/{cal['needed']}"
    else:
        calibration = cal["state"]
    parts = [f"{snap['fps']:.1f} fps", f"face {'yes' if snap['face'] else 'no'}",
             f"camera {camera}", calibration]  # fmt: skip
    if snap.get("health") not in (None, "ok"):
        parts.append(f"STALLED: {snap['health']}")
    if snap["config"].get("error"):
        parts.append("reload rejected")
    if cal.get("error"):
        bad_file = cal.get("rejected") or cal["state"] == "defaults"
        parts.append("bad saved file set aside" if bad_file else "calibration not saved")
    if text := latency_text(snap.get("latency_ms", {})):
        parts.append(text)
    return ", ".join(parts)


class _StartAborted(BaseException):
    """SIGTERM/SIGINT while starting (loading models can take long); a BaseException, so
    that no `except Exception` on the way swallows it."""


class _Render:
    """The renderer and its sinks, fed from a frame hook, never blocking the loop. The mjpeg
    sink's routes go on the service's HTTP server."""

    def __init__(self, cfg: Config, server: Any, names: list[str]) -> None:
        from device.outputs.sinks import build_render_loop, build_sinks  # noqa: PLC0415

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
        st = self.loop.stats()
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


# How long stop() waits beyond its deadline for the capture and processing threads.
LATE_THREAD_S = 5.0


def _requirements(cfg: Config) -> Requirements:
    return requirements(cfg.tracking.profile, cfg.tracking.landmarks)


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
        from device.outputs import build_outputs  # noqa: PLC0415
        from device.tracking.factory import build_pipeline  # noqa: PLC0415

        check_config(cfg)
        self.cfg = cfg
        self.make_opener = make_opener
        self.load_config = load_config
        self.make_pipeline = make_pipeline or (
            lambda c, cal: build_pipeline(c.tracking, c.calibration, c.camera.horizontal_fov, cal)
        )
        self.make_outputs = make_outputs or (
            lambda c: build_outputs(c.serial, c.osc, c.tracking.mirror)
        )
        self.explicit_calibration = calibration
        self.notifier = notifier or Notifier(None)
        self.duration = duration
        self.environ = dict(os.environ if environ is None else environ)
        self.gpiod_module = gpiod_module
        self.clock = clock
        self.store = CalibrationStore(
            resolve_state_dir(cfg.service, self.environ), cfg.service.calibration_file
        )
        self.frame_hooks: list[FrameHook] = []  # added to the loop at start (record, ...)
        self.loop: RunLoop | None = None
        self.render: _Render | None = None
        self.render_error: str | None = None
        self.http: HttpServer | None = None  # the one HTTP server: console and face stream
        self.http_error: str | None = None
        self.web: WebConsole | None = None
        self.control: ControlServer | None = None
        self.control_path: Path | None = None
        self.triggers: list[Any] = []
        self.led: Any = None
        self.state = "created"
        self.started_at = clock()
        self.ready_at: float | None = None
        self.reloads = 0
        self.reloads_rejected = 0
        self.reload_error: str | None = None
        self.takes = 0  # completed takes
        self.take_started_at: float | None = None
        self.take_source: str | None = None
        self.last_take_s: float | None = None
        self.calibration_source: str | None = None
        self._pending_take = False
        self._has_defaults = False
        self._wake = threading.Event()
        self._requests: deque[str] = deque()
        self._completed: deque[Calibration] = deque()
        self._reload_requested = False
        self._stop_reason: str | None = None
        self._starting = False
        self._fps = 0.0
        self._fps_mark: tuple[float, int] | None = None
        self._last_status = 0.0
        self._last_status_text = ""
        self._last_ping = 0.0
        self._stall_logged: str | None = None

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
            for sig, handler in previous.items():
                signal.signal(sig, handler)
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
        self.notifier.ready(self._last_status_text)
        self.notifier.restore_watchdog()
        self._last_ping = self.clock()
        log.info("ready in %.1f s: %s", self.ready_at - self.started_at, self._last_status_text)

    def _start_parts(self) -> None:
        cfg = self.cfg
        self.notifier.status("starting: loading the tracker")
        calibration = self.explicit_calibration
        if calibration is not None:
            self.calibration_source = "--calibration"
        else:
            calibration = self.store.load(_requirements(cfg))
            if calibration is not None:
                self.calibration_source = str(self.store.path)
        pipeline = self._new_pipeline(cfg, calibration)
        policy = cfg.service.calibrate_at_start
        if policy == "always" or (policy == "if_missing" and calibration is None):
            pipeline.start_calibration(cfg.calibration.samples)
            self.take_started_at, self.take_source = self.clock(), "start"
        outputs = self.make_outputs(cfg)
        if not outputs:
            log.warning("no output configured (set --serial and/or --osc): tracking only")
        self.loop = loop = RunLoop(
            self.make_opener(cfg),
            pipeline,
            outputs,
            reopen_min_s=cfg.service.camera_reopen_min_s,
            reopen_max_s=cfg.service.camera_reopen_max_s,
            clock=self.clock,
            camera_required=not cfg.service.wait_for_camera,
        )
        loop.calibration_hooks.append(self._on_calibrated)
        loop.add_frame_hook(self._render_hook)
        loop.add_frame_hook(self._web_hook)
        for hook in self.frame_hooks:
            loop.add_frame_hook(hook)
        self.notifier.status("starting: opening the camera and the outputs")
        self._start_http(cfg)
        loop.start()
        self._start_control(cfg)
        self._start_triggers(cfg)

    def _new_pipeline(self, cfg: Config, calibration: Calibration | None) -> Pipeline:
        pipeline = self.make_pipeline(cfg, calibration)
        self._has_defaults = pipeline.profile.default_calibration() is not None
        return pipeline

    def stop(self, reason: str | None = None) -> None:
        """Servos to neutral and everything closed, within about 2 s."""
        if self.state == "stopped":
            return
        self.state = "stopping"
        why = reason or self.reason
        self.notifier.stopping(f"stopping ({why})")
        if self.loop is not None:
            self.loop.stop(reason or self._stop_reason or "stopped")
        for part in (*self.triggers, self.control, self.led):
            if part is not None:
                with contextlib.suppress(Exception):
                    part.close()
        self._stop_http()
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
            while self._requests:
                self._begin_take(self._requests.popleft())
            while self._completed:
                self._persist(self._completed.popleft())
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
                self._requests.append("ignored:SIGUSR1")

    def _tick(self, force_status: bool = False) -> None:
        assert self.loop is not None
        now = self.clock()
        health = self.loop.health(self._stall_s())
        interval = self.notifier.watchdog_interval
        if health is None:
            if self._stall_logged:
                log.info("loop healthy again")
            self._stall_logged = None
            if interval is not None and now - self._last_ping >= max(interval - 0.2, interval / 2):
                self.notifier.watchdog()
                self._last_ping = now
        elif health != self._stall_logged:
            log.error("loop stalled (%s): not sending WATCHDOG=1", health)
            self._stall_logged = health
        if force_status or now - self._last_status >= self.cfg.service.status_interval_s:
            self._update_fps(now)
            self._last_status = now
            snap = self.snapshot()
            text = status_line(snap)
            if text != self._last_status_text or force_status:
                self.notifier.status(text)
                self._last_status_text = text
            cal = snap["calibration"]
            if cal["state"] == "calibrating" and not force_status:
                log.info("calibration: %d/%d samples", cal["collected"], cal["needed"])
        if self.led is not None:
            self.led.set(self._led_pattern())

    def _stall_s(self) -> float:
        return max(self.cfg.service.stall_s, self.cfg.camera.timeout_s + 1.0)

    def _update_fps(self, now: float) -> None:
        assert self.loop is not None
        processed = self.loop.stats.processed
        if self._fps_mark is not None and now > self._fps_mark[0]:
            self._fps = (processed - self._fps_mark[1]) / (now - self._fps_mark[0])
        self._fps_mark = (now, processed)

    def _led_pattern(self) -> str:
        assert self.loop is not None
        if self.calibrating:
            return "blink"
        return "on" if self.loop.camera_state == "streaming" else "slow"

    # ------------------------------------------------------------------ calibration

    @property
    def calibrating(self) -> bool:
        return self._pending_take or (self.loop is not None and self.loop.pipeline.take is not None)

    def request_calibration(self, source: str, wake: bool = True) -> bool:
        """Ask for a take (any thread; a signal handler with wake=False). False if one is
        already running."""
        if self.calibrating:
            self._requests.append(f"busy:{source}")  # logged by the main thread
            return False
        self._pending_take = True
        self._requests.append(source)
        if wake:
            self._wake.set()
        return True

    def _begin_take(self, source: str) -> None:
        assert self.loop is not None
        if source.startswith("ignored:"):
            log.info("%s ignored (triggers.signal = false)", source.split(":", 1)[1])
            return
        if source.startswith("busy:"):
            progress = self.loop.pipeline.calibration_progress
            at = f"{progress[0]}/{progress[1]}" if progress else "starting"
            log.info("%s: a calibration take is already running (%s)", source[5:], at)
            return
        samples = self.cfg.calibration.samples

        def begin() -> None:
            pipeline = self.loop.pipeline  # type: ignore[union-attr]
            if pipeline.take is None:
                pipeline.start_calibration(samples)
                self.take_started_at, self.take_source = self.clock(), source
            self._pending_take = False

        log.info("calibration requested (%s): look at the camera and pull faces; %d samples",
                 source, samples)  # fmt: skip
        self.loop.call_soon(begin)

    def reset_calibration(self, source: str) -> tuple[bool, str]:
        """Back to the profile's built-in defaults (any thread); the saved file is moved to
        NAME.previous, not deleted. Refused while a take runs."""
        if self.loop is None or self.calibrating:
            return False, "a calibration take is running"
        loop = self.loop

        def reset() -> None:
            loop.pipeline.calibration = None

        loop.call_soon(reset)
        try:
            kept = self.store.set_aside()
        except OSError as e:
            kept = None
            log.error("calibration reset: could not move %s aside: %s", self.store.path, e)
        self.calibration_source = None
        what = "defaults" if self._has_defaults else "uncalibrated (this profile has no defaults)"
        log.info("calibration reset (%s): %s%s", source, what,
                 f"; the saved one kept as {kept}" if kept else "")  # fmt: skip
        return True, what

    def calibration_progress(self) -> dict[str, Any]:
        """State and samples collected / needed: cheap, for every weight update."""
        if self.loop is None:
            return {"state": "starting", "collected": 0, "needed": 0}
        cal = self._calibration_state(self.loop)
        return {k: cal[k] for k in ("state", "collected", "needed", "takes")}

    def calibration_doc(self) -> dict[str, Any]:
        """The calibration in use: its per-shape ranges, or the profile's defaults."""
        state = self.calibration_progress()
        pipeline = self.loop.pipeline if self.loop is not None else None
        current = pipeline.calibration if pipeline is not None else None
        defaults = pipeline.profile.default_calibration() if pipeline is not None else None
        used = current or defaults
        return {
            **state,
            "source": self.calibration_source if current is not None else "defaults",
            "calibration": used.to_json() if used is not None else None,
        }

    def _on_calibrated(self, calibration: Calibration) -> None:  # the processing thread
        # counted here, with the take's end, not when the main thread saves it: a status
        # read in between must not show a finished take that produced nothing
        self.takes += 1
        self._completed.append(calibration)
        self._wake.set()

    def _persist(self, calibration: Calibration) -> None:
        took = self.clock() - self.take_started_at if self.take_started_at else None
        self.last_take_s = took
        log.info("calibration complete (%s): %d samples%s", self.take_source, calibration.samples,
                 f" in {took:.1f} s" if took is not None else "")  # fmt: skip
        if self.store.save(calibration):
            self.calibration_source = str(self.store.path)
        elif self.store.path is None:
            log.info("calibration not persisted: no service.state_dir or $STATE_DIRECTORY")

    # ------------------------------------------------------------------ parts

    def _render_hook(self, _frame: Frame, _result: TrackResult, sample: Sample) -> None:
        if self.render is not None:
            self.render.submit(sample)

    def _web_hook(self, frame: Frame, result: TrackResult, sample: Sample) -> None:
        if self.web is not None:
            self.web.frame_hook(frame, result, sample)

    def _start_http(self, cfg: Config) -> None:
        """The HTTP server when the console or the mjpeg sink needs it, the renderer, the
        console. A part that cannot start is logged and reported; tracking goes on."""
        from device.web.http_server import from_config  # noqa: PLC0415

        self.http_error = None
        names = render_sinks(cfg)
        needed = cfg.web.enabled or "mjpeg" in names
        server = from_config(cfg.http, cfg.service.background_nice) if needed else None
        self._start_render(cfg, server, names)
        if server is None:
            return
        if cfg.web.enabled:
            from device.web.console import WebConsole  # noqa: PLC0415

            face = cfg.render.stream_path if self.render and "mjpeg" in names else None
            try:
                state_dir = resolve_state_dir(cfg.service, self.environ)
                self.web = WebConsole(self, server, cfg.web, cfg.http, state_dir, face)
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
            self._announce_console(cfg)

    def _announce_console(self, cfg: Config) -> None:
        web = self.web
        assert web is not None
        if web.token is None:
            log.info("web console at %s (loopback only: no token needed)", web.url())
        else:
            where = f"saved in {web.token_path}" if web.token_path else "not saved: no state_dir"
            if web.token_path is not None:
                self._record_console_address(web.token_path.parent)
            log.info("web console at %s (token %s; `facear web-token --qr` shows it)",
                     web.url(), where)  # fmt: skip
        if self.render is not None and cfg.web.qr_on_display:
            from device.web.qr import image  # noqa: PLC0415

            self.render.show_overlay(image(web.url(), web.url(with_token=False)))

    def _record_console_address(self, folder: Path) -> None:
        """Where this service listens, for `facear web-token` (it may differ from the config:
        --web HOST:PORT)."""
        from device.web.security import write_address  # noqa: PLC0415

        assert self.http is not None
        try:
            write_address(folder, self.http.host, self.http.port)
        except OSError as e:
            log.warning("web console address not recorded in %s: %s", folder, e)

    def _start_render(self, cfg: Config, server: HttpServer | None, names: list[str]) -> None:
        if not names:
            return
        try:
            render = _Render(cfg, server, names)
            render.start()
        except (FaceARError, ConfigError, RuntimeError, OSError) as e:
            self.render_error = str(e)
            log.error("rendering off: %s", e)
            return
        self.render, self.render_error = render, None

    def _stop_http(self) -> None:
        if self.render is not None:
            self.render.stop()
            self.render = None
        if self.http is not None:
            self.http.stop()
            self.http = None
        self.web = None

    def _start_control(self, cfg: Config) -> None:
        path = resolve_control_socket(cfg.service, self.environ)
        self.control_path = path
        if path is not None:
            self.control = ControlServer(path, self.handle_control).start()

    def _start_triggers(self, cfg: Config) -> None:
        self.triggers = build_triggers(cfg.triggers, self.request_calibration, self.gpiod_module)
        for t in self.triggers:
            t.start()
        led = build_led(cfg.triggers, self.gpiod_module)
        if led is not None:
            try:
                self.led = led.start()
            except (OSError, ValueError, ImportError) as e:
                log.warning("status LED off: %s", e)

    def handle_control(self, doc: dict[str, Any]) -> dict[str, Any]:
        """A control-socket request (the control thread)."""
        cmd = doc.get("cmd")
        if cmd == "status":
            return {"ok": True, "status": self.snapshot()}
        if cmd == "calibrate":
            accepted = self.request_calibration("control")
            return {"ok": True, "accepted": accepted,
                    "calibration": self.snapshot()["calibration"]}  # fmt: skip
        return {"ok": False, "error": f"unknown command {cmd!r}; expected calibrate or status"}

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
            plan = self._prepare(new, changes)
        except (FaceARError, ValueError, OSError) as e:
            self.notifier.restore_watchdog()
            self.reloads_rejected += 1
            self.reload_error = str(e)
            log.error("reload rejected, keeping the running config: %s", e)
            self._tick(force_status=True)
            self.notifier.ready(self._last_status_text)
            return False
        self._apply(new, plan)
        self.notifier.restore_watchdog()
        self.reloads += 1
        self.reload_error = None
        log.info("config reloaded from %s: %s", new.source,
                 "changed " + ", ".join(changes) if changes else "nothing changed")  # fmt: skip
        self._tick(force_status=True)
        self.notifier.ready(self._last_status_text)
        return True

    def _prepare(self, new: Config, changes: list[str]) -> dict[str, Any]:
        """Build the parts the change needs, without touching the running ones."""
        assert self.loop is not None
        check_config(new)
        plan: dict[str, Any] = {"changes": changes}
        if {"tracking", "calibration"} & set(changes):
            current = self.loop.pipeline.calibration
            if current is not None:  # the rule of a start: one that does not fit is set aside
                where = self.calibration_source or "the calibration in use"
                try:
                    for warning in current.check(_requirements(new), where):
                        log.warning("%s", warning)
                except CalibrationFileError as e:
                    plan["misfit"], current = str(e), None
            plan["pipeline"] = self.make_pipeline(new, current)
        if {"serial", "osc", "tracking"} & set(changes):
            plan["outputs"] = self._merge_outputs(new, changes)
        if {"camera", "service"} & set(changes):
            plan["opener"] = self.make_opener(new)
        return plan

    def _merge_outputs(self, new: Config, changes: list[str]) -> list[Output]:
        """Fresh outputs for the sections that changed, the running ones for the others."""
        assert self.loop is not None
        mirror = self.cfg.tracking.mirror != new.tracking.mirror
        osc_changed = "osc" in changes or mirror
        changed = {"serial": "serial" in changes, "osc": osc_changed}
        merged: list[Output] = []
        running = {_output_kind(o): o for o in self.loop.outputs}
        for fresh in self.make_outputs(new):
            kind = _output_kind(fresh)
            keep = running.get(kind)
            merged.append(keep if keep is not None and not changed.get(kind, True) else fresh)
        return merged

    def _apply(self, new: Config, plan: dict[str, Any]) -> None:
        assert self.loop is not None
        loop = self.loop
        changes = plan["changes"]
        if "misfit" in plan:
            if self.calibration_source == str(self.store.path):
                self.store.reject(plan["misfit"])
            else:  # --calibration: the user's own file stays where it is
                log.warning("not using the calibration: %s", plan["misfit"])
            self.calibration_source = None
        if "pipeline" in plan:
            pipeline = plan["pipeline"]
            self._has_defaults = pipeline.profile.default_calibration() is not None

            def swap() -> None:
                if loop.pipeline.take is not None:
                    log.warning("the running calibration take ends with the reload")
                loop.pipeline = pipeline

            loop.call_soon(swap)
        if "outputs" in plan:
            loop.replace_outputs(plan["outputs"])
        if "opener" in plan:
            loop.reopen.first = new.service.camera_reopen_min_s
            loop.reopen.last = new.service.camera_reopen_max_s
            if "camera" in changes:
                loop.replace_camera(plan["opener"])
        self.cfg = new
        if {"render", "http", "web"} & set(changes):
            self._stop_http()
            self._start_http(new)
        socket_path = resolve_control_socket(new.service, self.environ)
        if "service" in changes and socket_path != self.control_path:
            if self.control is not None:
                self.control.close()
                self.control = None
            self._start_control(new)
        if "triggers" in changes:
            for part in (*self.triggers, self.led):
                if part is not None:
                    part.close()
            self.triggers, self.led = [], None
            self._start_triggers(new)

    # ------------------------------------------------------------------ reporting

    def snapshot(self) -> dict[str, Any]:
        """What the service is doing, for STATUS=, `facear calibrate --status` and logs."""
        loop = self.loop
        now = self.clock()
        camera: dict[str, Any] = {"state": "starting"}
        calibration: dict[str, Any] = {"state": "uncalibrated"}
        run: dict[str, Any] = {}
        outputs: dict[str, Any] = {}
        health = None
        face = False
        if loop is not None:
            s = loop.stats
            retry = loop.next_reopen_at - now if loop.next_reopen_at is not None else None
            camera = {
                "state": loop.camera_state, "name": getattr(loop._last_camera, "name", None),
                "lost": s.camera_lost, "reopens": s.camera_reopens, "error": loop.camera_error,
                "retry_in_s": round(max(retry, 0.0), 2) if retry is not None and
                loop.camera_state == "lost" else None,
            }  # fmt: skip
            calibration = self._calibration_state(loop)
            run = asdict(s)
            outputs = {o.name: o.stats() for o in loop.outputs}
            health = loop.health(self._stall_s())
            face = loop.last_face_at is not None and now - loop.last_face_at < 1.0
        return {
            "state": self.state,
            "pid": os.getpid(),
            "uptime_s": round(now - self.started_at, 2),
            "ready_after_s": round(self.ready_at - self.started_at, 2) if self.ready_at else None,
            "fps": round(self._fps, 2),
            "face": face,
            "camera": camera,
            "calibration": calibration,
            "health": health or "ok",
            "run": run,
            "outputs": outputs,
            "latency_ms": end_to_end(outputs),
            "triggers": [t.describe() for t in self.triggers],
            "render": self.render.stats() if self.render else {"error": self.render_error},
            "web": {"enabled": self.cfg.web.enabled, "error": self.http_error,
                    "url": self.web.url(with_token=False) if self.web else None,
                    "http": self.http.stats() if self.http else None},
            "config": {"source": self.cfg.source, "reloads": self.reloads,
                       "rejected": self.reloads_rejected, "error": self.reload_error},
            "control_socket": str(self.control_path) if self.control_path else None,
        }  # fmt: skip

    def _calibration_state(self, loop: RunLoop) -> dict[str, Any]:
        pipeline = loop.pipeline
        progress = pipeline.calibration_progress
        if progress is not None or self._pending_take:
            collected, needed = progress or (0, self.cfg.calibration.samples)
            state = "calibrating"
        else:
            collected = needed = 0
            state = ("calibrated" if pipeline.calibration is not None
                     else "defaults" if self._has_defaults else "uncalibrated")  # fmt: skip
        return {
            "state": state, "collected": collected, "needed": needed, "takes": self.takes,
            "source": self.calibration_source, "file": str(self.store.path or "") or None,
            "saved": self.store.saved_at, "error": self.store.error,
            "rejected": str(self.store.rejected) if self.store.rejected else None,
            "last_take_s": round(self.last_take_s, 2) if self.last_take_s else None,
            "take_source": self.take_source,
        }  # fmt: skip


def _output_kind(output: Output) -> str:
    from device.outputs import OscOutput, SerialOutput  # noqa: PLC0415

    if isinstance(output, SerialOutput):
        return "serial"
    if isinstance(output, OscOutput):
        return "osc"
    return output.name
