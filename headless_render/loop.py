"""The renderer thread: the newest weights in, frames out to sinks, at its own rate.

The tracker calls `submit(weights, rotation)` whenever it has a result; that only replaces
the pending pose (a newest-value slot). The render thread wakes at `fps`, renders the
newest pose if it changed (and re-sends the last frame once a second otherwise, so stream
clients and V4L2 readers keep getting frames), and offers the frame to every sink. Each
sink has its own thread and a one-frame slot: a sink still busy with an older frame has
that pending frame replaced and counted as dropped, so a slow sink never stalls the
renderer nor the other sinks, and the renderer never stalls the tracker.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from device.core.priority import lower_this_thread

from .blendshapes import RigError

log = logging.getLogger(__name__)


class Sink(Protocol):
    """A sink may also have `wants_frames() -> bool` (a stream nobody watches says False:
    the renderer then idles); one without it always wants frames."""

    name: str

    def write(self, frame: np.ndarray, index: int) -> None: ...

    def close(self) -> None: ...


class LatestSlot:
    """One value; `put` replaces it, `take` waits for a newer one than the caller saw."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._value: Any = None
        self._seq = 0
        self.replaced = 0  # values put while one was pending (never taken)
        self._taken = 0

    def put(self, value: Any) -> None:
        with self._cond:
            if self._seq > self._taken:
                self.replaced += 1
            self._value = value
            self._seq += 1
            self._cond.notify_all()

    def take(self, after: int, timeout: float | None = None) -> tuple[int, Any]:
        """(seq, value) once seq > after, or (after, None) on timeout."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._seq > after, timeout):
                return after, None
            self._taken = self._seq
            return self._seq, self._value

    def peek(self) -> tuple[int, Any]:
        with self._cond:
            return self._seq, self._value


class SinkRunner:
    """A sink on its own thread, fed through a one-frame slot."""

    def __init__(self, sink: Sink) -> None:
        self.sink = sink
        self.name = getattr(sink, "name", type(sink).__name__)
        self.slot = LatestSlot()
        self.written = 0
        self.errors = 0
        self.last_error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"sink-{self.name}", daemon=True)
        self._thread.start()

    @property
    def dropped(self) -> int:
        return self.slot.replaced

    def offer(self, frame: np.ndarray, index: int) -> None:
        self.slot.put((frame, index))

    def wants_frames(self) -> bool:
        wants = getattr(self.sink, "wants_frames", None)
        return bool(wants()) if callable(wants) else True

    def _run(self) -> None:
        seen = 0
        last_log = 0.0
        while not self._stop.is_set():
            seen, item = self.slot.take(seen, timeout=0.2)
            if item is None:
                continue
            frame, index = item
            try:
                self.sink.write(frame, index)
                self.written += 1
            except Exception as e:  # a sink failing must not end the renderer
                self.errors += 1
                self.last_error = f"{type(e).__name__}: {e}"
                now = time.monotonic()
                if now - last_log > 30:
                    log.warning("render sink %s: %s", self.name, self.last_error)
                    last_log = now

    def close(self, timeout: float = 2.0) -> None:
        self._stop.set()
        self._thread.join(timeout)
        try:
            self.sink.close()
        except Exception as e:
            log.warning("render sink %s: close: %s", self.name, e)

    def stats(self) -> dict[str, Any]:
        return {
            "written": self.written,
            "dropped": self.dropped,
            "errors": self.errors,
            "last_error": self.last_error,
        }


@dataclass(frozen=True)
class Pose:
    weights: Mapping[str, float]
    rotation: tuple[float, float, float]


class RenderLoop:
    """Owns the GL context (made in its thread), the renderer and the sink runners."""

    def __init__(
        self,
        rig_factory: Callable[[], Any],
        sinks: list[Sink],
        size: tuple[int, int] = (640, 480),
        fps: float = 30.0,
        backend: str = "auto",
        samples: int = 4,
        antialias: str = "auto",
        resend_interval: float = 1.0,
        renderer_factory: Callable[..., Any] | None = None,
        nice: int = 0,
        process: bool = False,
    ) -> None:
        if fps <= 0:
            raise ValueError("fps must be > 0")
        self.rig_factory = rig_factory
        self.size = size
        self.fps = fps
        self.backend = backend
        self.samples = samples
        self.antialias = antialias
        self.resend_interval = resend_interval
        self.runners = [SinkRunner(s) for s in sinks]
        self.pose = LatestSlot()
        self.rendered = 0
        self.idle_skips = 0  # periods skipped because no sink wanted a frame
        self.gl_description: str | None = None
        self.error: str | None = None
        self.exception: BaseException | None = None
        self._ready = threading.Event()
        self._stop = threading.Event()
        self._renderer_factory = renderer_factory
        self.nice = nice  # added to the render thread's (and its GL workers') nice value
        # render in a child process (headless_render.remote): moderngl holds the GIL while
        # Mesa draws; rig_factory must then be picklable
        self.process = process
        self._thread = threading.Thread(target=self._run, name="renderer", daemon=True)

    def start(self, wait: float | None = 30.0) -> RenderLoop:
        self._thread.start()
        if wait:
            self._ready.wait(wait)
            if self.error:
                raise RuntimeError(self.error)
        return self

    def submit(
        self, weights: Mapping[str, float], rotation: tuple[float, float, float] | None = None
    ) -> None:
        """The tracker's newest result; never blocks."""
        pitch, yaw, roll = rotation if rotation else (0.0, 0.0, 0.0)
        self.pose.put(Pose(dict(weights), (pitch, yaw, roll)))

    def _make_renderer(self) -> Any:
        if self._renderer_factory is not None:
            return self._renderer_factory()
        if self.process:
            from .remote import RemoteRenderer  # noqa: PLC0415 - loads GL in the child only

            return RemoteRenderer(
                self.rig_factory, self.size, self.backend, self.samples, self.antialias
            )
        from .renderer import Renderer  # noqa: PLC0415 - moderngl, only when rendering here

        return Renderer(
            self.rig_factory(), self.size, self.backend, self.samples, antialias=self.antialias
        )

    def _run(self) -> None:
        # before the GL context or the render process: llvmpipe's threads, and a process
        # spawned from this thread, inherit it
        lower_this_thread(self.nice)
        try:
            renderer = self._make_renderer()
        except Exception as e:
            self.exception = e
            self.error = f"renderer: rig: {e}" if isinstance(e, RigError) else f"renderer: {e}"
            log.error("%s", self.error)
            self._ready.set()
            return
        gl = getattr(renderer, "gl", None)
        self.gl_description = gl.describe() if gl is not None else None
        self._ready.set()
        period = 1.0 / self.fps
        seen = 0
        frame: np.ndarray | None = None
        last_sent = 0.0
        next_t = time.monotonic()
        try:
            while not self._stop.is_set():
                seq, pose = self.pose.peek()
                now = time.monotonic()
                if (
                    frame is not None
                    and self.runners
                    and not any(r.wants_frames() for r in self.runners)
                ):
                    self.idle_skips += 1  # nobody watches: no GPU (or llvmpipe CPU) spent
                elif seq != seen or frame is None:
                    p = pose or Pose({}, (0.0, 0.0, 0.0))
                    seen = seq
                    frame = renderer.render(p.weights, p.rotation)
                    self.rendered += 1
                    self._offer(frame)
                    last_sent = now
                elif now - last_sent >= self.resend_interval:
                    self._offer(frame)
                    last_sent = now
                next_t += period
                delay = next_t - time.monotonic()
                if delay < -period:  # fell behind: do not try to catch up
                    next_t = time.monotonic()
                    delay = 0
                if delay > 0:
                    self._stop.wait(delay)
        except Exception as e:
            self.error = f"renderer: {type(e).__name__}: {e}"
            log.error("%s", self.error)
        finally:
            release = getattr(renderer, "release", None)
            if release is not None:
                release()

    def _offer(self, frame: np.ndarray) -> None:
        index = self.rendered
        for r in self.runners:
            r.offer(frame, index)

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)
        for r in self.runners:
            r.close()

    def stats(self) -> dict[str, Any]:
        return {
            "rendered": self.rendered,
            "idle_skips": self.idle_skips,
            "poses_replaced": self.pose.replaced,
            "gl": self.gl_description,
            "error": self.error,
            "sinks": {r.name: r.stats() for r in self.runners},
        }
