"""The per-frame pipeline: tracker -> profile (smoothing, features) -> calibration -> weights.

It owns no threads and reads no clock: everything runs on the frames' own timestamps, so an
offline run over a recorded video gives what a live run would.
"""

import logging
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from device.core.calibration import ROTATION_KEYS, Calibration, CalibrationTake, Requirements
from device.core.frame import Frame
from device.core.profile_types import Profile
from device.tracking.detect import Box
from device.tracking.tracker import FaceTracker, Observation

log = logging.getLogger("device.pipeline")  # the name its log lines have always had


@dataclass(frozen=True)
class TrackResult:
    frame: int
    t: float
    observation: Observation | None
    weights: dict[str, float]
    rotation: tuple[float, float, float] | None
    calibrated: bool
    own_weights: dict[str, float] | None = None
    unclamped: dict[str, float] | None = None
    rotation_camera: tuple[float, float, float] | None = None  # the default profile's

    @property
    def face(self) -> bool:
        return self.observation is not None

    @property
    def box(self) -> Box | None:
        return self.observation.box if self.observation else None

    def to_json(self, own_weights_key: str | None = None) -> dict[str, Any]:
        obs = self.observation
        doc: dict[str, Any] = {
            "frame": self.frame,
            "t": round(self.t, 6),
            "face": obs is not None,
            "box": list(obs.box) if obs else None,
            # tolist(): the same floats as float() of each element, converted in one call
            "landmarks": [[round(x, 2), round(y, 2)] for x, y in obs.landmarks.tolist()]
            if obs
            else None,
            "weights": {k: round(v, 5) for k, v in self.weights.items()},
            "rotation": _angles_json(self.rotation),
            "rotation_camera": _angles_json(self.rotation_camera),
            "calibrated": self.calibrated,
        }
        if own_weights_key and self.own_weights is not None:
            doc[own_weights_key] = {k: round(v, 5) for k, v in self.own_weights.items()}
        return doc


def _angles_json(rot: tuple[float, float, float] | None) -> dict[str, float | None]:
    """{"pitch", "yaw", "roll"} in degrees to 3 decimals, each None without angles."""
    values = rot or (0.0, 0.0, 0.0)
    return {k: round(a, 3) if rot else None for k, a in zip(ROTATION_KEYS, values, strict=True)}


class Pipeline:
    def __init__(
        self,
        tracker: FaceTracker,
        profile: Profile,
        landmarks_name: str,
        calibration: Calibration | None = None,
        stills: bool = False,
    ) -> None:
        self.tracker = tracker
        self.profile = profile
        self.landmarks_name = landmarks_name
        if calibration is not None:  # CalibrationFileError now, not a KeyError per frame
            calibration.check(self.requirements)
        self.calibration = calibration
        self.take: CalibrationTake | None = None
        self._default_calibration = profile.default_calibration()
        self._t0: float | None = None
        # Each frame an unrelated photo (an image folder): found, fitted and measured on its
        # own, nothing carried from the frame before (see Profile.measure's `still`).
        self.stills = stills

    @property
    def requirements(self) -> Requirements:
        """What a calibration must hold for this pipeline's profile and landmarks."""
        p = self.profile
        return Requirements(p.name, p.shapes, p.needs_neutral, self.landmarks_name)

    def start_calibration(self, samples: int, until: str | None = None) -> None:
        """Begin a take of `samples` smoothed samples; weights keep the old calibration
        (if any) until the take completes. `until`: what ends it instead (for the log)."""
        self.take = CalibrationTake(samples)
        if until:
            log.info("calibration started: collecting samples until %s", until)
        else:
            log.info("calibration started: collecting %d samples", samples)

    def finish_calibration(self) -> Calibration | None:
        """End the take now with what it has (None if it has no sample)."""
        take, self.take = self.take, None
        if take is None or take.collected == 0:
            log.warning("calibration ended with no sample: face not seen during the take")
            return None
        self.calibration = self.profile.calibrate(take, self.landmarks_name)
        log.info("calibration complete: %d samples", take.collected)
        return self.calibration

    @property
    def calibration_progress(self) -> tuple[int, int] | None:
        return (self.take.collected, self.take.needed) if self.take else None

    def process(self, frame: Frame) -> TrackResult:
        if self._t0 is None:
            self._t0 = frame.timestamp
        t = frame.timestamp - self._t0
        if self.stills:  # no previous points, detector schedule or smoothing carried over
            self.tracker.reset()
            self.profile.reset()
        obs = self.tracker.track(frame.gray, frame.color)
        m = None
        if obs is not None:
            try:
                m = self.profile.measure(t, obs.landmarks, frame.gray, obs.mesh, self.stills)
            except ValueError as e:  # e.g. no head pose for a degenerate fit
                log.debug("frame %d: landmarks not measurable (%s)", frame.seq, e)
        if obs is None or m is None:
            self.profile.reset()
            return TrackResult(frame.seq, t, None, {}, None, self.calibration is not None)
        if self.take is not None and m.ready:
            self.take.add(m.features, m.rotation)
            if self.take.done:
                self.finish_calibration()
        calibration = self.calibration or self._default_calibration
        if calibration is None:
            return TrackResult(frame.seq, t, obs, {}, None, False)
        s = self.profile.solve(m, calibration)
        return TrackResult(
            frame.seq,
            t,
            obs,
            s.weights,
            s.rotation,
            self.calibration is not None,
            s.own_weights,
            s.unclamped,
            s.rotation_camera,
        )


def track_frames(
    pipeline: Pipeline, frames: Iterable[Frame], calibrate_frames: int | None = None
) -> Iterator[TrackResult]:
    """Run `pipeline` over `frames`. With `calibrate_frames` N, the first N frames are the
    calibration take (as the paper's live procedure): the take ends with frame N-1 (or with
    the input) whatever number of samples it collected. Frames count by their sequence numbers
    from the first one, so a live camera's skipped frames count too: the take ends where the
    video's does."""
    if calibrate_frames:
        # ended by the frame count, not the sample count
        pipeline.start_calibration(10**9, until=f"frame {calibrate_frames}")
    first: int | None = None
    for frame in frames:
        first = frame.seq if first is None else first
        if calibrate_frames and pipeline.take is not None and frame.seq - first >= calibrate_frames:
            pipeline.finish_calibration()  # the camera skipped past the take's last frame
        result = pipeline.process(frame)
        # before the yield: a consumer that stops after frame N-1 still gets its calibration
        last = calibrate_frames and frame.seq - first + 1 >= calibrate_frames
        if last and pipeline.take is not None:
            pipeline.finish_calibration()
        yield result
    if calibrate_frames and pipeline.take is not None:
        pipeline.finish_calibration()
