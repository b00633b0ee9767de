"""Progress of a long command on stderr: frames done of total, rate, time left.

One line every `interval` seconds (a terminal gets it rewritten in place every half second,
a pipe or log a new line every 2 s), so no command waits silently for more than a few
seconds; `done()` prints the closing line. stdout stays the command's output (JSON Lines,
tables). FACEAR_PROGRESS=0 turns it off.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from typing import IO, TypeVar

T = TypeVar("T")


def format_line(what: str, done: int, total: int | None, elapsed: float, unit: str) -> str:
    """'synth calib-test: 120/571 frames (21%), 3.1 frames/s, 2:26 left'."""
    rate = done / elapsed if elapsed > 0 else 0.0
    parts = [f"{what}: {done}/{total} {unit}" if total else f"{what}: {done} {unit}"]
    if total:
        parts[0] += f" ({100 * done / total:.0f}%)"
    parts.append(f"{rate:.1f} {unit}/s")
    if total and rate > 0 and done < total:
        parts.append(f"{_clock((total - done) / rate)} left")
    return ", ".join(parts)


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return (
        f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"
    )


class Progress:
    def __init__(
        self,
        what: str,
        total: int | None,
        unit: str = "frames",
        stream: IO[str] | None = None,
        interval: float | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.what, self.total, self.unit = what, total, unit
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval = interval if interval is not None else (0.5 if self.tty else 2.0)
        self.enabled = os.environ.get("FACEAR_PROGRESS", "1") != "0"
        self.clock = clock
        self.started = self._last = clock()
        self.count = 0
        self._shown = False

    def update(self, done: int | None = None) -> None:
        """`done` frames so far (default: one more than before)."""
        self.count = self.count + 1 if done is None else done
        now = self.clock()
        if now - self._last >= self.interval:
            self._last = now
            self._write(
                format_line(self.what, self.count, self.total, now - self.started, self.unit)
            )

    def done(self) -> None:
        """The closing line (only when a progress line was shown: short runs stay quiet)."""
        if self._shown:
            elapsed = self.clock() - self.started
            line = format_line(self.what, self.count, self.total, elapsed, self.unit)
            self._write(line.split(", ")[0] + f" in {_clock(elapsed)}", end="\n")

    def _write(self, line: str, end: str | None = None) -> None:
        if not self.enabled:
            return
        if self.tty:
            self.stream.write("\r\x1b[K" + line + (end or ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()
        self._shown = True

    def wrap(self, items: Iterable[T]) -> Iterator[T]:
        """Yield `items`, counting each; `done()` at the end."""
        try:
            for item in items:
                yield item
                self.update()
        finally:
            self.done()
