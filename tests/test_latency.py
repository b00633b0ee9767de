"""The outputs' end-to-end latency window and how the service reports it (STATUS=, snapshot,
--stats); the end-to-end check against the servo simulator is in test_run_e2e.py."""

import time

from device.outputs.sample import Sample
from device.outputs.worker import LatencyWindow, ThreadedOutput, percentile
from device.service.status import end_to_end, latency_text


def test_nearest_rank_percentiles_over_the_window():
    window = LatencyWindow(size=100)
    for ms in range(1, 201):  # the first hundred fall out of the window
        window.add(ms / 1000)
    s = window.summary()
    assert s == {"frames": 200, "p50_ms": 150.0, "p95_ms": 195.0, "p99_ms": 199.0, "max_ms": 200.0}
    assert percentile([1.0], 99) == 1.0 and LatencyWindow().summary() is None


def test_only_frames_with_a_monotonic_capture_stamp_count():
    out = ThreadedOutput()
    out.delivered(Sample(seq=0, t=0.0, face=True))  # no stamp
    out.delivered(Sample(seq=1, t=0.0, face=True, captured=3.2))  # a video position
    out.delivered(Sample(seq=2, t=0.0, face=True, captured=time.monotonic() - 0.04))
    s = out.stats()["latency_ms"]
    assert s["frames"] == 1 and 40 <= s["p50_ms"] < 1000


def test_status_line_and_report_name_each_output():
    outputs = {
        "serial:/dev/ttyUSB0": {
            "sent": 9,
            "latency_ms": {
                "frames": 9,
                "p50_ms": 31.6,
                "p95_ms": 48.2,
                "p99_ms": 60.9,
                "max_ms": 61.0,
            },
        },
        "vmc:127.0.0.1:39539": {"sent": 0, "latency_ms": None},
    }
    lat = end_to_end(outputs)
    assert list(lat) == ["serial:/dev/ttyUSB0"]
    assert latency_text(lat) == "latency p50/p95/p99 ms serial:/dev/ttyUSB0 32/48/61"
    assert latency_text({}) == ""
