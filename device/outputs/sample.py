"""What the run loop hands to every output for one processed frame: a plain value, decoupled
from the pipeline's TrackResult so outputs and their tests need no pipeline."""

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

ROTATIONS = ("pitch", "yaw", "roll")


@dataclass(frozen=True)
class Sample:
    """One frame's outcome. `t` is the frame's time from the first frame (seconds);
    `rotation` is (pitch, yaw, roll) in degrees in the pipeline's image terms (yaw > 0 nose
    towards the image's right, pitch > 0 nose up, roll > 0 clockwise on screen), or None."""

    seq: int
    t: float
    face: bool
    weights: Mapping[str, float] = field(default_factory=dict)
    rotation: tuple[float, float, float] | None = None
    calibrating: bool = False
    # the frame's capture timestamp on the camera's clock (time.monotonic() for live cameras:
    # V4L2's CLOCK_MONOTONIC stamps, the file camera's due times), for the outputs' latency
    captured: float | None = None

    @classmethod
    def from_result(
        cls, result: Any, calibrating: bool = False, captured: float | None = None
    ) -> "Sample":
        """From a device.tracking.pipeline.TrackResult (and its frame's timestamp)."""
        return cls(
            seq=int(result.frame),
            t=float(result.t),
            face=bool(result.face),
            weights=dict(result.weights),
            rotation=tuple(result.rotation) if result.rotation is not None else None,
            calibrating=calibrating,
            captured=captured,
        )

    def value(self, source: str) -> float | None:
        """The weight or rotation named `source`; None when absent or not finite."""
        v: float | None
        if source in ROTATIONS:
            if self.rotation is None:
                return None
            v = self.rotation[ROTATIONS.index(source)]
        else:
            v = self.weights.get(source)
        if v is None or isinstance(v, bool):
            return None
        try:
            v = float(v)
        except (TypeError, ValueError):
            return None
        return v if math.isfinite(v) else None
