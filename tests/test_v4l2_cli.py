"""What a user sees from the V4L2 layer on a machine without the named camera (this host has
no /dev/video*; the vivid runs are in tests/test_v4l2_vm.py)."""

import json
import subprocess
import sys

import pytest

from device.core.errors import InputError
from device.tracking.sources import open_input
from device.v4l2 import V4L2Error, VideoNode, open_v4l2_camera
from device.v4l2.node import node_names


def facear(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "device", *args], capture_output=True, text=True)


def test_a_named_node_that_does_not_exist_is_a_clear_error():
    absent = "/dev/video97"
    with pytest.raises(V4L2Error, match=r"^/dev/video97: no such device; V4L2 nodes here: "):
        open_v4l2_camera(absent)
    with pytest.raises(InputError):  # through the pipeline's input opener too
        open_input(absent)
    r = facear("track", absent, "--max-frames", "1")
    assert r.returncode == 2
    assert "facear track: error: /dev/video97: no such device" in r.stderr


def test_a_file_that_is_not_a_v4l2_node_is_named():
    with pytest.raises(V4L2Error, match=r"^/dev/null: not a V4L2 device$"):
        VideoNode("/dev/null")
    r = facear("cameras", "/dev/null")
    assert r.returncode == 2 and "/dev/null: not a V4L2 device" in r.stderr
    assert r.stdout == ""


def test_cameras_lists_what_is_there():
    r = facear("cameras", "--json")
    assert r.returncode == 0, r.stderr
    assert [d["path"] for d in json.loads(r.stdout)] == node_names()
    if not node_names():
        r = facear("cameras")
        assert r.returncode == 0 and r.stdout == "no V4L2 devices (no /dev/video* node)\n"


def test_camera_config_section_is_declared():
    from device.service import config
    from device.v4l2.settings import capture_settings

    cfg = config.load(None, {"camera.width": 320, "camera.pixel_format": "YUYV"})
    s = capture_settings(cfg.camera, cfg.tracking.wants_color)
    assert (s.width, s.height, s.pixel_format, s.buffers) == (320, 480, "YUYV", 4)
    with pytest.raises(config.ConfigError, match="camera.pixel_format"):
        config.load(None, {"camera.pixel_format": "H264"})
    cfg = config.load(None, {"camera.controls": ["gain=4", "exposure = 0x20"]})
    assert capture_settings(cfg.camera, cfg.tracking.wants_color).controls == {
        "gain": 4,
        "exposure": 32,
    }
    with pytest.raises(config.ConfigError, match=r"camera.controls = 'gain' is not accepted"):
        config.load(None, {"camera.controls": ["gain"]})
