"""V4L2 capture through ioctl + mmap: ctypes structures for <linux/videodev2.h>, no GPL
dependencies, no OpenCV in the capture path (only an MJPEG camera imports it, to decode).

    from device.v4l2 import open_v4l2_camera
    with open_v4l2_camera("/dev/video0", width=640, height=480, fps=30) as cam:
        for frame in cam.frames():      # Frame(gray, timestamp, seq, color), newest first
            ...

See docs/v4l2.md.
"""

from device.core.frame import CameraLost
from device.v4l2.camera import (
    CaptureSettings,
    CaptureStats,
    Mode,
    V4L2Camera,
    choose_mode,
    open_v4l2_camera,
)
from device.v4l2.listing import DeviceInfo, list_devices
from device.v4l2.node import V4L2Error, VideoNode

__all__ = [
    "CameraLost",
    "CaptureSettings",
    "CaptureStats",
    "DeviceInfo",
    "Mode",
    "V4L2Camera",
    "V4L2Error",
    "VideoNode",
    "choose_mode",
    "list_devices",
    "open_v4l2_camera",
]
