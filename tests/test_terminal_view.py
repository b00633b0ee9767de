import io

import numpy as np

from device.cli.terminal_view import TerminalView, bar, render
from device.tracking.pipeline import TrackResult
from device.tracking.tracker import Observation


def result(weights, rotation=(1.0, -2.0, 3.0)):
    obs = Observation((0, 0, 10, 10), np.zeros((68, 2), np.float32), detected=False)
    return TrackResult(4, 0.13, obs, weights, rotation, True)


def test_bars_are_proportional_and_clamped():
    assert bar(0.5, 10) == "#####....."
    assert bar(1.7, 10) == "#" * 10 and bar(-1, 10) == "." * 10


def test_render_lists_every_shape_with_value_and_rotation():
    lines = render(result({"jawOpen": 0.25}), ["jawOpen", "eyeBlinkLeft"], "status")
    assert lines[0] == "status"
    assert "pitch   +1.0  yaw   -2.0  roll   +3.0 deg" in lines[1]
    assert lines[2].startswith("jawOpen") and lines[2].endswith("0.25")
    assert "#" * 8 + "." in lines[2]
    assert lines[3].startswith("eyeBlinkLeft") and "#" not in lines[3]


def test_non_terminal_output_is_one_line_per_second():
    out = io.StringIO()
    view = TerminalView(out)
    for i in range(60):
        view.show(["status", "angles", "bar"], i / 30)
    assert len(out.getvalue().splitlines()) == 2 and "\x1b" not in out.getvalue()
