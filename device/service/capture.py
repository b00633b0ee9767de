"""The run loop's capture side: one thread reads the camera as fast as it delivers and keeps
only the newest frame (a one-slot mailbox), so a slow pipeline drops frames instead of falling
behind. A lost camera (CameraLost) is re-opened with exponential backoff; `replace` switches
to another opener (a reload)."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from device.core.frame import Camera, CameraLost, Frame
from device.core.retry import Backoff
from device.outputs.worker import Mailbox
from device.service.status import RunStats

log = logging.getLogger("facear.run")

# the capture thread's end: (why the loop stops, the camera's error if any)
EndCallback = Callable[[str, BaseException | None], None]


class Capture:
    def __init__(
        self,
        open_camera: Callable[[], Camera],
        frames: Mailbox[Frame],
        stats: RunStats,
        *,
        stop: threading.Event,
        reopen: Backoff,
        clock: Callable[[], float],
        beat: Callable[[], None],
        end: EndCallback,
    ) -> None:
        self.open_camera = open_camera
        self.frames = frames
        self.stats = stats
        self.reopen = reopen
        self.clock = clock
        self._stop = stop  # the loop's: set when it stops
        self._beat = beat  # progress, for the loop's health
        self._end = end
        self._camera: Camera | None = None
        self._last: Camera | None = None  # for its counters after close
        self._lock = threading.Lock()
        self._switch = threading.Event()
        # starting, opening, waiting (no frame yet), streaming, lost (re-open backoff), ended
        self.state = "starting"
        self.error: str | None = None
        self.next_reopen_at: float | None = None
        self.last_frame_at: float | None = None

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    @property
    def camera(self) -> Camera | None:
        """The camera opened last (still there after a close: for its name and counters)."""
        return self._last

    @property
    def name(self) -> str:
        return str(getattr(self._camera, "name", "not open yet"))

    def open_first(self, required: bool) -> None:
        """The first open, in the caller: an error is raised if `required`, else the capture
        thread retries with backoff."""
        self.state = "opening"
        try:
            self._camera = self._last = self.open_camera()
            self.state = "waiting"
        except Exception as e:
            if required:
                raise
            self._failed(e)
            log.warning("camera: %s; retrying with backoff", e)

    def replace(self, open_camera: Callable[[], Camera]) -> None:
        """Use another camera opener: the current camera is closed and the new one opened."""
        self.open_camera = open_camera
        self._switch.set()
        self.close()

    def close(self) -> None:
        with self._lock:
            if self._camera is not None:
                self._camera.close()

    def run(self) -> None:
        """The capture thread."""
        self.reopen.reset()
        while not self.stopping:
            self._beat()
            camera = self._camera
            if camera is None:  # not opened at start, or switched by replace
                self._reopen(wait_first=not self._take_switch())
                continue
            try:
                for frame in camera.frames():
                    if self.stopping:
                        return
                    self._deliver(frame)
                if self._switching():
                    continue
                if not self.stopping:
                    self.state = "ended"
                    self._end("camera ended", None)
                return
            except CameraLost as e:
                if self.stopping:
                    return
                if self._switching():
                    continue
                self.stats.camera_lost += 1
                self._failed(e)
                log.warning("camera lost (%s); re-opening with backoff", e)
            except Exception as e:  # an unexpected camera error ends the run visibly
                if self._switching():
                    continue
                if not self.stopping:
                    log.exception("camera failed")
                    self._end("camera error", e)
                return
            self._reopen()

    def _deliver(self, frame: Frame) -> None:
        self._beat()
        self.state = "streaming"
        self.last_frame_at = self.clock()
        self.stats.captured += 1
        if self.stats.first_frame_timestamp is None:
            self.stats.first_frame_timestamp = frame.timestamp
        before = self.frames.replaced
        self.frames.put(frame)
        self.stats.dropped += self.frames.replaced - before
        self.reopen.reset()

    def _failed(self, e: BaseException) -> None:
        self.state = "lost"
        self.error = str(e)

    def _take_switch(self) -> bool:
        if self._switch.is_set():
            self._switch.clear()
            return True
        return False

    def _switching(self) -> bool:
        """The camera ended because replace closed it: drop it, open the new one."""
        if not self._take_switch():
            return False
        with self._lock:
            if self._camera is not None:
                self._camera.close()
            self._camera = None
        self._switch.set()  # seen again at the top: open at once, no backoff
        return True

    def _reopen(self, wait_first: bool = True) -> None:
        with self._lock:
            if self._camera is not None:
                self._camera.close()
                self._camera = None
        wait = self.reopen.delay if wait_first else 0.0
        count = wait_first and self._last is not None  # a re-open after a loss
        while not self.stopping:
            if self._wait_known(wait):
                return
            self._beat()
            self.state = "opening"
            try:
                camera = self.open_camera()
            except Exception as e:
                wait = self.reopen.grow()
                self._failed(e)
                log.warning("camera re-open failed (%s); next try in %.1f s", e, wait)
                continue
            with self._lock:
                if self.stopping:
                    camera.close()
                    return
                self._camera = self._last = camera
            self.next_reopen_at = None
            self.state = "waiting"
            self.error = None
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
            self._beat()
            if self._switch.is_set():
                self._switch.clear()
                break
        return self.stopping
