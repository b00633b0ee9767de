"""The run loop: camera -> pipeline -> outputs, with threads, timing and recovery.

    capture thread ──(one-slot mailbox: newest frame)──► processing thread ──► outputs
                                                         (pipeline, hooks)     (each its own
                                                                                mailbox+thread)

- The capture thread (capture.py) reads the camera as fast as it delivers and keeps only the
  newest frame, so a slow pipeline drops frames instead of falling behind. A lost camera
  (CameraLost) is re-opened with exponential backoff; the outputs' failsafe meanwhile eases
  servos to neutral.
- The processing thread runs the pipeline on the newest frame, calls the per-frame hooks and
  hands a Sample to every output; `send` never blocks.
- stop() (or SIGTERM/SIGINT in run()) stops both threads and closes the outputs in parallel:
  serial outputs ramp to neutral within their shutdown time (at most 1 s), and the whole stop
  is bounded (about 2 s).

For the service around it (systemd notify and watchdog, calibration triggers and persistence,
SIGHUP reload) the loop also offers: `call_soon(fn)` (run on the processing thread between
frames: the pipeline is not thread-safe), `take_listeners` (a take ended),
`replace_outputs` / `replace_camera` (a reload), `health(stall_s)` (is every thread making
progress or in a known wait?) and `camera_state`. device/service/service.py's `Service` is
`facear run`.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import asdict
from typing import Any

from device.core.frame import Camera, Frame
from device.core.retry import Backoff
from device.outputs.sample import Sample
from device.outputs.worker import Mailbox, Output
from device.service.capture import Capture
from device.service.status import CameraStatus, RunStats, end_to_end
from device.service.take import TakeEvent, TakeFailed, TakeFinished
from device.tracking.pipeline import Pipeline, TrackResult

log = logging.getLogger("facear.run")

FrameHook = Callable[[Frame, TrackResult, Sample], None]
TakeListener = Callable[[TakeEvent], None]

# How long stop() waits beyond its deadline for the capture and processing threads.
LATE_THREAD_S = 5.0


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
        self._threads: list[threading.Thread] = []
        self._latency_sum = 0.0
        self._latency_n = 0
        self._started = False
        self._closed = False
        self._signalled: str | None = None
        self.take_listeners: list[TakeListener] = []  # a take ended (processing thread)
        self._calls: deque[Callable[[], None]] = deque()
        # liveness: when each thread last made progress or was in a known wait
        self.beats = {"capture": clock(), "process": clock()}
        self.capture = Capture(
            open_camera,
            self._frames,
            self.stats,
            stop=self._stop,
            reopen=self.reopen,
            clock=clock,
            beat=lambda: self._beat("capture"),
            end=self._capture_ended,
        )
        self.last_face_at: float | None = None

    # -- control --

    def add_frame_hook(self, hook: FrameHook) -> None:
        """Called on the processing thread after each frame (exceptions are logged)."""
        self.hooks.append(hook)

    def start(self) -> None:
        """Open the camera (errors surface here, in the caller), start outputs and threads."""
        if self._started:
            return
        self.capture.open_first(self.camera_required)
        for out in self.outputs:
            out.start()
        for name, target in (("capture", self.capture.run), ("process", self._process)):
            t = threading.Thread(target=target, name=f"run-{name}", daemon=True)
            t.start()
            self._threads.append(t)
        self._started = True
        until = f", for {self.duration:g} s" if self.duration else ""
        log.info(
            "running: camera %s, %d output(s)%s",
            self.capture.name,
            len(self.outputs),
            until,
        )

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
        self.capture.replace(open_camera)

    # the camera, as the capture thread sees it
    @property
    def camera_state(self) -> str:
        """starting, opening, waiting (no frame yet), streaming, lost (re-open backoff), ended"""
        return self.capture.state

    @property
    def camera_error(self) -> str | None:
        return self.capture.error

    @property
    def next_reopen_at(self) -> float | None:
        return self.capture.next_reopen_at

    @property
    def camera(self) -> Camera | None:
        """The camera opened last (still there after a close: for its name and counters)."""
        return self.capture.camera

    def camera_status(self, now: float) -> CameraStatus:
        state = self.camera_state
        retry = self.next_reopen_at - now if self.next_reopen_at is not None else None
        return CameraStatus(
            state=state,
            name=getattr(self.camera, "name", None),
            lost=self.stats.camera_lost,
            reopens=self.stats.camera_reopens,
            error=self.camera_error,
            retry_in_s=round(max(retry, 0.0), 2) if retry is not None and state == "lost" else None,
        )

    def _capture_ended(self, reason: str, error: BaseException | None) -> None:
        if error is not None:
            self.error = error
        self.request_stop(reason)

    def health(self, stall_s: float) -> str | None:
        """None while every thread makes progress or waits on something known (a frame from
        the camera, a re-open backoff); otherwise what is stuck."""
        if not self._started or self.stopping:
            return None
        now = self.clock()
        for name, beat in self.beats.items():
            if now - beat > stall_s:
                return f"{name} thread stalled for {now - beat:.1f} s"
        for thread in self._threads:
            if not thread.is_alive():
                return f"{thread.name} thread ended"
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
        self.capture.close()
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
            for signum, handler in previous.items():
                signal.signal(signum, handler)
        return self.reason or "stopped"

    def _on_signal(self, signum: int, _frame: Any) -> None:
        self._signalled = signal.Signals(signum).name  # acted on by run(), outside the handler

    # -- the processing thread --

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
            if take is not None and pipeline.take is None:  # the pipeline ended it
                self.report_take(self._take_end(pipeline))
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

    @staticmethod
    def _take_end(pipeline: Pipeline) -> TakeEvent:
        if pipeline.calibration is None:
            return TakeFailed("no sample")
        return TakeFinished(pipeline.calibration)

    def report_take(self, event: TakeEvent) -> None:
        """Tell the take listeners (on the processing thread: the loop's or a call_soon's)."""
        for listener in self.take_listeners:
            try:
                listener(event)
            except Exception:
                self.stats.hook_errors += 1
                log.exception("take listener %r failed", listener)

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
        stats = getattr(self.camera, "stats", None)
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
