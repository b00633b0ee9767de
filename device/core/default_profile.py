"""The default profile, beyond the seed: head pose against the mean face, expression
features in the head's own frame, 29 ARKit shapes, a neutral-face calibration; and its
variant on the mesh backend, which measures the mesh's own features."""

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from device.core import expressions, mesh_features
from device.core.appearance import eye_contrasts, eye_patch_model, refine_points
from device.core.arkit import swap_side
from device.core.calibration import ROTATION_KEYS, Calibration, CalibrationTake
from device.core.face3d import (
    EYE_LINE_POINTS,
    HEAD_POSE_POINTS,
    HEAD_WIDTH_MM,
    PoseEstimator,
    euler_degrees,
    focal_length,
    rotation_matrix,
)
from device.core.filters import MovingAverage, OneEuro
from device.core.meshfit import MeshFit
from device.core.profile_types import Measurement, Solution


class FeatureSet(Protocol):
    """What the default profile reads of a feature module (expressions, mesh_features)."""

    FEATURES: tuple[Any, ...]  # each with .positive, .negative (ARKit names or None)

    def default_extents(self) -> tuple[np.ndarray, np.ndarray]: ...

    def default_neutral(self) -> np.ndarray: ...


class AutoNeutral:
    """The resting face while nobody has calibrated: the median of the first `settle`
    samples, then a running median that steps at most `drift` of each feature's `scale` a
    sample towards the newest one. A start on a face not quite at rest, or other light on the
    eyes, washes out; a held expression barely moves it (a full one held for a second: 3 %)."""

    def __init__(self, settle: int, drift: float, scale: np.ndarray) -> None:
        self.settle = settle
        self.step = drift * scale
        self._first: list[np.ndarray] = []
        self.value: np.ndarray | None = None

    def update(self, features: np.ndarray) -> np.ndarray:
        if len(self._first) < self.settle:
            self._first.append(features)
            self.value = np.median(self._first, axis=0)
        else:
            assert self.value is not None
            self.value = self.value + self.step * np.sign(features - self.value)
        return self.value


@dataclass(frozen=True)
class ProfileSettings:
    """The default profile's tunables (the [tracking] and [calibration] keys of the same
    meaning; their defaults are these)."""

    smoothing: str = "one_euro"  # or "sma"
    min_cutoff: float = 0.9
    beta: float = 6.0
    d_cutoff: float = 1.0
    # the head follows the peer on the real clips 0-3 frames behind (0.3 / 0.05: 1-5) at the
    # same correlation, a still face's angles scatter by 0.05 degrees; a larger beta lags less
    # but follows the mesh's noise on the synthetic sweeps (docs/accuracy.md)
    pose_min_cutoff: float = 1.0
    pose_beta: float = 0.1
    horizontal_fov: float | None = None  # the camera's, in degrees (None: face3d's default)
    neutral_samples: int = 15
    # a take that pulls each of 29 shapes in turn holds each for ~3 % of its samples, so a
    # 98th percentile lands half-way up each shape's bump and saturates it at half an
    # expression; the 99.5th still drops the take's largest sample (takes of 200 or more)
    percentile: float = 99.5


class DefaultProfile:
    """Beyond the seed: head pose from solvePnP against the mean face, expression features
    measured in the head's own frame (so head motion does not move the weights), 29 ARKit
    shapes, a neutral-face calibration with robust percentiles, sensible defaults before any
    calibration, and One Euro smoothing on the features and the pose."""

    name = "default"
    shapes: tuple[str, ...] = expressions.FEATURE_NAMES
    features: FeatureSet = expressions
    needs_neutral = True

    def __init__(self, mirror: bool = False, settings: ProfileSettings | None = None) -> None:
        s = settings or ProfileSettings()
        self.mirror = mirror
        self.settings = s
        if s.smoothing == "sma":
            self.filter: MovingAverage | OneEuro = MovingAverage(5)
        else:
            self.filter = OneEuro(s.min_cutoff, s.beta, s.d_cutoff)
        self.pose_filter = OneEuro(s.pose_min_cutoff, s.pose_beta, s.d_cutoff)
        fov = s.horizontal_fov
        self.pose = PoseEstimator(points=HEAD_POSE_POINTS, horizontal_fov=fov)
        self.eye_line_pose = PoseEstimator(points=EYE_LINE_POINTS, horizontal_fov=fov)
        self._eye_patches = eye_patch_model(self.pose.model)
        self.translation_mm: np.ndarray | None = None
        neg, pos = self.features.default_extents()
        self.auto_neutral = AutoNeutral(s.neutral_samples, AUTO_NEUTRAL_DRIFT, np.maximum(neg, pos))
        pos_names = [_side(f.positive, mirror) for f in self.features.FEATURES]
        neg_names = [_side(f.negative, mirror) for f in self.features.FEATURES]
        # the shapes `solve` gives, in its order: each feature's positive side, then each
        # negative, and where each one's weight lies in the two sides' weights concatenated
        named = [(i, name) for i, name in enumerate(pos_names + neg_names) if name is not None]
        self._weight_index = np.array([i for i, _ in named])
        self._weight_names = tuple(name for _, name in named)
        self._read: tuple[Calibration, np.ndarray, np.ndarray, np.ndarray] | None = None

    def measure(
        self,
        t: float,
        landmarks: np.ndarray,
        gray: np.ndarray,
        mesh: MeshFit | None = None,
        still: bool = False,
    ) -> Measurement:
        size = gray.shape[1::-1]
        pose = self.pose.estimate(landmarks, size)
        eye_line = self.eye_line_pose.estimate(landmarks, size)  # see face3d.EYE_LINE_POINTS
        refined = refine_points(gray, landmarks)
        frontal = eye_line.frontalise(refined)
        frontal[BROW_REGION] = pose.frontalise(refined[BROW_REGION], self.pose.model[BROW_REGION])
        # the eye patches are the mean face's, projected with the eye line's pose: the fitted
        # corners move with blinks and brows and stray on a turned far eye
        eyes = eye_contrasts(gray, eye_line.project(self._eye_patches))
        features = self.filter.update(t, expressions.measure(frontal, eyes))
        angles = self.pose_filter.update(t, np.array(pose.angles))
        self.translation_mm = pose.translation * HEAD_WIDTH_MM
        return Measurement(frontal, features, angles, still or self.filter.ready, still)

    def reset(self) -> None:
        self.filter.reset()
        self.pose_filter.reset()
        self.pose.reset()
        self.eye_line_pose.reset()

    def calibrate(self, take: CalibrationTake, landmarks: str) -> Calibration:
        """Neutral: the median of the take's first `neutral_samples` (the user holds still).
        Extents: a robust percentile of the distance from neutral on each side. A side the
        take did not move beyond noise (6 times the still period's std) and beyond half its
        default extent keeps the default: a shape the user did not pull, moved a little by
        the ones they did, must not get a tiny extent that blows it up."""
        f = np.array(take.features)
        still = f[: self.settings.neutral_samples]
        n = self._take_neutral(f, still)
        floor = 6 * still.std(axis=0)
        q = self.settings.percentile
        neg_default, pos_default = self.features.default_extents()
        pos = np.percentile(f - n, q, axis=0)
        neg = np.percentile(n - f, q, axis=0)
        pos = np.where(pos >= np.maximum(floor, DRIVEN_FRACTION * pos_default), pos, pos_default)
        neg = np.where(neg >= np.maximum(floor, DRIVEN_FRACTION * neg_default), neg, neg_default)
        # the head's rest: the take's median pose (the person faces the camera as they will,
        # and a glance away during the take does not move it)
        ref = np.median(np.array(take.rotations), axis=0)
        return self._calibration(n, n - neg, n + pos, landmarks, take.collected, ref)

    def _take_neutral(self, take: np.ndarray, still: np.ndarray) -> np.ndarray:
        """The take's neutral face: the median of its first samples, held still."""
        return np.asarray(np.median(still, axis=0))

    def default_calibration(self) -> Calibration:
        """The default extents around the face's own rest once it has been seen (what
        `solve` uses without a calibration), the mean face's before."""
        neg, pos = self.features.default_extents()
        auto = self.auto_neutral.value  # replaced, never changed in place: any thread may read
        n = self.features.default_neutral() if auto is None else auto
        return self._calibration(n, n - neg, n + pos, "", 0, np.zeros(3))

    def _calibration(
        self,
        n: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        landmarks: str,
        samples: int,
        ref: np.ndarray,
    ) -> Calibration:
        names = self.shapes
        return Calibration(
            profile=self.name,
            landmarks=landmarks,
            lo=dict(zip(names, lo.tolist(), strict=True)),
            hi=dict(zip(names, hi.tolist(), strict=True)),
            neutral=dict(zip(names, n.tolist(), strict=True)),
            rotation_reference=dict(zip(("pitch", "yaw", "roll"), ref.tolist(), strict=True)),
            samples=samples,
            mirror=self.mirror,
        )

    def _arrays(self, calibration: Calibration) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`calibration`'s lo, hi and neutral in self.shapes' order, read once for each
        calibration (they are replaced, never changed in place; the one held keeps its id
        from being reused)."""
        if self._read is None or self._read[0] is not calibration:
            lo, hi = calibration.arrays(self.shapes)
            n = np.array([calibration.neutral[k] for k in self.shapes])
            self._read = (calibration, lo, hi, n)
        return self._read[1:]

    def solve(self, m: Measurement, calibration: Calibration) -> Solution:
        lo, hi, n = self._arrays(calibration)
        if calibration.samples == 0 and not m.still:  # the built-in defaults: the face's own
            # rest, not the mean face's, is the neutral (the extents stay the defaults); a
            # still photo keeps the mean face's: its own rest is not known from one photo
            auto = self.auto_neutral.update(m.features) if m.ready else self.auto_neutral.value
            if auto is not None:
                lo, hi, n = auto - (n - lo), auto + (hi - n), auto
        pos, neg = expressions.signed_weights(m.features, n, lo, hi)
        values = np.concatenate([pos, neg])[self._weight_index].tolist()
        unclamped = dict(zip(self._weight_names, values, strict=True))
        weights = {name: min(1.0, max(0.0, v)) for name, v in unclamped.items()}
        camera = _angles(m.rotation)
        rotation = camera if calibration.samples == 0 else relative_rotation(camera, calibration)
        return Solution(weights, rotation, camera, unclamped=unclamped)


class MeshDefaultProfile(DefaultProfile):
    """The default profile on the `mesh` backend: the head pose is the canonical mesh's 3-D
    similarity onto the fitted mesh, and the features (device/mesh_features.py) are measured
    on the mesh taken back into the canonical frame; the eyes from the Iris model's lids and
    irises. Smoothing, calibration and solving are the default profile's."""

    shapes = mesh_features.FEATURE_NAMES
    features = mesh_features

    def _take_neutral(self, take: np.ndarray, still: np.ndarray) -> np.ndarray:
        """A take that does not start at rest (a smile held from the first frame) must not
        make that its neutral, nor one that smiles for most of its length the smile. A
        feature with shapes on both sides rests at the take's median (each expression is
        pulled for a small part of a take), unless the first samples' median lies more than
        REST_APART away over the feature's region (each eye, the rest of the face: an
        expression moves a region's features together) and that region of it lies nearer
        the typical face: then the take's median is an expression. A one-sided feature rests
        at whichever of the two lies nearer its rest, the lips' gap lower still in a take
        that is hardly ever at its floor (FLOORED_FEATURES)."""
        first, middle = np.median(still, axis=0), np.median(take, axis=0)
        neg, pos = self.features.default_extents()
        up_only, down_only = (neg == 0) & (pos > 0), (pos == 0) & (neg > 0)
        two_sided = ~(up_only | down_only)
        rest = middle.copy()
        typical, scale = mesh_features.default_neutral(), np.maximum(neg, pos)
        eyes = mesh_features.EYE_OF_FEATURE
        for eye in np.unique(eyes):
            region = two_sided & (eyes == eye)
            off_first, off_middle = (((c - typical) / scale)[region] for c in (first, middle))
            apart = np.sqrt(np.mean(((first - middle) / scale)[region] ** 2))
            if apart > REST_APART and (off_first**2).sum() < (off_middle**2).sum():
                rest[region] = first[region]
        # a one-sided feature rests at the nearer of the two to its rest; one that rests at a
        # floor (the lips shut) at the take's REST_PERCENTILE when that lies more than
        # REST_APART below it: a take that is hardly ever at the floor (speech)
        up_rest = np.minimum(first, middle)
        low = np.percentile(take, REST_PERCENTILE, axis=0)
        up_rest = np.where(_FLOORED & ((up_rest - low) / scale > REST_APART), low, up_rest)
        down_rest = np.maximum(first, middle)
        neutral: np.ndarray = np.where(up_only, up_rest, np.where(down_only, down_rest, rest))
        return neutral

    def measure(
        self,
        t: float,
        landmarks: np.ndarray,
        gray: np.ndarray,
        mesh: MeshFit | None = None,
        still: bool = False,
    ) -> Measurement:
        if mesh is None:
            raise ValueError("the default profile on the mesh backend needs the mesh's fit")
        pose = mesh_features.solve_pose(mesh.points)
        face = mesh_features.frontal_face(mesh, pose)
        features = self.filter.update(t, mesh_features.measure(face))
        fov, size = self.settings.horizontal_fov, gray.shape[1::-1]
        # no field of view: against the line of sight to the head (docs/mesh-features.md)
        head = mesh_features.head_pose(mesh.points, pose)
        seen = head.angles if fov is None else head.camera_angles(size, focal_length(size[0], fov))
        angles = self.pose_filter.update(t, np.array(seen))
        return Measurement(landmarks, features, angles, still or self.filter.ready, still)


def _angles(values: Any) -> tuple[float, float, float]:
    pitch, yaw, roll = (float(a) for a in values)
    return pitch, yaw, roll


def relative_rotation(
    angles: tuple[float, float, float], calibration: Calibration
) -> tuple[float, float, float]:
    """(pitch, yaw, roll) of the head turned from the calibration's rest pose (its
    rotation_reference) to `angles`, both against the camera: the rotation R R0^T, so a
    turn of the head reads the same whichever way the person rested."""
    rest = rotation_matrix(*(calibration.rotation_reference[k] for k in ROTATION_KEYS))
    return euler_degrees(rotation_matrix(*angles) @ rest.T)


def _side(name: str | None, mirror: bool) -> str | None:
    return swap_side(name) if (name and mirror) else name


# The brows and the nose bridge they are measured from, frontalised with the head pose rather
# than the eye line's (see face3d.EYE_LINE_POINTS).
BROW_REGION = list(range(17, 29))

# How far apart (root mean square over a region's two-sided features, in full expressions)
# a take's first samples and its median must lie for the median to be taken for an
# expression (MeshDefaultProfile._take_neutral): on lp_d0, resting, then smiling for half the
# clip, the mouth's were 0.72 apart; a take that follows the protocol, 0.04 at most (noise, on
# which a choice between the two moved the synthetic lip rolls by 0.9); other real clips 0.25.
REST_APART = 1 / 3
# The features whose rest is a floor they cannot go below (the lips shut: the inner lips'
# gap), and the take's percentile that stands for it when a take is hardly ever there
# (MeshDefaultProfile._take_neutral). Not the other one-sided features: other expressions
# move them below their rest (the jaw opening lowers mouthClose's lip_close), and resting at
# such a take's 5th percentile read the astronaut at rest as mouthClose 0.97.
FLOORED_FEATURES = ("lip_gap",)
REST_PERCENTILE = 5.0
_FLOORED = np.isin(mesh_features.FEATURE_NAMES, FLOORED_FEATURES)

# How far the uncalibrated neutral may move a sample, in full expressions (AutoNeutral)
AUTO_NEUTRAL_DRIFT = 0.001

# A take's pull on one side of a feature sets its extent when it reaches this share of the
# default extent; less is the other shapes' cross-talk or noise. The seven-shape take moved
# jaw_side by a quarter of its default (jawLeft then fired at 0.7 on every smile).
DRIVEN_FRACTION = 0.5
