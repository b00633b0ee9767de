"""The renderer thread: newest pose only, its own rate, slow sinks drop frames."""

import threading
import time

import helpers
import numpy as np
import pytest
from helpers import wait_until

from headless_render.loop import LatestSlot, RenderLoop


class FakeRenderer:
    def __init__(self) -> None:
        self.poses: list = []

    def render(self, weights, rotation):
        self.poses.append((dict(weights), rotation))
        return np.full((4, 4, 3), len(self.poses) % 256, np.uint8)

    def release(self):
        pass


class Sink:
    def __init__(self, name: str, delay: float = 0.0) -> None:
        self.name = name
        self.delay = delay
        self.frames: list[int] = []
        self.closed = False

    def write(self, frame, index):
        time.sleep(self.delay)
        self.frames.append(index)

    def close(self):
        self.closed = True


def test_latest_slot_keeps_only_the_newest():
    slot = LatestSlot()
    for i in range(5):
        slot.put(i)
    seq, value = slot.take(0, timeout=0.1)
    assert value == 4 and seq == 5
    assert slot.replaced == 4
    assert slot.take(seq, timeout=0.05) == (seq, None)


def test_slow_sink_drops_frames_without_slowing_the_renderer_or_other_sinks():
    """Poses come faster than the renderer's fps and one sink takes 0.25 s a frame: the
    renderer keeps its own pace (never faster than fps), poses are replaced (submit never
    waits), the fast sink gets every frame, the slow one drops. Counted until
    the slow sink has 4 frames; durations are upper bounds on counts, so load cannot fail it."""
    fake = FakeRenderer()
    fast, slow = Sink("fast"), Sink("slow", delay=0.25)
    fps = 50
    loop = RenderLoop(lambda: None, [fast, slow], fps=fps, renderer_factory=lambda: fake)
    loop.start()
    try:
        t0 = time.monotonic()
        i = 0
        while len(slow.frames) < 4 and time.monotonic() - t0 < helpers.GUARD_S:
            loop.submit({"jawOpen": (i % 10) / 10}, (0, i, 0))  # a new pose each 5 ms
            i += 1
            time.sleep(0.005)
        elapsed = time.monotonic() - t0
    finally:
        stats = loop.stats()
        loop.stop()
    rendered = stats["rendered"]
    assert len(slow.frames) >= 4, "the guard ran out"
    assert 0 < rendered <= fps * elapsed + 2, (rendered, elapsed)  # its pace, not the poses'
    assert stats["poses_replaced"] > 0  # the tracker never waits for the renderer
    assert len(fast.frames) >= rendered - 2
    assert rendered >= 2 * len(slow.frames)  # the slow sink did not hold the renderer back
    assert stats["sinks"]["slow"]["dropped"] > 0
    assert slow.frames == sorted(slow.frames)  # always newer frames
    assert fast.closed and slow.closed


def test_renderer_takes_the_newest_pose():
    fake = FakeRenderer()
    gate = threading.Event()

    class Gated(FakeRenderer):
        def render(self, weights, rotation):
            gate.wait(2)
            return fake.render(weights, rotation)

    loop = RenderLoop(lambda: None, [], fps=100, renderer_factory=Gated)
    loop.start()
    try:
        for i in range(20):
            loop.submit({"jawOpen": i / 20})
        gate.set()
        assert wait_until(lambda: fake.poses and fake.poses[-1][0] == {"jawOpen": 19 / 20})
    finally:
        loop.stop()
    assert len(fake.poses) <= 3


def test_unchanged_pose_is_resent_once_a_second_not_rerendered():
    """One pose: its frame is resent every resend_interval (never more often: an upper bound
    on the count by the time it took) and rendered only once."""
    fake = FakeRenderer()
    sink = Sink("s")
    loop = RenderLoop(
        lambda: None, [sink], fps=40, resend_interval=0.2, renderer_factory=lambda: fake
    )
    loop.start()
    try:
        t0 = time.monotonic()
        loop.submit({"jawOpen": 1})
        assert wait_until(lambda: len(sink.frames) >= 4)
        elapsed = time.monotonic() - t0
    finally:
        loop.stop()
    assert len(fake.poses) <= 2
    assert len(sink.frames) <= elapsed / 0.2 + 2, (len(sink.frames), elapsed)


def test_failing_sink_is_counted_and_the_loop_goes_on():
    class Broken(Sink):
        def write(self, frame, index):
            raise OSError("display unplugged")

    good = Sink("good")
    loop = RenderLoop(lambda: None, [Broken("broken"), good], fps=50, renderer_factory=FakeRenderer)
    loop.start()
    try:
        for i in range(10):  # each pose waited for: load cannot merge them
            loop.submit({"jawOpen": i})
            assert wait_until(lambda i=i: len(good.frames) > i)
    finally:
        stats = loop.stats()
        loop.stop()
    assert stats["sinks"]["broken"]["errors"] >= 5
    assert "display unplugged" in stats["sinks"]["broken"]["last_error"]
    assert len(good.frames) >= 5


def test_renderer_start_failure_is_reported():
    def boom():
        raise RuntimeError("no GL here")

    loop = RenderLoop(lambda: None, [], renderer_factory=boom)
    with pytest.raises(RuntimeError, match="no GL here"):
        loop.start()
    loop.stop()


def test_real_renderer_in_its_thread():
    from headless_render.rig import load_rig

    sink = Sink("s")
    loop = RenderLoop(lambda: load_rig("builtin"), [sink], size=(96, 96), fps=20, backend="osmesa")
    loop.start()
    try:
        loop.submit({"jawOpen": 1.0}, (0, 10, 0))
        assert wait_until(lambda: sink.frames)
    finally:
        stats = loop.stats()
        loop.stop()
    assert stats["error"] is None and stats["rendered"] >= 1
    assert stats["gl"].startswith("osmesa")
    assert sink.frames


class Watched(Sink):
    """A sink that wants frames only while `watching` is set (an MJPEG stream's clients)."""

    def __init__(self) -> None:
        super().__init__("watched")
        self.watching = threading.Event()

    def wants_frames(self):
        return self.watching.is_set()


def test_renderer_idles_while_no_sink_wants_frames():
    fake = FakeRenderer()
    sink = Watched()
    loop = RenderLoop(lambda: None, [sink], fps=50, renderer_factory=lambda: fake)
    loop.start()
    try:
        for i in range(10):  # new poses keep coming, nobody watches
            loop.submit({"jawOpen": i / 10})
            time.sleep(0.03)
        assert wait_until(lambda: loop.stats()["idle_skips"] > 5)
        idle_renders = len(fake.poses)
        sink.watching.set()
        for i in range(10):  # each new pose waited for: load cannot merge them
            loop.submit({"jawOpen": (i + 0.5) / 10})
            assert wait_until(lambda i=i: len(fake.poses) > idle_renders + i)
    finally:
        loop.stop()
    assert idle_renders == 1  # the first frame only, so a late viewer has something
    assert len(fake.poses) >= 5 and loop.stats()["idle_skips"] > 5


def test_render_thread_runs_at_a_lower_priority():
    import os

    seen = {}

    class Probe(FakeRenderer):
        def __init__(self):
            super().__init__()
            seen["nice"] = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())

    loop = RenderLoop(lambda: None, [], fps=50, renderer_factory=Probe, nice=5)
    loop.start()
    loop.stop()
    assert seen["nice"] == min(19, os.getpriority(os.PRIO_PROCESS, 0) + 5)


class Keep(Sink):
    """Keeps the frames themselves."""

    def write(self, frame, index):
        self.images = [*getattr(self, "images", []), np.array(frame)]


def test_renderer_in_a_child_process_draws_what_the_thread_draws():
    from functools import partial

    from headless_render.rig import load_rig

    frames = {}
    for process in (False, True):
        sink = Keep("s")
        loop = RenderLoop(
            partial(load_rig, "builtin"),
            [sink],
            size=(96, 96),
            fps=20,
            backend="osmesa",
            process=process,
        )
        loop.start()
        try:
            loop.submit({"jawOpen": 1.0}, (0, 10, 0))
            assert wait_until(lambda s=sink: getattr(s, "images", None))
        finally:
            stats = loop.stats()
            loop.stop()
        assert stats["error"] is None and stats["gl"].startswith("osmesa"), stats
        frames[process] = sink.images[-1]
    assert frames[True].shape == (96, 96, 3) and frames[True].std() > 5
    assert np.abs(frames[True].astype(int) - frames[False]).max() <= 2  # the same renderer


def test_renderer_process_that_cannot_start_says_why(tmp_path):
    from functools import partial

    from headless_render.rig import load_rig

    missing = tmp_path / "no-such-rig.glb"
    loop = RenderLoop(partial(load_rig, str(missing)), [], size=(32, 32), process=True)
    with pytest.raises(RuntimeError, match="no-such-rig"):
        loop.start()
    loop.stop()


def test_render_process_runs_at_the_render_threads_priority_once():
    import multiprocessing as mp
    import os
    from functools import partial

    from headless_render.rig import load_rig

    loop = RenderLoop(
        partial(load_rig, "builtin"), [], size=(32, 32), backend="osmesa", process=True, nice=5
    )
    loop.start()
    try:
        children = mp.active_children()
        assert children, "the renderer runs in a child process"
        nice = os.getpriority(os.PRIO_PROCESS, children[0].pid)
    finally:
        loop.stop()
    assert nice == min(19, os.getpriority(os.PRIO_PROCESS, 0) + 5)  # inherited, not added twice
