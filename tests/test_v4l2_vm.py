"""The V4L2 camera layer against the kernel's own vivid driver, inside the qemu VM.

The `vm` fixture (tests/conftest.py) boots once per session and runs every guest check of
hw_sim/vm/checks/; these tests assert on what hw_sim/vm/checks/v4l2.py measured in the guest.
A wrong result fails; only a host where qemu cannot run at all skips.
"""

from itertools import pairwise
from pathlib import Path

import pytest

pytestmark = pytest.mark.vm


def ok(vm, name: str) -> dict:
    r = vm.result(name)
    assert r.ok, r.describe()
    return r.value


def test_guest_is_the_debian_kernel_on_the_read_only_host_root(vm):
    v = ok(vm, "harness_basics")
    assert v["kernel"] == vm.kernel
    assert v["root_mount"][2] == "9p" and "ro" in v["root_mount"][3].split(",")
    assert not v["root_writable"] and v["run_writable"]
    assert Path(v["results_file"]).read_text() == "hello from the guest\n"  # came back to the host


def test_formats_are_negotiated_and_captured(vm):
    v = ok(vm, "v4l2_formats")
    assert {"YUYV", "UYVY", "GREY", "NV12"} <= set(v["offered"])
    per = v["per_format"]
    assert len(per) >= 2
    for name, f in per.items():
        assert f["chosen"] == f"{name} 640x480", f
        assert f["shape"] == [480, 640] and f["dtype"] == "uint8" and f["contiguous"]
        assert all(b > a for a, b in pairwise(f["seqs"])), f["seqs"]
        assert all(b > a for a, b in pairwise(f["timestamps"]))
        # the driver's timestamps are on the guest's monotonic clock, as Frame promises (the
        # wall clock is decades away; the bound leaves a loaded guest room to be slow)
        assert abs(f["age_of_last_s"]) < 60.0
        assert f["stats"]["dropped"] == f["seqs"][-1] - f["seqs"][0] + 1 - len(f["seqs"])
    assert v["auto"]["chosen"].split()[0] in v["offered"]
    assert not v["cv2_imported"]  # the capture path needs numpy only


def test_every_format_gives_the_same_grey_image(vm):
    """vivid draws one test pattern: the luma we take from each memory layout must agree."""
    per = ok(vm, "v4l2_formats")["per_format"]
    yuv = [n for n in ("YUYV", "UYVY", "NV12", "YU12") if n in per]
    assert len(yuv) >= 2
    ref = per[yuv[0]]["profile"]
    assert max(ref) - min(ref) > 50  # the bars are there, not a flat image
    for name in yuv[1:]:
        assert max(abs(a - b) for a, b in zip(ref, per[name]["profile"], strict=True)) <= 1.0, name
    full = [(y - 16) * 255 / 219 for y in ref]  # YUV luma is limited range (16..235)
    if "RGB3" in per:  # our BT.601 weights on full-range RGB give the same image
        assert max(abs(a - b) for a, b in zip(full, per["RGB3"]["profile"], strict=True)) <= 3.0
    if "GREY" in per:
        # vivid computes GREY with Rec. 709 weights, its YUV with BT.601: the white and black
        # bars agree, and the bars keep their order
        grey = per["GREY"]["profile"]
        assert abs(grey[0] - full[0]) <= 3.0 and abs(grey[-1] - full[-1]) <= 3.0
        assert all(b <= a for a, b in pairwise(grey)) and grey[0] - grey[-1] > 150


def test_colour_capture_gives_the_colour_bars(vm):
    """Asked for colour (the mesh backend's config does), each colour format gives vivid's
    bars in colour, the same from each layout; GREY gives none."""
    per = ok(vm, "v4l2_colour")["per_format"]
    colour = [n for n in ("YUYV", "NV12", "YU12", "RGB3") if n in per]
    assert len(colour) >= 2
    for name in colour:
        assert per[name]["color_shape"] == [480, 640, 3] and per[name]["color_dtype"] == "uint8"
        bars = per[name]["bars"]
        assert max(max(b) - min(b) for b in bars) > 150, (name, bars)  # saturated colours
        # vivid's 75% bars: white, yellow, cyan, green, magenta, red, blue, black (BGR here)
        yellow, blue = bars[1], bars[6]
        assert yellow[2] - yellow[0] > 100 and blue[0] - blue[2] > 100, (name, bars)
    ref = per[colour[0]]["bars"]
    for name in colour[1:]:
        diff = max(
            abs(a - b)
            for x, y in zip(ref, per[name]["bars"], strict=True)
            for a, b in zip(x, y, strict=True)
        )
        assert diff <= 12, (name, ref, per[name]["bars"])
    if "GREY" in per:
        assert per["GREY"]["color_shape"] is None and per["GREY"]["gray_shape"] == [480, 640]


def test_cameras_listing_shows_formats_sizes_and_rates(vm):
    listing = ok(vm, "v4l2_formats")["listing"]
    assert "/dev/video0: vivid" in listing and "video capture" in listing
    assert "* YUYV YUYV 4:2:2" in listing
    assert "640x480: 1, 2, 4, 5, 10, 12.5, 15, 25 fps" in listing
    assert "/dev/video1: vivid" in listing and "video output" in listing


def test_capture_rate_sequence_and_drop_counting(vm):
    v = ok(vm, "v4l2_stream")
    fast = v["fast"]
    print(
        f"\nguest capture ({v['mode']}): {fast['frames']} frames in {fast['wall_s']:.1f} s, "
        f"{fast['rate_fps']:.1f} fps by driver timestamps, stats {fast['stats']}"
    )
    assert fast["frames"] >= 10 and fast["seqs_increasing"] and fast["timestamps_increasing"]
    # every frame not delivered shows as a sequence gap, and is counted
    assert fast["stats"]["dropped"] == fast["seq_last"] - fast["seq_first"] + 1 - fast["frames"]
    assert 0 < fast["rate_fps"] <= 25 * 1.05  # the driver's clock honours the 25 fps it set


def test_slow_consumer_gets_the_newest_frame(vm):
    slow = ok(vm, "v4l2_stream")["slow"]
    print(f"\nguest slow consumer: frame ages {slow['ages_s']} s")
    # the consumer sleeps 10 frame intervals between frames: without the drain it would get
    # the buffers the driver had filled in turn, sequence numbers 1 apart; the newest frame is
    # always more than 1 ahead (a loaded guest only makes the gap larger)
    gaps = [b - a for a, b in pairwise(slow["seqs"])]
    assert min(gaps) > 1, slow["seqs"]
    assert slow["dropped"] == slow["gap_total"] > 0
    assert slow["drained"] > 0


def test_controls_change_and_read_back(vm):
    v = ok(vm, "v4l2_controls_and_errors")
    assert v["brightness_range"] == [0, 255, 128]
    assert v["brightness_set"] == v["brightness_read"] == 200
    assert v["mean_at_200"] > v["mean_at_default"] + 20  # the image really got brighter
    assert v["contrast_read"] == 100 and v["gain_read"] == 42
    assert {"brightness", "contrast", "gain"} <= set(v["controls"])


def test_errors_name_the_node_and_what_it_offers(vm):
    e = ok(vm, "v4l2_controls_and_errors")["errors"]
    assert "out of range 0..255" in e["out_of_range"]
    assert "has no control 'no such control'" in e["unknown_control"]
    assert "brightness" in e["unknown_control"]
    assert e["busy"].startswith("/dev/video0: busy")
    assert e["absent"].startswith("/dev/video9: no such device")
    assert "/dev/video0 (vivid-000-vid-cap)" in e["absent"]
    assert e["not_capture"].startswith("/dev/video1: is not a video capture device")
    assert "video output" in e["not_capture"]
    assert "does not offer pixel format MJPG" in e["no_such_format"]
    assert "YUYV (YUYV 4:2:2)" in e["no_such_format"]


def test_disconnect_raises_camera_lost_and_leaks_nothing(vm):
    v = ok(vm, "v4l2_disconnect")
    print(
        f"\nguest disconnect: {v['camera_lost']} after {v['frames_before_loss']} frames; "
        f"reopened: frames {v['after_reopen_seqs']}"
    )
    assert v["fds_after_cycles"] == v["fds_before"] and v["maps_after_cycles"] == 0
    t = v["threaded_close"]  # close() from another thread while frames() waited
    assert t["frames"] > 0 and t["reader_ended"] and t["errors"] == [] and t["closed"]
    assert t["fds"] == v["fds_before"] and t["maps"] == 0
    assert v["maps_while_open"] >= 2  # the buffers really were mapped
    assert v["camera_lost"] and "camera lost" in v["camera_lost"]
    assert v["frames_before_loss"] >= 5
    assert v["camera_closed_itself"]
    assert v["fds_after_loss"] == v["fds_before"] and v["maps_after_loss"] == 0
    assert v["fd_targets_leaked"] == []
    # vivid comes back only once its last user let go: the reopen proves the release
    assert v["after_reopen_seqs"] is not None and len(v["after_reopen_seqs"]) == 3
    assert v["fds_end"] == v["fds_before"] and v["maps_end"] == 0


def test_facear_track_runs_the_pipeline_on_the_v4l2_camera(vm):
    v = ok(vm, "v4l2_track")
    assert v["returncode"] == 0, v["stderr"]
    records = v["records"]
    assert len(records) == 3
    assert records[0]["t"] == 0.0
    assert all(b["t"] > a["t"] and b["frame"] > a["frame"] for a, b in pairwise(records))
    assert "/dev/video0: vivid (vivid)" in v["stderr"]
