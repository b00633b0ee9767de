"""Landmark backends producing the 68 iBUG points (0-based) inside a face box.

dlib's shape predictor is the default; its 68-point model ships in the PyPI package
face-recognition-models and in Debian's libdlib-data. It was trained on iBUG 300-W images,
whose terms bar commercial use: a commercial product must bring its own model through the
same interface (OpenCV's FacemarkLBF with a user's lbfmodel.yaml is the other backend here).
`mesh` is MediaPipe's Face Mesh and Iris models (Apache-2.0), its 468 points mapped to the 68
(device/mesh.py, device/mesh68.py).
"""

from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from device.core.errors import ModelError
from device.core.mesh68 import ibug68
from device.core.meshfit import MeshFit
from device.tracking.detect import Box
from device.tracking.mesh import FACE_ROI_SCALE, MeshModels, Roi, roi_from_points

N_POINTS = 68
LANDMARKERS = ("dlib", "lbf", "mesh")
DLIB_MODEL = "shape_predictor_68_face_landmarks.dat"
DEBIAN_DLIB_DIR = Path("/usr/share/dlib")
HOW_TO_GET_DLIB = (
    "pip install face-recognition-models (the project's setup does) or apt-get install "
    "libdlib-data, or set tracking.dlib_model to a 68-point shape_predictor .dat file"
)


class Landmarker(Protocol):
    name: str
    takes_color: bool  # True: fit() wants the frame in colour (BGR) where it has colour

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
    takes_color = False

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
    takes_color = False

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


class MeshLandmarker:
    """Face Mesh + Iris fitted in a detector's box, mapped to the 68 points. The box only
    places the first crop (any detector's box will do: the crop is 1.5x its longer side, as
    MediaPipe crops around a BlazeFace box); a second fit on the crop the first fit's points
    give, turned to the face's roll, is the one returned. The image may be the frame in
    colour (BGR, what the models were trained on) or grey."""

    name = "mesh"
    takes_color = True

    def __init__(self, folder: str | None = None, num_threads: int = 1) -> None:
        self.models = MeshModels(folder, num_threads)

    def fit_mesh(self, image: np.ndarray, box: Box, angle: float = 0.0) -> MeshFit:
        x, y, w, h = box
        first = Roi(x + w / 2, y + h / 2, FACE_ROI_SCALE * max(w, h, 1), angle)
        points, _ = self.models.mesh.fit(image, first)
        return self.models.fit(image, roi_from_points(points))

    def fit(self, image: np.ndarray, box: Box) -> np.ndarray:
        return ibug68(self.fit_mesh(image, box))


def make_landmarker(
    name: str,
    dlib_model: str | None = None,
    lbf_model: str | None = None,
    mesh_models: str | None = None,
) -> Landmarker:
    if name == "dlib":
        return DlibLandmarker(dlib_model)
    if name == "lbf":
        return LbfLandmarker(lbf_model)
    if name == "mesh":
        return MeshLandmarker(mesh_models)
    raise ValueError(f"unknown landmark backend {name!r}; expected one of {', '.join(LANDMARKERS)}")


# A square fitting box in a face's upright frame: (dx, dy) of its centre from the frame's
# centre and its side, in the frame's width units.
UprightBox = tuple[float, float, float]


class Supersampled:
    """Fits on the face's crop scaled up so the face is `face_px` wide (0, or a face already
    that wide: at the frame's own scale), then maps the points back: sub-pixel landmarks
    from backends (dlib's Python API) that return whole pixels, at the cost of resampling one
    small crop."""

    # dlib's features lie within about a tenth of a box beyond it: a wider crop only costs
    # resampling time
    def __init__(self, inner: Landmarker, face_px: int = 320, margin: float = 0.1) -> None:
        self.inner = inner
        self.name = inner.name
        self.face_px = face_px
        self.margin = margin

    def fit(self, gray: np.ndarray, box: Box) -> np.ndarray:
        x, y, w, h = box
        return self.fit_upright(gray, (x + w / 2, y + h / 2), max(w, 1), 0.0, [(0.0, 0.0, 1.0)])[0]

    def fit_upright(
        self,
        gray: np.ndarray,
        centre: tuple[float, float],
        width: float,
        angle: float,
        boxes: list[UprightBox],
    ) -> list[np.ndarray]:
        """Fits in each of `boxes` on one crop of `gray`, rotated by -`angle` (radians) about
        `centre` and scaled so `width` is (at least) `face_px` pixels: one resample serves
        every box, the fit sees an upright face whatever the head's roll, and the boxes sit at
        the same whole pixels of the crop from frame to frame (no rounding of where they sit)."""
        scale = max(1.0, self.face_px / width)
        unit = scale * width  # crop pixels per width unit
        half = max(max(abs(dx), abs(dy)) + side * (0.5 + self.margin) for dx, dy, side in boxes)
        size = int(np.ceil(2 * half * unit))
        c, s = np.cos(angle) * scale, np.sin(angle) * scale
        to_crop = np.array([[c, s, 0.0], [-s, c, 0.0]])
        to_crop[:, 2] = size / 2 - to_crop[:, :2] @ np.asarray(centre, np.float64)
        crop = cv2.warpAffine(gray, to_crop, (size, size), flags=cv2.INTER_LINEAR)
        back = cv2.invertAffineTransform(to_crop)
        fits = []
        for dx, dy, side in boxes:
            x0 = int(round(size / 2 + (dx - side / 2) * unit))
            y0 = int(round(size / 2 + (dy - side / 2) * unit))
            px = int(round(side * unit))
            points = self.inner.fit(crop, (x0, y0, px, px))
            fits.append((points @ back[:, :2].T + back[:, 2]).astype(np.float32))
        return fits
