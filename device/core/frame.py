"""The values that flow from a camera into the pipeline."""

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class Frame:
    """A grey image, its timestamp in seconds (the camera's monotonic clock or the video
    position: never the wall clock), the source's sequence number and, where the source has
    colour, the same image in colour (BGR uint8, OpenCV's order, the size of `gray`; None
    for a grey source such as a GREY camera). The `mesh` backend's models were trained on
    colour and read it when it is there; everything else reads `gray`."""

    gray: np.ndarray
    timestamp: float
    seq: int
    color: np.ndarray | None = None


def image_for(reader: object, gray: np.ndarray, color: np.ndarray | None) -> np.ndarray:
    """The image a detector or landmark model reads of a frame: the colour one (BGR) for a
    model trained on colour (`takes_color`: BlazeFace, the mesh backend) where the frame has
    colour, the grey one otherwise."""
    return color if color is not None and getattr(reader, "takes_color", False) else gray


class CameraLost(Exception):
    """The camera went away mid-stream (unplugged, driver error); reopen with backoff."""


class Camera(Protocol):
    """Anything that yields Frames: a V4L2 node, a video file, a folder of images."""

    name: str

    def frames(self) -> Iterator[Frame]: ...

    def close(self) -> None: ...
