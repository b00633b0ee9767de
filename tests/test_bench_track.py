"""`facear bench track INPUT` on a real clip, as a user runs it: both profiles timed on the same
frames, each in its own pinned child process, and `facear track` on the same input."""

import json
import subprocess
import sys

import pytest
from helpers import need_shared

FACEAR = [sys.executable, "-m", "device"]


@pytest.mark.slow  # a real clip through both profiles, twice each
def test_bench_track_times_both_profiles_on_every_frame_of_a_clip() -> None:
    clip = need_shared("devdata", "real_clips", "lp_d0.mp4")  # 78 frames, one face throughout
    done = subprocess.run(
        [*FACEAR, "bench", "track", str(clip), "--json"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    for name in ("seed", "default"):  # what it is doing, as it goes
        assert f"bench: running profile {name} on one CPU" in done.stderr
    report = json.loads(done.stdout)["profiles"]
    for name in ("seed", "default"):
        p = report[name]
        assert p["frames"] == 78, name  # every frame timed: none lost to the hand-off
        assert 0 < p["latency_ms_p50"] <= p["latency_ms_p95"] <= p["latency_ms_p99"], name
        assert p["fps"] > 0 and p["track_process_s"] > 0, name
    # the seed detects on every frame (the paper's LBP); the default tracks from the previous
    # frame's points and runs its detector only to find and re-check the face
    assert report["seed"]["detection_share"] == 1.0
    assert report["default"]["detection_share"] < 0.2
    # frames are decoded as they are timed, not held: the default fits a small board
    assert report["default"]["peak_rss_mb"] < 250
