"""Face tracking: where the face is and its 68 landmarks, one frame at a time."""

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .detect import Box, FaceDetector, largest
from .landmarks import Landmarker


@dataclass(frozen=True)
class Observation:
    box: Box
    landmarks: np.ndarray  # (68, 2) float32, input-image pixels, as fitted (unsmoothed)
    detected: bool  # True when the detector ran on this frame


class FaceTracker(Protocol):
    def track(self, gray: np.ndarray) -> Observation | None: ...

    def reset(self) -> None: ...


class DetectEveryFrame:
    """The seed's tracker: run the detector on every frame, fit the largest face."""

    def __init__(self, detector: FaceDetector, landmarker: Landmarker) -> None:
        self.detector = detector
        self.landmarker = landmarker

    def track(self, gray: np.ndarray) -> Observation | None:
        box = largest(self.detector.detect(gray))
        if box is None:
            return None
        return Observation(box, self.landmarker.fit(gray, box), detected=True)

    def reset(self) -> None:
        pass
