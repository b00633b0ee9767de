"""What the service tells systemd as it runs: WATCHDOG=1 while the run loop is healthy,
STATUS= (status_line) when it changes, and the frame rate between two status updates."""

from __future__ import annotations

import logging
from collections.abc import Callable

from device.service.notify import Notifier
from device.service.status import Status, status_line

log = logging.getLogger("facear.run")


class Heartbeat:
    def __init__(self, notifier: Notifier, clock: Callable[[], float]) -> None:
        self.notifier = notifier
        self.clock = clock
        self.fps = 0.0
        self.text = ""  # the last STATUS= sent
        self.last_ping = 0.0
        self._fps_mark: tuple[float, int] | None = None
        self._last_status = 0.0
        self._stall_logged: str | None = None

    def watchdog(self, health: str | None, now: float) -> None:
        """WATCHDOG=1 (at about the interval systemd asks for) while `health` is None; a
        stall is logged once, and again when it ends."""
        interval = self.notifier.watchdog_interval
        if health is None:
            if self._stall_logged:
                log.info("loop healthy again")
            self._stall_logged = None
            if interval is not None and now - self.last_ping >= max(interval - 0.2, interval / 2):
                self.notifier.watchdog()
                self.last_ping = now
        elif health != self._stall_logged:
            log.error("loop stalled (%s): not sending WATCHDOG=1", health)
            self._stall_logged = health

    def status_due(self, now: float, interval_s: float) -> bool:
        return now - self._last_status >= interval_s

    def count_frames(self, now: float, processed: int) -> None:
        """The frame rate since the last status update."""
        if self._fps_mark is not None and now > self._fps_mark[0]:
            self.fps = (processed - self._fps_mark[1]) / (now - self._fps_mark[0])
        self._fps_mark = (now, processed)
        self._last_status = now

    def publish(self, snap: Status, force: bool) -> None:
        """STATUS= when the line changed (or forced); a take's progress in the log."""
        text = status_line(snap)
        if text != self.text or force:
            self.notifier.status(text)
            self.text = text
        cal = snap.calibration
        if cal is not None and cal.state == "calibrating" and not force:
            log.info("calibration: %d/%d samples", cal.progress.collected, cal.progress.needed)
