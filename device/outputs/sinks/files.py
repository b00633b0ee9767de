"""Image files and video files as render sinks."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from device.core.atomicio import write_atomic

if TYPE_CHECKING:
    import cv2

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
VIDEO_FOURCC = {".avi": "MJPG", ".mp4": "mp4v", ".mkv": "MJPG", ".mov": "mp4v"}


def encode_image(frame: np.ndarray, suffix: str, jpeg_quality: int = 90) -> bytes:
    import cv2  # noqa: PLC0415 - OpenCV only where a frame is encoded

    suffix = suffix.lower()
    if suffix not in IMAGE_SUFFIXES:
        raise ValueError(f"{suffix!r}: expected an image file ending in .png, .jpg or .jpeg")
    params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if suffix != ".png" else []
    ok, buf = cv2.imencode(suffix, np.ascontiguousarray(frame[:, :, ::-1]), params)
    if not ok:
        raise ValueError(f"could not encode {suffix}")
    return buf.tobytes()


class FileSink:
    """PNG or JPEG files. A path with `{n}` (e.g. face-{n:05d}.png) writes one file per
    frame; otherwise the one file is replaced atomically by each new frame (a preview a
    web page or another program can poll)."""

    def __init__(self, path: str, jpeg_quality: int = 90) -> None:
        self.path = path
        self.name = f"file:{path}"
        self.sequence = "{n" in path
        self.suffix = Path(path.replace("{", "").replace("}", "")).suffix.lower()
        if self.suffix not in IMAGE_SUFFIXES:
            raise ValueError(f"{path}: expected an image file ending in .png, .jpg or .jpeg")
        self.jpeg_quality = jpeg_quality
        parent = Path(path).parent
        if not parent.is_dir():
            raise FileNotFoundError(f"{parent}: no such folder")
        self.written = 0

    def target(self, index: int) -> str:
        return self.path.format(n=index) if self.sequence else self.path

    def write(self, frame: np.ndarray, index: int = 0) -> None:
        data = encode_image(frame, self.suffix, self.jpeg_quality)
        target = self.target(index)
        if self.sequence:
            Path(target).write_bytes(data)
        else:
            write_atomic(target, data)
        self.written += 1

    def close(self) -> None:
        pass


class VideoSink:
    """A video file (.avi/.mkv as MJPEG, .mp4/.mov as MPEG-4 part 2), opened on the first
    frame with its size; frames of another size are scaled to it."""

    def __init__(self, path: str, fps: float = 30.0) -> None:
        suffix = Path(path).suffix.lower()
        if suffix not in VIDEO_FOURCC:
            raise ValueError(f"{path}: expected a video file ending in " + ", ".join(VIDEO_FOURCC))
        self.path = path
        self.name = f"video:{path}"
        self.fps = fps
        self.fourcc = VIDEO_FOURCC[suffix]
        self._writer: cv2.VideoWriter | None = None
        self._size: tuple[int, int] | None = None
        self.frames = 0

    def write(self, frame: np.ndarray, index: int = 0) -> None:
        import cv2  # noqa: PLC0415 - OpenCV only where a video is written

        h, w = frame.shape[:2]
        if self._writer is None:
            self._size = (w, h)
            self._writer = cv2.VideoWriter(
                self.path, cv2.VideoWriter.fourcc(*self.fourcc), self.fps, (w, h)
            )
            if not self._writer.isOpened():
                self._writer = None
                raise OSError(f"{self.path}: cannot open a {self.fourcc} video writer")
        if (w, h) != self._size:
            frame = cv2.resize(frame, self._size)
        self._writer.write(np.ascontiguousarray(frame[:, :, ::-1]))
        self.frames += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None
