"""Offline inputs as cameras: a video file, one image, or a folder of images."""

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from .errors import InputError
from .frame import Camera, Frame

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm"}
DEFAULT_FPS = 30.0


def to_gray(image: np.ndarray) -> np.ndarray:
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


class VideoFile:
    """A video file read with OpenCV. Timestamps are the video position from the first frame
    (from the container, or frame / fps where the container gives none)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.name = str(self.path)
        if not self.path.exists():
            raise InputError(f"{self.path}: no such file or folder")
        self._cap = cv2.VideoCapture(str(self.path))
        ok, first = self._cap.read() if self._cap.isOpened() else (False, None)
        if not ok:
            self._cap.release()
            raise InputError(
                f"{self.path}: not a readable video or image (accepted: a video file OpenCV "
                f"can decode, an image {', '.join(sorted(IMAGE_SUFFIXES))}, or a folder of images)"
            )
        self._first: np.ndarray | None = first
        fps = self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = fps if fps and 1.0 <= fps <= 1000.0 else DEFAULT_FPS
        count = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT))
        self.frame_count = count if count > 0 else None

    def frames(self) -> Iterator[Frame]:
        seq = 0
        while True:
            if self._first is not None:
                image, self._first = self._first, None
            else:
                ok, image = self._cap.read()
                if not ok:
                    return
            yield Frame(to_gray(image), seq / self.fps, seq)
            seq += 1

    def rewind(self) -> None:
        self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)

    def close(self) -> None:
        self._cap.release()


class ImageFiles:
    """One image or every image in a folder (sorted by name), one frame each at `fps`."""

    def __init__(self, paths: list[Path], name: str, fps: float = DEFAULT_FPS) -> None:
        if not paths:
            raise InputError(
                f"{name}: folder holds no images ({', '.join(sorted(IMAGE_SUFFIXES))})"
            )
        self.paths = paths
        self.name = name
        self.fps = fps
        self.frame_count: int | None = len(paths)

    def frames(self) -> Iterator[Frame]:
        for seq, path in enumerate(self.paths):
            image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
            if image is None:
                raise InputError(f"{path}: not a readable image")
            yield Frame(image, seq / self.fps, seq)

    def close(self) -> None:
        pass


def open_input(source: str) -> Camera:
    """A V4L2 node (/dev/videoN), a video file, an image file or a folder of images."""
    if source.startswith("/dev/video"):
        from .v4l2 import open_v4l2_camera  # noqa: PLC0415 - only when a node is named

        return open_v4l2_camera(source)
    path = Path(source)
    if path.is_dir():
        images = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        return ImageFiles(images, str(path))
    if path.suffix.lower() in IMAGE_SUFFIXES and path.is_file():
        return ImageFiles([path], str(path))
    return VideoFile(path)
