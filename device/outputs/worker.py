"""Non-blocking delivery: each output owns a writer thread fed through a one-slot mailbox.

The pipeline calls `send(sample)`, which never waits: the newest sample replaces one the
writer has not taken yet (counted as dropped). A slow or dead port stalls only its own thread.
"""

import logging
import math
import threading
import time
from collections import deque
from dataclasses import asdict, dataclass
from typing import Any, Generic, Protocol, TypeVar

from device.outputs.sample import Sample

T = TypeVar("T")
log = logging.getLogger(__name__)


class Mailbox(Generic[T]):
    """One slot, latest value wins."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: T | None = None
        self._full = False
        self._closed = False
        self.replaced = 0  # items overwritten before the reader took them

    def put(self, item: T) -> None:
        with self._cond:
            if self._full:
                self.replaced += 1
            self._item, self._full = item, True
            self._cond.notify()

    def take(self, timeout: float | None = None) -> T | None:
        """The waiting item, waiting up to `timeout` seconds; None on timeout or close."""
        with self._cond:
            if not self._full and not self._closed:
                self._cond.wait(timeout)
            if not self._full:
                return None
            item, self._item, self._full = self._item, None, False
            return item

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()


@dataclass
class Counters:
    sent: int = 0  # frames (or datagrams) written completely
    dropped: int = 0  # samples never written: replaced in the mailbox, port down, timed out
    reconnects: int = 0  # successful re-opens after the port had been lost
    open_failures: int = 0
    write_errors: int = 0
    timeouts: int = 0
    bytes: int = 0
    discards: int = 0  # times what was queued for a port was thrown away (stale poses)
    discarded_bytes: int = 0  # what the driver said was queued then (a pty says 0)


class LatencyWindow:
    """End-to-end latencies of the last `size` frames an output delivered: from the camera's
    capture timestamp to the moment the bytes were written (serial) or the datagram sent
    (OSC), on time.monotonic(). Fed by the writer thread, read by any."""

    def __init__(self, size: int = 1000) -> None:
        self._values: deque[float] = deque(maxlen=size)
        self._lock = threading.Lock()
        self.count = 0

    def add(self, seconds: float) -> None:
        with self._lock:
            self._values.append(seconds)
            self.count += 1

    def summary(self) -> dict[str, float | int] | None:
        """{"frames", "p50_ms", "p95_ms", "p99_ms", "max_ms"} over the window; None if empty."""
        with self._lock:
            values = sorted(self._values)
            count = self.count
        if not values:
            return None
        ms = {f"p{q}_ms": round(1000 * percentile(values, q), 2) for q in (50, 95, 99)}
        return {"frames": count, **ms, "max_ms": round(1000 * values[-1], 2)}


def percentile(ordered: list[float], q: float) -> float:
    """The nearest-rank q-th percentile of an ascending list."""
    return ordered[max(0, math.ceil(q / 100 * len(ordered)) - 1)]


class Output(Protocol):
    """What the run loop needs of an output."""

    name: str

    def start(self) -> None: ...

    def send(self, sample: Sample) -> None: ...

    def close(self, timeout: float = 1.0) -> None: ...

    def stats(self) -> dict[str, Any]: ...


class ThreadedOutput:
    """Base: a mailbox, a writer thread running `_run`, counters, bounded close."""

    name = "output"

    def __init__(self) -> None:
        self.mailbox: Mailbox[Sample] = Mailbox()
        self.counters = Counters()
        self.latency = LatencyWindow()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._main, name=f"out-{self.name}", daemon=True)
            self._thread.start()

    def send(self, sample: Sample) -> None:
        self.mailbox.put(sample)

    def close(self, timeout: float = 1.0) -> None:
        """Stop the writer (which leaves the device safe on its way out), waiting at most
        `timeout` seconds."""
        self._stop.set()
        self.mailbox.close()
        if self._thread is not None:
            self._thread.join(timeout)
            if self._thread.is_alive():
                log.warning("%s: writer did not stop within %.1f s", self.name, timeout)

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def stats(self) -> dict[str, Any]:
        d = asdict(self.counters)
        d["dropped"] += self.mailbox.replaced
        d["latency_ms"] = self.latency.summary()
        return d

    def delivered(self, sample: Sample) -> None:
        """`sample` has just been written out: note its end-to-end latency (when its frame
        has a capture time on the monotonic clock; a video file's position has none)."""
        if sample.captured is None:
            return
        lat = time.monotonic() - sample.captured
        if 0 <= lat < 60:
            self.latency.add(lat)

    def _main(self) -> None:
        try:
            self._run()
        except Exception:  # a writer must never take the service down with it
            log.exception("%s: writer thread failed", self.name)

    def _run(self) -> None:
        raise NotImplementedError
