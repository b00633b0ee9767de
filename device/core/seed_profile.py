"""The seed profile: the paper's algorithm exactly (device/core/seed.py's formulas)."""

import numpy as np

from device.core import seed
from device.core.arkit import SEED_SHAPES, arkit_name
from device.core.calibration import Calibration, CalibrationTake
from device.core.filters import MovingAverage
from device.core.meshfit import MeshFit
from device.core.profile_types import Measurement, Solution


class SeedProfile:
    """SMA-5 on every landmark, the seven marker pairs over head width, min/max ranges from
    the calibration take, and the 2-D rotation heuristics relative to the take's mean."""

    name = "seed"
    shapes = SEED_SHAPES
    needs_neutral = False

    def __init__(self, mirror: bool = False, window: int = 5) -> None:
        self.mirror = mirror
        self.smoother = MovingAverage(window)
        self._arkit = tuple(arkit_name(s, mirror) for s in self.shapes)

    def measure(
        self,
        t: float,
        landmarks: np.ndarray,
        gray: np.ndarray,
        mesh: MeshFit | None = None,
        still: bool = False,
    ) -> Measurement:
        sm = self.smoother.update(t, landmarks)
        ready = still or self.smoother.ready
        return Measurement(sm, seed.pair_features(sm), seed.rotation_features(sm), ready, still)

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

    def default_calibration(self) -> Calibration | None:
        return None  # the paper has no weights before its calibration take

    def solve(self, m: Measurement, calibration: Calibration) -> Solution:
        lo, hi = calibration.arrays(self.shapes)
        w = seed.range_weights(m.features, lo, hi)
        ref = np.array([calibration.rotation_reference[k] for k in ("pitch", "yaw", "roll")])
        rotation = seed.rotation_degrees(m.rotation, ref)  # image terms, mirrored or not
        values = [float(v) for v in w]
        span = hi - lo
        raw = np.where(span > 0, (m.features - lo) / np.where(span > 0, span, 1.0), 0.0)
        return Solution(
            weights=dict(zip(self._arkit, values, strict=True)),
            rotation=rotation,
            own_weights=dict(zip(self.shapes, values, strict=True)),
            unclamped=dict(zip(self._arkit, raw.tolist(), strict=True)),
        )
