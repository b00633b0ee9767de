"""The calibration takes of the service: the one owner of a take's state.

Three threads meet here, each with one part:
- any thread (a trigger, the control socket, the web console, a signal handler) asks for a
  take: `request` answers at once (an Outcome) and queues the request;
- the main thread acts on the queue (`handle_requests`: a take begins on the processing
  thread, the pipeline being changed only there) and saves finished takes (`persist`);
- the processing thread reports how a take went (`on_take`: the run loop's take listener,
  and the take's beginning).
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from typing import Any

from device.core.calibration import Calibration, Requirements
from device.core.profiles import requirements
from device.service.config import Config
from device.service.loop import RunLoop
from device.service.status import CalibrationProgress, CalibrationStatus
from device.service.store import CalibrationStore
from device.service.take import Outcome, Request, TakeEvent, TakeFailed, TakeFinished, TakeStarted
from device.tracking.pipeline import Pipeline

log = logging.getLogger("facear.run")


def requirements_for(cfg: Config) -> Requirements:
    """What a calibration must fit: the config's profile and landmarks."""
    return requirements(cfg.tracking.profile, cfg.tracking.landmarks)


class Calibrator:
    def __init__(
        self, store: CalibrationStore, clock: Callable[[], float], wake: Callable[[], None]
    ) -> None:
        self.store = store
        self.clock = clock
        self.wake = wake  # wakes the main thread
        self.loop: RunLoop | None = None
        self.takes = 0  # completed takes
        self.take_started_at: float | None = None
        self.take_source: str | None = None
        self.last_take_s: float | None = None
        self.source: str | None = None  # where the calibration in use came from
        self.has_defaults = False  # the profile has built-in defaults
        self._pending = False  # requested, not begun yet
        self._requests: deque[Request] = deque()
        self._finished: deque[Calibration] = deque()

    def attach(self, loop: RunLoop) -> None:
        self.loop = loop
        loop.take_listeners.append(self.on_take)

    def use_pipeline(self, pipeline: Pipeline) -> None:
        """A new pipeline (at start or a reload): does its profile have defaults?"""
        self.has_defaults = pipeline.profile.default_calibration() is not None

    @property
    def calibrating(self) -> bool:
        return self._pending or (self.loop is not None and self.loop.pipeline.take is not None)

    # -- any thread --

    def request(self, source: str, wake: bool = True) -> Outcome:
        """Ask for a take (a signal handler with wake=False: this thread may be in the main
        loop's wait)."""
        if self.calibrating:
            self._requests.append(Request(source, Outcome.BUSY))  # logged by the main thread
            return Outcome.BUSY
        self._pending = True
        self._requests.append(Request(source, Outcome.ACCEPTED))
        if wake:
            self.wake()
        return Outcome.ACCEPTED

    def ignore(self, source: str) -> None:
        """A request the config turns off (SIGUSR1 with triggers.signal = false)."""
        self._requests.append(Request(source, Outcome.IGNORED))

    # -- the main thread --

    def handle_requests(self, samples: int) -> None:
        while self._requests:
            self._handle(self._requests.popleft(), samples)

    def _handle(self, request: Request, samples: int) -> None:
        loop = self.loop
        assert loop is not None
        if request.outcome is Outcome.IGNORED:
            log.info("%s ignored (triggers.signal = false)", request.source)
            return
        if request.outcome is Outcome.BUSY:
            progress = loop.pipeline.calibration_progress
            at = f"{progress[0]}/{progress[1]}" if progress else "starting"
            log.info("%s: a calibration take is already running (%s)", request.source, at)
            return

        def begin() -> None:
            pipeline = loop.pipeline
            if pipeline.take is None:
                self.start_take(pipeline, samples, request.source)
            self._pending = False

        log.info(
            "calibration requested (%s): look at the camera and pull faces; %d samples",
            request.source,
            samples,
        )
        loop.call_soon(begin)

    def persist(self) -> None:
        """Save the takes that finished (the store's error is shown in the status)."""
        while self._finished:
            self._save(self._finished.popleft())

    def _save(self, calibration: Calibration) -> None:
        took = self.clock() - self.take_started_at if self.take_started_at else None
        self.last_take_s = took
        log.info(
            "calibration complete (%s): %d samples%s",
            self.take_source,
            calibration.samples,
            f" in {took:.1f} s" if took is not None else "",
        )
        if self.store.save(calibration):
            self.source = str(self.store.path)
        elif self.store.path is None:
            log.info("calibration not persisted: no service.state_dir or $STATE_DIRECTORY")

    def drop_misfit(self, why: str) -> None:
        """The calibration in use does not fit a reloaded config: a saved file is set aside,
        the user's own (--calibration) stays where it is."""
        if self.source == str(self.store.path):
            self.store.reject(why)
        else:
            log.warning("not using the calibration: %s", why)
        self.source = None

    def reset(self, source: str) -> tuple[bool, str]:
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
        self.source = None
        what = "defaults" if self.has_defaults else "uncalibrated (this profile has no defaults)"
        log.info(
            "calibration reset (%s): %s%s",
            source,
            what,
            f"; the saved one kept as {kept}" if kept else "",
        )
        return True, what

    # -- the processing thread (or the start, before the loop runs) --

    def start_take(self, pipeline: Pipeline, samples: int, source: str) -> None:
        pipeline.start_calibration(samples)
        self.on_take(TakeStarted(source, samples))

    def on_take(self, event: TakeEvent) -> None:
        if isinstance(event, TakeStarted):
            self.take_started_at, self.take_source = self.clock(), event.source
        elif isinstance(event, TakeFinished):
            # counted here, with the take's end, not when the main thread saves it: a status
            # read in between must not show a finished take that produced nothing
            self.takes += 1
            self._finished.append(event.calibration)
            self.wake()
        elif isinstance(event, TakeFailed):
            pass  # the pipeline or the reload has said why; nothing to save

    # -- reporting --

    def progress(self, samples: int) -> CalibrationProgress:
        """`samples`: what a requested take that has not begun yet will collect."""
        if self.loop is None:
            return CalibrationProgress("starting", 0, 0)
        pipeline = self.loop.pipeline
        progress = pipeline.calibration_progress
        if progress is not None or self._pending:
            collected, needed = progress or (0, samples)
            state = "calibrating"
        else:
            collected = needed = 0
            state = (
                "calibrated"
                if pipeline.calibration is not None
                else "defaults"
                if self.has_defaults
                else "uncalibrated"
            )
        return CalibrationProgress(state, collected, needed, self.takes)

    def status(self, samples: int) -> CalibrationStatus | None:
        if self.loop is None:
            return None
        store = self.store
        return CalibrationStatus(
            progress=self.progress(samples),
            source=self.source,
            file=str(store.path or "") or None,
            saved=store.saved_at,
            error=store.error,
            rejected=str(store.rejected) if store.rejected else None,
            last_take_s=round(self.last_take_s, 2) if self.last_take_s else None,
            take_source=self.take_source,
        )

    def doc(self, samples: int) -> dict[str, Any]:
        """The calibration in use: its per-shape ranges, or the profile's defaults."""
        progress = self.progress(samples)
        pipeline = self.loop.pipeline if self.loop is not None else None
        current = pipeline.calibration if pipeline is not None else None
        defaults = pipeline.profile.default_calibration() if pipeline is not None else None
        used = current or defaults
        return {
            **progress.to_json(),
            "source": self.source if current is not None else "defaults",
            "calibration": used.to_json() if used is not None else None,
        }
