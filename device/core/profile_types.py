"""What every profile (seed_profile, default_profile) measures and solves, and the
interface the pipeline drives them through."""

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from device.core.calibration import Calibration, CalibrationTake
from device.core.meshfit import MeshFit


@dataclass(frozen=True)
class Measurement:
    """What a profile measured on one frame's smoothed landmarks."""

    smoothed: np.ndarray  # (68, 2) smoothed landmarks
    features: np.ndarray  # one value per profile shape
    rotation: np.ndarray  # the profile's rotation features
    ready: bool  # the smoother has filled: fit for a calibration sample
    still: bool = False  # measured as a still photo on its own (Profile.measure)


@dataclass(frozen=True)
class Solution:
    weights: dict[str, float]  # ARKit names
    rotation: tuple[float, float, float]  # pitch, yaw, roll in degrees (what outputs drive)
    rotation_camera: tuple[float, float, float] | None = None  # the head against the camera
    own_weights: dict[str, float] | None = None  # under the profile's own names (seed)
    unclamped: dict[str, float] | None = None  # weights before clamping to [0, 1] (benches)


class Profile(Protocol):
    name: str
    shapes: tuple[str, ...]
    needs_neutral: bool  # its calibrations must hold a neutral per shape

    def measure(
        self,
        t: float,
        landmarks: np.ndarray,
        gray: np.ndarray,
        mesh: MeshFit | None = None,
        still: bool = False,
    ) -> Measurement:
        """Smooth and measure one frame's landmarks (`gray` is the frame they were fitted
        on, `mesh` the mesh backend's whole fit); ValueError if they cannot be measured.
        `still`: the frame is a photo unrelated to the one before, measured just after a
        reset() (Pipeline's stills): its raw measurement counts as ready (a filter fed one
        still image forever settles on it), and solve() learns no auto neutral from it."""
        ...

    def reset(self) -> None: ...

    def calibrate(self, take: CalibrationTake, landmarks: str) -> Calibration: ...

    def default_calibration(self) -> Calibration | None:
        """What to use before any calibration (None: no weights until calibrated)."""
        ...

    def solve(self, m: Measurement, calibration: Calibration) -> Solution: ...
