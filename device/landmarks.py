"""Landmark backends producing the 68 iBUG points (0-based) inside a face box.

dlib's shape predictor is the default; its 68-point model ships in the PyPI package
face-recognition-models and in Debian's libdlib-data. It was trained on iBUG 300-W images,
whose terms bar commercial use: a commercial product must bring its own model through the
same interface (OpenCV's FacemarkLBF with a user's lbfmodel.yaml is the other backend here).
"""

from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from .detect import Box
from .errors import ModelError

N_POINTS = 68
LANDMARKERS = ("dlib", "lbf")
DLIB_MODEL = "shape_predictor_68_face_landmarks.dat"
DEBIAN_DLIB_DIR = Path("/usr/share/dlib")
HOW_TO_GET_DLIB = (
    "pip install face-recognition-models (the project's setup does) or apt-get install "
    "libdlib-data, or set tracking.dlib_model to a 68-point shape_predictor .dat file"
)


class Landmarker(Protocol):
    name: str

    def fit(self, gray: np.ndarray, box: Box) -> np.ndarray:
        """(68, 2) float32 points in image pixels for the face in `box`."""
        ...


def find_dlib_model(path: str | None = None) -> Path:
    if path:
        return Path(path)
    try:
        import face_recognition_models

        shipped = Path(face_recognition_models.pose_predictor_model_location())
        if shipped.is_file():
            return shipped
    except ImportError:
        pass
    debian = DEBIAN_DLIB_DIR / DLIB_MODEL
    if debian.is_file():
        return debian
    raise ModelError(f"dlib's 68-point model {DLIB_MODEL} was not found; {HOW_TO_GET_DLIB}")


class DlibLandmarker:
    name = "dlib"

    def __init__(self, model_path: str | None = None) -> None:
        import dlib

        path = find_dlib_model(model_path)
        if not path.is_file():
            raise ModelError(f"dlib model {path} does not exist; {HOW_TO_GET_DLIB}")
        try:
            self._predictor = dlib.shape_predictor(str(path))
        except RuntimeError as e:
            raise ModelError(f"dlib model {path} is unreadable ({e}); {HOW_TO_GET_DLIB}") from None
        self.path = path
        self._dlib = dlib
        probe = self._predictor(np.zeros((64, 64), np.uint8), dlib.rectangle(8, 8, 56, 56))
        if probe.num_parts != N_POINTS:
            raise ModelError(
                f"dlib model {path} gives {probe.num_parts} points, not {N_POINTS}; "
                f"{HOW_TO_GET_DLIB}"
            )

    def fit(self, gray: np.ndarray, box: Box) -> np.ndarray:
        x, y, w, h = box
        shape = self._predictor(gray, self._dlib.rectangle(x, y, x + w, y + h))
        return np.array([(p.x, p.y) for p in shape.parts()], dtype=np.float32)


class LbfLandmarker:
    """OpenCV contrib's FacemarkLBF. No registry ships an lbfmodel.yaml: users bring one."""

    name = "lbf"

    def __init__(self, model_path: str | None) -> None:
        how = "set tracking.lbf_model to a 68-point lbfmodel.yaml trained for OpenCV's FacemarkLBF"
        if not model_path:
            raise ModelError(f"the lbf landmark backend needs a model file; {how}")
        path = Path(model_path)
        if not path.is_file():
            raise ModelError(f"LBF model {path} does not exist; {how}")
        self._facemark = cv2.face.createFacemarkLBF()
        try:
            self._facemark.loadModel(str(path))
        except cv2.error as e:
            raise ModelError(f"LBF model {path} is unreadable ({e.err}); {how}") from None
        self.path = path
        probe = self._fit(np.full((128, 128), 128, np.uint8), (16, 16, 96, 96))
        if probe is not None and probe.shape[0] != N_POINTS:
            raise ModelError(
                f"LBF model {path} gives {probe.shape[0]} points, not {N_POINTS}; {how}"
            )

    def _fit(self, gray: np.ndarray, box: Box) -> np.ndarray | None:
        ok, shapes = self._facemark.fit(gray, np.array([box], dtype=np.int32))
        if not ok or not len(shapes):
            return None
        return np.asarray(shapes[0], dtype=np.float32).reshape(-1, 2)

    def fit(self, gray: np.ndarray, box: Box) -> np.ndarray:
        points = self._fit(gray, box)
        if points is None:
            raise ModelError(f"LBF model {self.path} failed to fit a face")
        return points


def make_landmarker(
    name: str, dlib_model: str | None = None, lbf_model: str | None = None
) -> Landmarker:
    if name == "dlib":
        return DlibLandmarker(dlib_model)
    if name == "lbf":
        return LbfLandmarker(lbf_model)
    raise ValueError(f"unknown landmark backend {name!r}; expected one of {', '.join(LANDMARKERS)}")


class Supersampled:
    """Fits on the face's crop scaled up so the face box is `face_px` wide, then maps the
    points back: sub-pixel landmarks from backends (dlib's Python API) that return whole
    pixels, at the cost of resizing one small crop."""

    def __init__(self, inner: Landmarker, face_px: int = 320, margin: float = 0.3) -> None:
        self.inner = inner
        self.name = inner.name
        self.face_px = face_px
        self.margin = margin

    def fit(self, gray: np.ndarray, box: Box) -> np.ndarray:
        x, y, w, h = (int(round(v)) for v in box)
        scale = max(1.0, self.face_px / max(w, 1))
        m = int(self.margin * max(w, h))
        x0, y0 = max(0, x - m), max(0, y - m)
        x1, y1 = min(gray.shape[1], x + w + m), min(gray.shape[0], y + h + m)
        if x1 - x0 < 8 or y1 - y0 < 8:
            return self.inner.fit(gray, (x, y, w, h))
        crop = cv2.resize(gray[y0:y1, x0:x1], None, fx=scale, fy=scale,
                          interpolation=cv2.INTER_LINEAR)  # fmt: skip
        inner_box = (int((x - x0) * scale), int((y - y0) * scale), int(w * scale), int(h * scale))
        points = self.inner.fit(crop, inner_box).astype(np.float64)
        # a resized pixel centre i maps back to (i + 0.5) / scale - 0.5
        return ((points + 0.5) / scale - 0.5 + (x0, y0)).astype(np.float32)
