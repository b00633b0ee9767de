"""Face tracking: where the face is and its 68 landmarks, one frame at a time."""

from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from device.core.face3d import MEAN_FACE, RIGID_POINTS
from device.core.frame import image_for
from device.core.mesh68 import ibug68
from device.core.meshfit import MeshFit
from device.tracking.detect import Box, FaceDetector, largest, mapped_box
from device.tracking.landmarks import Landmarker, MeshLandmarker, Supersampled
from device.tracking.mesh import MIN_PRESENCE, roi_from_points


@dataclass(frozen=True)
class Observation:
    box: Box
    landmarks: np.ndarray  # (68, 2) float32, input-image pixels, as fitted (unsmoothed)
    detected: bool  # True when the detector ran on this frame
    mesh: MeshFit | None = None  # the `mesh` backend's full fit (468 points, eyes, irises)


class FaceTracker(Protocol):
    def track(self, gray: np.ndarray, color: np.ndarray | None = None) -> Observation | None:
        """One frame: its grey image and, where the source has colour, the same image in
        colour (BGR), which the `mesh` backend and BlazeFace read instead of the grey."""
        ...

    def reset(self) -> None: ...


class DetectEveryFrame:
    """The seed's tracker: run the detector on every frame, fit the largest face. With
    `box_map` (detect.LBP_TO_HOG), the fit gets the detector's box moved and scaled to the
    kind of box the landmark model was trained on; the observation keeps the detector's."""

    def __init__(
        self,
        detector: FaceDetector,
        landmarker: Landmarker,
        box_map: tuple[float, float, float] | None = None,
    ) -> None:
        self.detector = detector
        self.landmarker = landmarker
        self.box_map = box_map

    def track(self, gray: np.ndarray, color: np.ndarray | None = None) -> Observation | None:
        box = largest(self.detector.detect(image_for(self.detector, gray, color)))
        if box is None:
            return None
        if isinstance(self.landmarker, MeshLandmarker):
            fit = self.landmarker.fit_mesh(image_for(self.landmarker, gray, color), box)
            return Observation(box, ibug68(fit), detected=True, mesh=fit)
        fit_box = box if self.box_map is None else mapped_box(box, self.box_map)
        return Observation(box, self.landmarker.fit(gray, fit_box), detected=True)

    def reset(self) -> None:
        pass


# The box tracking hands the landmark fit, from the previous points, in jaw widths
# (|p16 - p0|). Its centre comes from the rigid points only: were it the mean of all 68,
# raised brows or an open jaw would move the next box, and the fit would drift with it.
# Whatever detector found the face, the fit wants boxes like those dlib's shape predictor
# was trained on: its HOG detector's, which sit at (-0.028, -0.059) with size 0.904 relative
# to the points they lead to. A box a little larger and higher lets the fit follow raised
# brows and closing lids further (measured on the synthetic video: brow response 0.3 -> 0.5
# of the true movement) for 0.08 px more mean landmark error.
BOX_CENTRE_OFFSET = (-0.038, -0.026)  # from the centroid of face3d.RIGID_POINTS
BOX_SIZE = 1.05
# A fitted shape further than this (RMS, jaw widths) from the mean face after a similarity
# alignment is not a face: the fit is lost. Strong expressions stay well below it.
MAX_SHAPE_RESIDUAL = 0.12
MAX_MISSED_CHECKS = 3
RECHECK_AFTER_MISS = 5  # frames
# (size, extra upward shift) of the boxes whose fits are averaged, jaw widths
BOX_ENSEMBLE = ((0.95, 0.0), (1.1, -0.03), (1.2, -0.06))
_BOX_CENTRE_OFFSET = np.array(BOX_CENTRE_OFFSET)
_RIGID = np.array(RIGID_POINTS)


def face_box(lm: np.ndarray, size: float = BOX_SIZE, dy: float = 0.0) -> tuple[float, ...]:
    """The box (x, y, w, h, sub-pixel) to fit the next frame in, from these landmarks."""
    width = float(np.linalg.norm(lm[16] - lm[0]))
    offset = _BOX_CENTRE_OFFSET + (0.0, dy)
    cx, cy = lm[_RIGID].mean(axis=0) + offset * width
    side = size * width
    return (float(cx - side / 2), float(cy - side / 2), side, side)


UprightFrame = tuple[tuple[float, float], float, float]  # centre, width, roll (radians)


def upright_frame(lm: np.ndarray) -> UprightFrame:
    """The face's own frame from its landmarks: the centroid of the rigid points, the jaw's
    width (|p16 - p0|) and its roll (the angle of p0 -> p16, radians, clockwise on screen)."""
    jaw = lm[16] - lm[0]
    cx, cy = lm[_RIGID].mean(axis=0)
    return (float(cx), float(cy)), float(np.hypot(*jaw)), float(np.arctan2(jaw[1], jaw[0]))


def box_from_landmarks(lm: np.ndarray, size: float = BOX_SIZE, dy: float = 0.0) -> Box:
    x, y, w, h = face_box(lm, size, dy)
    return (int(round(x)), int(round(y)), int(round(w)), int(round(h)))


def shape_residual(lm: np.ndarray, reference: np.ndarray) -> float:
    """RMS distance, in jaw widths, between `lm` and `reference` after the best similarity
    transform (Procrustes): how face-like the fitted shape is. As complex numbers a and b
    (centred, unit norm), the best rotation and scale leave a residual of 1 - |<a, b>|^2."""
    a = lm[:, 0] + 1j * lm[:, 1]
    b = reference[:, 0] + 1j * reference[:, 1]
    a = a - a.mean()
    b = b - b.mean()
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    residual = max(0.0, 1.0 - abs(np.vdot(a, b)) ** 2)
    return float(np.sqrt(residual / len(b)) / abs(b[16] - b[0]))


class _Redetecting:
    """What both tracking modes share: the detector, run on a frame downscaled to
    `detect_width`, again every `redetect_every` frames while a face is followed."""

    def __init__(self, detector: FaceDetector, redetect_every: int, detect_width: int) -> None:
        self.detector = detector
        self.redetect_every = redetect_every
        self.detect_width = detect_width
        self._previous: np.ndarray | None = None
        self._since_detect = 0
        self._missed = 0

    def reset(self) -> None:
        self._previous = None

    def _detect(self, image: np.ndarray, roll_about: np.ndarray | None = None) -> Box | None:
        """The largest face on the downscaled frame (`image`: image_for's); with
        `roll_about` (landmarks), on the frame turned upright about that face first, as the
        detector only finds upright faces (the box comes back axis-aligned, around the same
        centre)."""
        scale = min(1.0, self.detect_width / image.shape[1])
        small = (
            image
            if scale == 1.0
            else cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        )
        turn = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        if roll_about is not None:
            centre, _, angle = upright_frame(roll_about)
            turn = cv2.getRotationMatrix2D(
                (centre[0] * scale, centre[1] * scale), float(np.degrees(angle)), 1.0
            )
            small = cv2.warpAffine(small, turn, small.shape[1::-1], flags=cv2.INTER_LINEAR)
        box = largest(self.detector.detect(small))
        self._since_detect = 0
        if box is None:
            return None
        x, y, w, h = box
        cx, cy = cv2.invertAffineTransform(turn) @ (x + w / 2, y + h / 2, 1.0) / scale
        w, h = w / scale, h / scale
        return (int(round(cx - w / 2)), int(round(cy - h / 2)), int(round(w)), int(round(h)))


class LandmarkTracker(_Redetecting):
    """Tracking mode: detect once, then fit each frame in a box derived from the previous
    frame's landmarks. The detector runs again only when the fit is lost (the shape check)
    or every `redetect_every` frames, and always on a frame downscaled to `detect_width`."""

    def __init__(
        self,
        detector: FaceDetector,
        landmarker: Supersampled,
        redetect_every: int = 30,
        detect_width: int = 320,
    ) -> None:
        super().__init__(detector, redetect_every, detect_width)
        self.landmarker = landmarker
        self._reference = MEAN_FACE[:, :2]

    def _fit(self, gray: np.ndarray, box: Box) -> np.ndarray | None:
        return self._checked(self.landmarker.fit(gray, box))

    def _checked(self, lm: np.ndarray) -> np.ndarray | None:
        return lm if shape_residual(lm, self._reference) <= MAX_SHAPE_RESIDUAL else None

    def _fit_ensemble(self, gray: np.ndarray, previous: np.ndarray) -> np.ndarray | None:
        """The mean of fits from boxes of a few sizes: one box's fit depends on where the box
        sits, and the mean of several is steadier and follows expressions further. The boxes
        sit in the face's upright frame (from the previous landmarks), so a rolled head is
        fitted as an upright one."""
        centre, width, angle = upright_frame(previous)
        boxes = [
            (BOX_CENTRE_OFFSET[0], BOX_CENTRE_OFFSET[1] + dy, size) for size, dy in BOX_ENSEMBLE
        ]
        fits = self.landmarker.fit_upright(gray, centre, width, angle, boxes)
        return self._checked(np.asarray(np.mean(fits, axis=0, dtype=np.float32)))

    def track(self, gray: np.ndarray, color: np.ndarray | None = None) -> Observation | None:
        self._since_detect += 1
        detected: Box | None = None
        seen = image_for(self.detector, gray, color)
        if self._previous is not None and self._since_detect >= self.redetect_every:
            # The background check: is the face still there, and still the one we follow? A
            # frontal detector misses turned or tilted faces that the fit still follows, so
            # only MAX_MISSED_CHECKS misses in a row end the track.
            detected = self._detect(seen, roll_about=self._previous)
            self._missed = 0 if detected is not None else self._missed + 1
            if self._missed:  # look again soon: the face may really have gone
                self._since_detect = self.redetect_every - RECHECK_AFTER_MISS
            if (
                detected is not None
                and not _same_face(detected, box_from_landmarks(self._previous))
                or self._missed >= MAX_MISSED_CHECKS
            ):
                self._previous = None
        if self._previous is not None:
            lm = self._fit_ensemble(gray, self._previous)
            if lm is not None:
                self._previous = lm
                return Observation(box_from_landmarks(lm), lm, detected=detected is not None)
        if detected is None:
            detected = self._detect(seen)
        first = self._fit(gray, detected) if detected else None
        # settle into the tracking-mode fit at once, so re-acquiring does not jump
        lm = self._fit_ensemble(gray, first) if first is not None else None
        self._previous = lm if lm is not None else first
        if self._previous is None or detected is None:
            return None
        return Observation(detected, self._previous, detected=True)


class MeshTracker(_Redetecting):
    """Tracking mode for the `mesh` backend: detect once, then fit each frame's mesh on the
    crop the previous frame's points give (turned to their roll, 1.5x their extent, as
    MediaPipe tracks). The face is lost when the mesh's presence score drops below
    MIN_PRESENCE; the detector finds it again, and re-checks it in the background every
    `redetect_every` frames as LandmarkTracker does (the same rules, on the mapped 68). The
    models read the frame in colour where it has colour (they were trained on RGB)."""

    def __init__(
        self,
        detector: FaceDetector,
        landmarker: MeshLandmarker,
        redetect_every: int = 30,
        detect_width: int = 320,
    ) -> None:
        super().__init__(detector, redetect_every, detect_width)
        self.mesh = landmarker
        self._last_fit: MeshFit | None = None

    def reset(self) -> None:
        self._previous = None
        self._last_fit = None

    def _acquire(self, image: np.ndarray, seen: np.ndarray) -> tuple[Box, MeshFit] | None:
        """A face from the detector (on `seen`, image_for's), fitted on `image` (colour
        or grey). BlazeFace's eye keypoints turn the first crop to the face's roll; other
        detectors' boxes are upright (the second fit turns it)."""
        angle = 0.0
        detections = getattr(self.detector, "detections", None)
        if detections is not None:
            found = detections(seen)
            best = max(found, key=lambda d: d.box[2] * d.box[3], default=None)
            self._since_detect = 0
            if best is None:
                return None
            box = best.box
            eyes = best.keypoints[1] - best.keypoints[0]  # subject's right eye -> left eye
            angle = float(np.arctan2(eyes[1], eyes[0]))
        else:
            detected = self._detect(seen)
            if detected is None:
                return None
            box = detected
        fit = self.mesh.fit_mesh(image, box, angle)
        return (box, fit) if fit.score >= MIN_PRESENCE else None

    def track(self, gray: np.ndarray, color: np.ndarray | None = None) -> Observation | None:
        self._since_detect += 1
        checked = False
        image = image_for(self.mesh, gray, color)
        seen = image_for(self.detector, gray, color)
        if self._last_fit is not None and self._previous is not None:
            if self._since_detect >= self.redetect_every:
                checked = True
                detected = self._detect(seen, roll_about=self._previous)
                self._missed = 0 if detected is not None else self._missed + 1
                if self._missed:
                    self._since_detect = self.redetect_every - RECHECK_AFTER_MISS
                if (
                    detected is not None
                    and not _same_face(detected, box_from_landmarks(self._previous))
                    or self._missed >= MAX_MISSED_CHECKS
                ):
                    self.reset()
            if self._last_fit is not None:
                fit = self.mesh.models.fit(image, roi_from_points(self._last_fit.points))
                if fit.score >= MIN_PRESENCE:
                    return self._keep(fit, detected=checked)
        acquired = self._acquire(image, seen)
        if acquired is None:
            self.reset()
            return None
        box, fit = acquired
        obs = self._keep(fit, detected=True)
        return Observation(box, obs.landmarks, detected=True, mesh=fit)

    def _keep(self, fit: MeshFit, detected: bool) -> Observation:
        lm = ibug68(fit)
        self._last_fit, self._previous = fit, lm
        return Observation(box_from_landmarks(lm), lm, detected=detected, mesh=fit)


def _same_face(detected: Box, tracked: Box) -> bool:
    dx = (detected[0] + detected[2] / 2) - (tracked[0] + tracked[2] / 2)
    dy = (detected[1] + detected[3] / 2) - (tracked[1] + tracked[3] / 2)
    return bool(np.hypot(dx, dy) < 0.5 * tracked[2] and 0.5 < detected[2] / tracked[2] < 2.0)
