"""Profiles: how smoothed landmarks become weights and head rotation.

`seed` is the paper's algorithm exactly. A profile owns its smoothing, its feature
definitions, how a calibration take becomes a Calibration, and the solver.
"""

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from . import seed
from .arkit import SEED_SHAPES, arkit_name
from .calibration import Calibration, CalibrationTake
from .filters import MovingAverage


@dataclass(frozen=True)
class Measurement:
    """What a profile measured on one frame's smoothed landmarks."""

    smoothed: np.ndarray  # (68, 2) smoothed landmarks
    features: np.ndarray  # one value per profile shape
    rotation: np.ndarray  # the profile's rotation features
    ready: bool  # the smoother has filled: fit for a calibration sample


@dataclass(frozen=True)
class Solution:
    weights: dict[str, float]  # ARKit names
    rotation: tuple[float, float, float]  # pitch, yaw, roll in degrees
    own_weights: dict[str, float] | None = None  # under the profile's own names (seed)


class Profile(Protocol):
    name: str
    shapes: tuple[str, ...]

    def measure(self, t: float, landmarks: np.ndarray) -> Measurement: ...

    def reset(self) -> None: ...

    def calibrate(self, take: CalibrationTake, landmarks: str) -> Calibration: ...

    def solve(self, m: Measurement, calibration: Calibration) -> Solution: ...


class SeedProfile:
    """SMA-5 on every landmark, the seven marker pairs over head width, min/max ranges from
    the calibration take, and the 2-D rotation heuristics relative to the take's mean."""

    name = "seed"
    shapes = SEED_SHAPES

    def __init__(self, mirror: bool = False, window: int = 5) -> None:
        self.mirror = mirror
        self.smoother = MovingAverage(window)
        self._arkit = tuple(arkit_name(s, mirror) for s in self.shapes)

    def measure(self, t: float, landmarks: np.ndarray) -> Measurement:
        sm = self.smoother.update(t, landmarks)
        return Measurement(
            sm, seed.pair_features(sm), seed.rotation_features(sm), self.smoother.ready
        )

    def reset(self) -> None:
        self.smoother.reset()

    def calibrate(self, take: CalibrationTake, landmarks: str) -> Calibration:
        f = np.array(take.features)
        r = np.array(take.rotations)
        lo, hi, ref = f.min(axis=0), f.max(axis=0), r.mean(axis=0)
        return Calibration(
            profile=self.name,
            landmarks=landmarks,
            lo=dict(zip(self.shapes, lo.tolist(), strict=True)),
            hi=dict(zip(self.shapes, hi.tolist(), strict=True)),
            rotation_reference=dict(zip(("pitch", "yaw", "roll"), ref.tolist(), strict=True)),
            samples=take.collected,
            mirror=self.mirror,
        )

    def solve(self, m: Measurement, calibration: Calibration) -> Solution:
        lo, hi = calibration.arrays(self.shapes)
        w = seed.range_weights(m.features, lo, hi)
        ref = np.array([calibration.rotation_reference[k] for k in ("pitch", "yaw", "roll")])
        rotation = seed.rotation_degrees(m.rotation, ref)  # image terms, mirrored or not
        values = [float(v) for v in w]
        return Solution(
            weights=dict(zip(self._arkit, values, strict=True)),
            rotation=rotation,
            own_weights=dict(zip(self.shapes, values, strict=True)),
        )


PROFILES = ("seed", "default")


def make_profile(name: str, mirror: bool = False) -> Profile:
    if name in ("seed", "default"):  # the default profile gets its own algorithms later
        return SeedProfile(mirror)
    raise ValueError(f"unknown profile {name!r}; expected one of {', '.join(PROFILES)}")
