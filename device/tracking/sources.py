"""Offline inputs as cameras: a video file, one image, or a folder of images."""

import logging
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from device.core.errors import InputError
from device.core.frame import Camera, Frame
from device.tracking.imagesize import HeaderError, declared_size

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm"}
DEFAULT_FPS = 30.0
# An image whose header declares more pixels than this is refused before it is decoded (a few
# kB of PNG can declare 30000x30000: 900 MB decoded). A 50 MP camera's photo still fits.
MAX_IMAGE_PIXELS = 50_000_000
log = logging.getLogger("facear.sources")


def to_gray(image: np.ndarray) -> np.ndarray:
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def as_frame(image: np.ndarray, timestamp: float, seq: int) -> Frame:
    """A Frame of a decoded image: grey as it is, colour (BGR) kept beside its grey image."""
    if image.ndim == 2:
        return Frame(image, timestamp, seq)
    return Frame(to_gray(image), timestamp, seq, image)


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
        self._warned_short = False

    def frames(self) -> Iterator[Frame]:
        seq = 0
        while True:
            if self._first is not None:
                image, self._first = self._first, None
            else:
                ok, image = self._cap.read()
                if not ok:
                    self._check_length(seq)
                    return
            yield as_frame(image, seq / self.fps, seq)
            seq += 1

    def _check_length(self, frames: int) -> None:
        """Warn (once) when the video ended well before the frame count its container
        declares: a file cut short. A frame or two (1 %) short is the estimate's rounding."""
        declared = self.frame_count
        if declared is None or self._warned_short or declared - frames <= max(2, declared // 100):
            return
        self._warned_short = True
        log.warning(
            "%s: the video ended after %d of the %d frames its container declares (cut short?)",
            self.path,
            frames,
            declared,
        )

    def rewind(self) -> None:
        self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)

    def close(self) -> None:
        self._cap.release()


class ImageFiles:
    """One image or every image in a folder (sorted by name), one frame each at `fps`; a
    frame's seq is the file's place in the folder. In a folder, an image that cannot be read
    (or declares more than MAX_IMAGE_PIXELS) is skipped with a warning and counted in
    `skipped`; a folder with no readable image, or one image that cannot be read, is an
    InputError. `stills`: the images are unrelated photos, each to be tracked on its own
    (Pipeline's stills); with `sequence` they are the numbered frames of one video."""

    def __init__(
        self,
        paths: list[Path],
        name: str,
        fps: float = DEFAULT_FPS,
        folder: bool = True,
        sequence: bool = False,
    ) -> None:
        if not paths:
            raise InputError(
                f"{name}: folder holds no images ({', '.join(sorted(IMAGE_SUFFIXES))})"
            )
        self.paths = paths
        self.name = name
        self.fps = fps
        self.folder = folder
        self.frame_count: int | None = len(paths)
        self.skipped = 0
        self.stills = not sequence

    def frames(self) -> Iterator[Frame]:
        read = 0
        for seq, path in enumerate(self.paths):
            try:
                image = read_image(path)
            except InputError as e:
                if not self.folder:
                    raise
                self.skipped += 1
                log.warning("skipping %s", e)
                continue
            read += 1
            yield as_frame(image, seq / self.fps, seq)
        if read == 0:
            raise InputError(f"{self.name}: none of its {len(self.paths)} images can be read")

    def close(self) -> None:
        pass


def read_image(path: Path) -> np.ndarray:
    """An image file as OpenCV decodes it (BGR, or grey for a grey file: a greyscale PNG or
    a PGM stays one channel); InputError naming it when it cannot be read or its header
    declares more than MAX_IMAGE_PIXELS (checked before anything is decoded)."""
    try:
        with open(path, "rb") as f:

            def read(offset: int, n: int) -> bytes:
                f.seek(offset)
                return f.read(n)

            w, h = declared_size(read)
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror or e})") from None
    except HeaderError as e:
        raise InputError(f"{path}: not a readable image ({e})") from None
    if w * h > MAX_IMAGE_PIXELS:
        limit = MAX_IMAGE_PIXELS // 1_000_000
        raise InputError(
            f"{path}: declares {w}x{h} pixels, more than the {limit} megapixel limit; not decoded"
        )
    # IMREAD_COLOR would copy a grey file's level into three channels; ANYCOLOR keeps it one
    try:
        image = cv2.imread(str(path), cv2.IMREAD_ANYCOLOR)
    except cv2.error:  # a header OpenCV's own checks refuse (a side over 2^20 pixels)
        image = None
    if image is None:
        raise InputError(f"{path}: not a readable image")
    return image


def folder_images(folder: Path) -> list[Path]:
    """The images of a folder (IMAGE_SUFFIXES, any case), sorted by name."""
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def open_input(source: str, color: bool = False, sequence: bool = False) -> Camera:
    """A V4L2 node (/dev/videoN), a video file, an image file or a folder of images. Files
    give colour frames where they hold colour; a V4L2 node converts to colour only with
    `color` (settings.wants_color), as that costs a conversion per frame. Images are
    unrelated stills (`stills`) unless `sequence` says they are frames of one video."""
    if source.startswith("/dev/video"):
        from device.v4l2 import open_v4l2_camera  # noqa: PLC0415 - only when a node is named

        return open_v4l2_camera(source, color=color)
    path = Path(source)
    if path.is_dir():
        return ImageFiles(folder_images(path), str(path), sequence=sequence)
    if path.suffix.lower() in IMAGE_SUFFIXES and path.is_file():
        return ImageFiles([path], str(path), folder=False, sequence=sequence)
    return VideoFile(path)
