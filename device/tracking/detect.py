"""Face detectors: OpenCV LBP (the seed's), OpenCV Haar, dlib HOG, MediaPipe's BlazeFace.
Each returns boxes (x, y, w, h) in the image's pixels; `largest` picks the one face we track."""

from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from device.core.errors import ModelError
from device.tracking.mesh import Roi, TfliteModel, crop_tensor, find_model

Box = tuple[int, int, int, int]

LBP_CASCADE_DIRS = (
    Path("/usr/share/opencv4/lbpcascades"),
    Path("/usr/share/opencv/lbpcascades"),
    Path("/usr/local/share/opencv4/lbpcascades"),
)
LBP_CASCADE = "lbpcascade_frontalface.xml"
HAAR_CASCADE = "haarcascade_frontalface_default.xml"
DETECTORS = ("lbp", "haar", "hog", "blazeface")
BLAZEFACE_RANGES = ("short", "full")


class FaceDetector(Protocol):
    name: str
    # True: detect() wants the frame in colour (BGR) where the frame has it, not its grey
    takes_color: bool

    def detect(self, gray: np.ndarray) -> list[Box]: ...


class CascadeDetector:
    """OpenCV cascade with the seed's parameters by default (scale factor 1.2)."""

    takes_color = False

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
        return [(int(x), int(y), int(w), int(h)) for x, y, w, h in found]


class HogDetector:
    """dlib's frontal-face HOG detector (upsample 0: faces of 80 px and up)."""

    name = "hog"
    takes_color = False

    def __init__(self, upsample: int = 0) -> None:
        import dlib

        self._detector = dlib.get_frontal_face_detector()
        self.upsample = upsample

    def detect(self, gray: np.ndarray) -> list[Box]:
        rects = self._detector(gray, self.upsample)
        return [(r.left(), r.top(), r.width(), r.height()) for r in rects]


@dataclass(frozen=True)
class Detection:
    """One BlazeFace face: its box (image px), score, and six keypoints (6, 2) image px in
    MediaPipe's order: the subject's right eye, left eye, nose tip, mouth, right ear tragion,
    left ear tragion (a non-mirrored camera shows the right eye on the image's left)."""

    box: Box
    score: float
    keypoints: np.ndarray


# The two models' anchor layouts (MediaPipe's SSD anchors with fixed size, offset 0.5): per
# grid of stride s over the N x N input, `per_cell` anchors at each cell's centre, and the
# scale of their raw outputs (the input size), with the score threshold MediaPipe uses.
@dataclass(frozen=True)
class BlazeFaceSpec:
    model: str  # mesh.MODEL_FILES key
    grids: tuple[tuple[int, int], ...]  # (stride, anchors per cell)
    min_score: float


BLAZEFACE = {
    # layers of strides 8, 16, 16, 16 with two anchors each: the three stride-16 layers share
    # one grid with six anchors a cell; 16*16*2 + 8*8*6 = 896
    "short": BlazeFaceSpec("blazeface_short", ((8, 2), (16, 6)), 0.5),
    "full": BlazeFaceSpec("blazeface_full", ((4, 1),), 0.6),  # 48*48 = 2304
}
NMS_IOU = 0.3  # MediaPipe's suppression threshold (weighted NMS)


@cache
def blazeface_anchors(size: int, grids: tuple[tuple[int, int], ...]) -> np.ndarray:
    """(A, 2) anchor centres in [0, 1] input units, in the models' output order: grid by
    grid, row by row, cell by cell, anchor by anchor."""
    out = []
    for stride, per_cell in grids:
        cells = size // stride
        ys, xs = np.mgrid[0:cells, 0:cells]
        centres = np.stack([(xs.ravel() + 0.5) / cells, (ys.ravel() + 0.5) / cells], axis=1)
        out.append(np.repeat(centres, per_cell, axis=0))
    return np.concatenate(out).astype(np.float32)


def decode_blazeface(
    raw: np.ndarray, logits: np.ndarray, anchors: np.ndarray, size: int, min_score: float
) -> tuple[np.ndarray, np.ndarray]:
    """The candidates above `min_score`: (K, 16) rows of x_centre, y_centre, w, h and six
    keypoints' x, y in [0, 1] input units, and their (K,) scores."""
    scores = 1.0 / (1.0 + np.exp(-np.clip(logits.reshape(-1).astype(np.float64), -100, 100)))
    keep = scores >= min_score
    rows = raw.reshape(-1, 16)[keep] / size
    centres = anchors[keep]
    rows[:, 0:2] += centres
    rows[:, 4:16] += np.tile(centres, 6)
    return rows, scores[keep]


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of one centre-size box `a` (4,) with each of `b` (K, 4)."""
    lo = np.maximum(a[:2] - a[2:4] / 2, b[:, :2] - b[:, 2:4] / 2)
    hi = np.minimum(a[:2] + a[2:4] / 2, b[:, :2] + b[:, 2:4] / 2)
    inter = np.prod(np.clip(hi - lo, 0, None), axis=1)
    return inter / (a[2] * a[3] + b[:, 2] * b[:, 3] - inter + 1e-12)


def weighted_nms(rows: np.ndarray, scores: np.ndarray, iou: float = NMS_IOU) -> list[tuple]:
    """MediaPipe's weighted non-maximum suppression: the best candidate and all that overlap
    it by more than `iou` become one face, their boxes and keypoints averaged by score (the
    anchors of one face vote on where it is), keeping the best score."""
    order = np.argsort(-scores)
    rows, scores = rows[order], scores[order]
    faces = []
    while len(rows):
        group = _iou(rows[0], rows) > iou
        group[0] = True
        w = scores[group]
        faces.append(((rows[group] * w[:, None]).sum(0) / w.sum(), float(scores[0])))
        rows, scores = rows[~group], scores[~group]
    return faces


class BlazeFaceDetector:
    """MediaPipe's BlazeFace (short range: faces within about 2 m, filling a fifth of the frame
    or more; full range: smaller faces too, at twice the cost). The whole frame is letterboxed
    to the model's square input; boxes come back in image pixels with six keypoints. The
    model was trained on colour: give it the BGR frame where there is one (grey works, as
    three equal channels, a little less well)."""

    name = "blazeface"
    takes_color = True

    def __init__(
        self, model_range: str = "short", folder: str | None = None, num_threads: int = 1
    ) -> None:
        if model_range not in BLAZEFACE:
            raise ValueError(f"unknown BlazeFace range {model_range!r}; expected short or full")
        self.spec = BLAZEFACE[model_range]
        self.model_range = model_range
        self.model = TfliteModel(find_model(self.spec.model, folder), num_threads)
        names = self.model.output_names
        self._raw = next(n for n in names if "regress" in n)
        self._logits = next(n for n in names if n != self._raw)
        self.anchors = blazeface_anchors(self.model.size, self.spec.grids)

    def detections(self, image: np.ndarray) -> list[Detection]:
        """The faces in `image` (BGR or grey: mesh.crop_tensor)."""
        h, w = image.shape[:2]
        n = self.model.size
        roi = Roi((w - 1) / 2, (h - 1) / 2, float(max(w, h)))  # letterbox: black bars
        out = self.model.run_filled(
            lambda batch: crop_tensor(
                image, roi, n, -1.0, 1.0, border=cv2.BORDER_CONSTANT, out=batch[0]
            )
        )
        rows, scores = decode_blazeface(
            out[self._raw], out[self._logits], self.anchors, n, self.spec.min_score
        )
        found = []
        for row, score in weighted_nms(rows, scores):
            cx, cy = roi.to_image(row[None, 0:2] * n, n)[0]
            bw, bh = row[2] * roi.side, row[3] * roi.side
            box = (int(round(cx - bw / 2)), int(round(cy - bh / 2)), int(round(bw)), int(round(bh)))
            keypoints = roi.to_image(row[4:16].reshape(6, 2) * n, n).astype(np.float32)
            found.append(Detection(box, score, keypoints))
        return found

    def detect(self, image: np.ndarray) -> list[Box]:
        return [d.box for d in self.detections(image)]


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


def _shipped_cascades() -> Path:
    """The cascades the OpenCV wheel ships (cv2.data, which cv2's stubs lack)."""
    return Path(cv2.data.haarcascades)  # type: ignore[attr-defined]


def make_detector(
    name: str,
    cascade_path: str | None = None,
    scale_factor: float = 1.2,
    blazeface_range: str = "short",
    mesh_models: str | None = None,
) -> FaceDetector:
    if name == "lbp":
        return CascadeDetector("lbp", find_lbp_cascade(cascade_path), scale_factor)
    if name == "haar":
        path = Path(cascade_path) if cascade_path else _shipped_cascades() / HAAR_CASCADE
        return CascadeDetector("haar", path, scale_factor)
    if name == "hog":
        return HogDetector()
    if name == "blazeface":
        return BlazeFaceDetector(blazeface_range, mesh_models)
    raise ValueError(f"unknown detector {name!r}; expected one of {', '.join(DETECTORS)}")


# Where dlib's HOG detector puts its box around a face the LBP cascade found: its centre
# (dx, dy) from the LBP box's, and its side, in LBP box widths. dlib's 68-point model was
# trained on HOG boxes, so the seed profile's fit gets one. The mean over the 46 of the first
# 60 development faces (../shared/devdata/faces, by name) both detectors found; the other 60
# gave (-0.001, 0.074, 0.915), the astronaut (-0.007, 0.071, 0.850). dlib's error from the
# mapped box: 6.15% of the outer-eye distance on either half (6.30 / 6.22 from the LBP box).
LBP_TO_HOG = (0.002, 0.074, 0.945)


def mapped_box(box: Box, mapping: tuple[float, float, float]) -> Box:
    """`box` moved and scaled by (dx, dy, side) in its widths: another detector's box."""
    x, y, w, h = box
    dx, dy, side = mapping
    cx, cy, s = x + w / 2 + dx * w, y + h / 2 + dy * w, side * w
    return (int(round(cx - s / 2)), int(round(cy - s / 2)), int(round(s)), int(round(s)))


def largest(boxes: list[Box]) -> Box | None:
    """The one face we track when several are in view: the largest."""
    return max(boxes, key=lambda b: b[2] * b[3], default=None)
