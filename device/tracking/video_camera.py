"""A video file played as if it were a live camera (`facear run --camera FILE`, the demo,
the tests' simulated hardware).

The file is its device node: while it is gone (renamed, deleted) the camera is unplugged:
opening fails and frames() raises device.core.frame.CameraLost, until the file is back.

Real-time pacing (each frame is delivered when its moment comes, at `speed` times the
video's rate) or as fast as possible; optional looping; timestamps that keep increasing across
loops (real time: time.monotonic() when the frame is due, like a V4L2 camera's
CLOCK_MONOTONIC stamps; fast: the video position plus the loops before). Frame.seq is the
frame's index in the video (continuing across loops), so skipped frames leave gaps in it, as
V4L2 sequence numbers do.

Like a live camera, it does not wait for a slow reader: a frame already more than two periods
late is skipped (`skipped`). When decoding itself cannot keep up (an overloaded machine), at
most `max_skip` frames in a row are skipped, then the timeline slips (`slipped_s`): the video
plays slower than real time but frames keep coming, each on its own timestamp.

Tests also make it fail like an unplugged camera: `fail_at=SECONDS` of playback, or `lose()` from
any thread, makes frames() raise device.core.frame.CameraLost.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from device.core.errors import InputError
from device.core.frame import CameraLost, Frame
from device.tracking.sources import VideoFile


class VideoCamera:
    def __init__(
        self,
        path: str | Path,
        *,
        realtime: bool = True,
        loop: bool = False,
        speed: float = 1.0,
        drop_late: bool = True,
        fail_at: float | None = None,
        max_skip: int = 2,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if speed <= 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        if not os.path.isfile(path):
            raise InputError(f"{path}: no such video file (unplugged)")
        self.path = Path(path)
        self._video: VideoFile | None = VideoFile(self.path)  # InputError when unreadable
        self.name = f"{self.path} (as a live camera)"
        self.fps = self._video.fps
        self.frame_count = self._video.frame_count
        self.realtime = realtime
        self.loop = loop
        self.speed = speed
        self.drop_late = drop_late
        self.fail_at = fail_at
        self.max_skip = max_skip
        self.slipped_s = 0.0
        self.clock = clock
        self.t0: float | None = None  # clock time of video position 0 (real time only)
        self.delivered = 0
        self.skipped = 0
        self.loops = 0
        self._lost = threading.Event()
        self._closed = threading.Event()
        self._wake = threading.Event()
        self._iterating = False

    def stats(self) -> dict[str, float | int]:
        return {
            "delivered": self.delivered,
            "skipped": self.skipped,
            "loops": self.loops,
            "slipped_s": round(self.slipped_s, 3),
        }

    def lose(self) -> None:
        """Make the camera fail as if unplugged: frames() raises CameraLost."""
        self._lost.set()
        self._wake.set()

    def close(self) -> None:
        """Stop; frames() ends at its next frame or wait (it releases the file itself when
        running, so a reader thread is never pulled from under it)."""
        self._closed.set()
        self._wake.set()
        if not self._iterating and self._video is not None:
            self._video.close()
            self._video = None

    def frames(self) -> Iterator[Frame]:
        self._iterating = True
        try:
            yield from self._frames()
        except _Closed:
            return
        finally:
            self._iterating = False
            if self._closed.is_set() and self._video is not None:
                self._video.close()
                self._video = None

    def _frames(self) -> Iterator[Frame]:
        offset = 0.0  # video time of the loops already played
        first_index = 0  # video frame index of this loop's first frame
        period = 1.0 / self.fps
        streak = 0
        while not self._closed.is_set():
            video = self._video or VideoFile(self.path)
            self._video = video
            last, count = 0.0, 0
            for f in video.frames():
                pos = offset + f.timestamp
                index = first_index + f.seq
                last, count = f.timestamp, f.seq + 1
                self._check(pos)
                if not self.realtime:
                    yield Frame(f.gray, pos, index, f.color)
                    self.delivered += 1
                    continue
                if self.t0 is None:
                    self.t0 = self.clock() - pos / self.speed
                due = self.t0 + pos / self.speed
                late = self.clock() - due
                if late > 2 * period / self.speed and self.delivered:
                    if self.drop_late and streak < self.max_skip:
                        self.skipped += 1
                        streak += 1
                        continue
                    self.t0 += late  # cannot keep up: slip the timeline, keep delivering
                    self.slipped_s += late
                    due += late
                streak = 0
                while (wait := due - self.clock()) > 0:
                    self._wake.wait(wait)
                    self._check(pos)
                yield Frame(f.gray, due, index, f.color)
                self.delivered += 1
            if self._closed.is_set() or not self.loop:
                return
            video.close()
            self._video = None
            self.loops += 1
            offset += last + period
            first_index += count

    def _check(self, pos: float) -> None:
        if self._closed.is_set():
            raise _Closed
        if not self.path.exists():
            self.close()  # the file is let go of, as an unplugged device's node is
            raise CameraLost(f"{self.path}: video file gone (unplugged)")
        if self._lost.is_set():
            raise CameraLost(f"{self.path}: camera lost (simulated unplug)")
        if self.fail_at is not None and pos / self.speed >= self.fail_at:
            raise CameraLost(f"{self.path}: camera lost at {self.fail_at:g} s (simulated)")


class _Closed(Exception):
    pass
