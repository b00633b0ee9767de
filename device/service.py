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

Later issues extend it through `add_frame_hook`, `request_stop` and subclassing (systemd notify,
calibration triggers, reload).
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

from .frame import Camera, CameraLost, Frame
from .outputs.sample import Sample
from .outputs.worker import Mailbox, Output
from .pipeline import Pipeline, TrackResult

log = logging.getLogger("facear.run")

FrameHook = Callable[[Frame, TrackResult, Sample], None]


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
    ) -> None:
        self.open_camera = open_camera
        self.pipeline = pipeline
        self.outputs = list(outputs)
        self.duration = duration
        self.reopen_range = (reopen_min_s, reopen_max_s)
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

    # -- control --

    def add_frame_hook(self, hook: FrameHook) -> None:
        """Called on the processing thread after each frame (exceptions are logged)."""
        self.hooks.append(hook)

    def start(self) -> None:
        """Open the camera (errors surface here, in the caller), start outputs and threads."""
        if self._started:
            return
        self._camera = self._last_camera = self.open_camera()
        for out in self.outputs:
            out.start()
        for name, target in (("capture", self._capture), ("process", self._process)):
            t = threading.Thread(target=target, name=f"run-{name}", daemon=True)
            t.start()
            self._threads.append(t)
        self._started = True
        until = f", for {self.duration:g} s" if self.duration else ""
        name = getattr(self._camera, "name", "?")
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
            if not self.wait(self.duration):
                self.request_stop("duration")
        finally:
            self.stop()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        return self.reason or "stopped"

    def _on_signal(self, signum: int, _frame: Any) -> None:
        self.request_stop(signal.Signals(signum).name)

    # -- threads --

    def _capture(self) -> None:
        backoff = self.reopen_range[0]
        while not self.stopping:
            camera = self._camera
            try:
                assert camera is not None
                for frame in camera.frames():
                    if self.stopping:
                        return
                    self.stats.captured += 1
                    if self.stats.first_frame_timestamp is None:
                        self.stats.first_frame_timestamp = frame.timestamp
                    before = self._frames.replaced
                    self._frames.put(frame)
                    self.stats.dropped += self._frames.replaced - before
                    backoff = self.reopen_range[0]
                if not self.stopping:
                    self.request_stop("camera ended")
                return
            except CameraLost as e:
                if self.stopping:
                    return
                self.stats.camera_lost += 1
                log.warning("camera lost (%s); re-opening with backoff", e)
            except Exception as e:  # an unexpected camera error ends the run visibly
                if not self.stopping:
                    log.exception("camera failed")
                    self.error = e
                    self.request_stop("camera error")
                return
            backoff = self._reopen(backoff)

    def _reopen(self, backoff: float) -> float:
        with self._camera_lock:
            if self._camera is not None:
                self._camera.close()
                self._camera = None
        while not self.stopping:
            if self._stop.wait(backoff):
                return backoff
            try:
                camera = self.open_camera()
            except Exception as e:
                backoff = min(backoff * 2, self.reopen_range[1])
                log.warning("camera re-open failed (%s); next try in %.1f s", e, backoff)
                continue
            with self._camera_lock:
                if self.stopping:
                    camera.close()
                    return backoff
                self._camera = self._last_camera = camera
            self.stats.camera_reopens += 1
            log.info("camera re-opened")
            return backoff
        return backoff

    def _process(self) -> None:
        while not self.stopping:
            frame = self._frames.take(0.2)
            if frame is None:
                continue
            try:
                result = self.pipeline.process(frame)
            except Exception as e:
                self.stats.pipeline_errors += 1
                log.exception("pipeline failed on frame %d", frame.seq)
                self.error = e
                self.request_stop("pipeline error")
                return
            sample = Sample.from_result(result, calibrating=self.pipeline.take is not None)
            self.stats.processed += 1
            self.stats.faces += result.face
            self._note_latency(frame)
            for hook in self.hooks:
                try:
                    hook(frame, result, sample)
                except Exception:
                    self.stats.hook_errors += 1
                    log.exception("frame hook %r failed", hook)
            for out in self.outputs:
                out.send(sample)

    def _note_latency(self, frame: Frame) -> None:
        lat = self.clock() - frame.timestamp
        if not 0 <= lat < 60:  # not a monotonic-clock camera (a video position): skip
            return
        self._latency_sum += lat
        self._latency_n += 1
        self.stats.latency_s_mean = self._latency_sum / self._latency_n
        self.stats.latency_s_max = max(self.stats.latency_s_max or 0.0, lat)

    # -- reporting --

    def report(self) -> dict[str, Any]:
        camera = self._camera_stats()
        return {
            "reason": self.reason,
            "run": asdict(self.stats),
            **({"camera": camera} if camera else {}),
            "outputs": {o.name: o.stats() for o in self.outputs},
        }

    def _camera_stats(self) -> dict[str, Any]:
        stats = getattr(self._last_camera, "stats", None)
        return stats() if callable(stats) else {}

    def summary(self) -> str:
        s = self.stats
        parts = [
            f"{s.captured} frames captured, {s.processed} processed, {s.dropped} dropped, "
            f"{s.faces} with a face"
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
