"""Face detectors: OpenCV LBP (the seed's), OpenCV Haar, dlib HOG. Each returns boxes
(x, y, w, h) in the image's pixels; `largest` picks the one face we track."""

from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from .errors import ModelError

Box = tuple[int, int, int, int]

LBP_CASCADE_DIRS = (
    Path("/usr/share/opencv4/lbpcascades"),
    Path("/usr/share/opencv/lbpcascades"),
    Path("/usr/local/share/opencv4/lbpcascades"),
)
LBP_CASCADE = "lbpcascade_frontalface.xml"
HAAR_CASCADE = "haarcascade_frontalface_default.xml"
DETECTORS = ("lbp", "haar", "hog")


class FaceDetector(Protocol):
    name: str

    def detect(self, gray: np.ndarray) -> list[Box]: ...


class CascadeDetector:
    """OpenCV cascade with the seed's parameters by default (scale factor 1.2)."""

    def __init__(
        self,
        name: str,
        path: Path,
        scale_factor: float = 1.2,
        min_neighbors: int = 3,
        min_size: int = 30,
    ) -> None:
        if not path.is_file():
            raise ModelError(f"{name} cascade {path} does not exist")
        self.cascade = cv2.CascadeClassifier(str(path))
        if self.cascade.empty():
            raise ModelError(f"{name} cascade {path} could not be loaded (not a cascade XML?)")
        self.name = name
        self.path = path
        self.scale_factor = scale_factor
        self.min_neighbors = min_neighbors
        self.min_size = min_size

    def detect(self, gray: np.ndarray) -> list[Box]:
        found = self.cascade.detectMultiScale(
            gray,
            scaleFactor=self.scale_factor,
            minNeighbors=self.min_neighbors,
            minSize=(self.min_size, self.min_size),
        )
        return [tuple(int(v) for v in box) for box in found]  # type: ignore[misc]


class HogDetector:
    """dlib's frontal-face HOG detector (upsample 0: faces of 80 px and up)."""

    name = "hog"

    def __init__(self, upsample: int = 0) -> None:
        import dlib

        self._detector = dlib.get_frontal_face_detector()
        self.upsample = upsample

    def detect(self, gray: np.ndarray) -> list[Box]:
        rects = self._detector(gray, self.upsample)
        return [(r.left(), r.top(), r.width(), r.height()) for r in rects]


def find_lbp_cascade(path: str | None = None) -> Path:
    if path:
        return Path(path)
    for folder in LBP_CASCADE_DIRS:
        if (folder / LBP_CASCADE).is_file():
            return folder / LBP_CASCADE
    raise ModelError(
        f"the LBP cascade {LBP_CASCADE} was not found in "
        + ", ".join(str(d) for d in LBP_CASCADE_DIRS)
        + "; install Debian's opencv-data (apt-get install opencv-data) or set "
        "tracking.lbp_cascade in the config"
    )


def make_detector(
    name: str, cascade_path: str | None = None, scale_factor: float = 1.2
) -> FaceDetector:
    if name == "lbp":
        return CascadeDetector("lbp", find_lbp_cascade(cascade_path), scale_factor)
    if name == "haar":
        path = Path(cascade_path) if cascade_path else Path(cv2.data.haarcascades) / HAAR_CASCADE
        return CascadeDetector("haar", path, scale_factor)
    if name == "hog":
        return HogDetector()
    raise ValueError(f"unknown detector {name!r}; expected one of {', '.join(DETECTORS)}")


def largest(boxes: list[Box]) -> Box | None:
    """The one face we track when several are in view: the largest."""
    return max(boxes, key=lambda b: b[2] * b[3], default=None)
