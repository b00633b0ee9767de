"""The values that flow from a camera into the pipeline."""

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class Frame:
    """A grey image, its timestamp in seconds (the camera's monotonic clock or the video
    position: never the wall clock) and the source's sequence number."""

    gray: np.ndarray
    timestamp: float
    seq: int


class CameraLost(Exception):
    """The camera went away mid-stream (unplugged, driver error); reopen with backoff."""


class Camera(Protocol):
    """Anything that yields Frames: a V4L2 node, a video file, a folder of images."""

    name: str

    def frames(self) -> Iterator[Frame]: ...

    def close(self) -> None: ...
