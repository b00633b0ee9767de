"""The progress lines long commands write on stderr (device/progress.py), on a fake clock."""

import io

from device.core.progress import Progress, format_line


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_line_has_done_of_total_rate_and_time_left():
    line = format_line("synth calib-test", 120, 571, 40.0, "frames")
    assert line == "synth calib-test: 120/571 frames (21%), 3.0 frames/s, 2:30 left"
    assert format_line("track", 50, None, 10.0, "frames") == "track: 50 frames, 5.0 frames/s"


def test_a_pipe_gets_a_line_per_interval_and_a_closing_line():
    out, clock = io.StringIO(), Clock()
    progress = Progress("accuracy", 100, stream=out, interval=2.0, clock=clock)
    for i in range(100):
        clock.t = (i + 1) * 0.125  # 8 frames/s: a line every 16 frames
        progress.update(i + 1)
    progress.done()
    lines = out.getvalue().splitlines()
    assert len(lines) == 6 + 1
    assert lines[0] == "accuracy: 16/100 frames (16%), 8.0 frames/s, 0:10 left"
    assert lines[-1] == "accuracy: 100/100 frames (100%) in 0:12"


def test_a_short_run_stays_quiet_and_wrap_counts_items():
    out, clock = io.StringIO(), Clock()
    assert list(Progress("track", 3, stream=out, clock=clock).wrap("abc")) == ["a", "b", "c"]
    assert out.getvalue() == ""  # faster than one interval: no progress needed


def test_facear_progress_0_turns_it_off(monkeypatch):
    monkeypatch.setenv("FACEAR_PROGRESS", "0")
    out, clock = io.StringIO(), Clock()
    progress = Progress("synth", 10, stream=out, interval=1.0, clock=clock)
    for i in range(10):
        clock.t += 1.0
        progress.update(i + 1)
    progress.done()
    assert out.getvalue() == ""
