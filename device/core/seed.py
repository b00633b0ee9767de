"""The seed paper's formulas, verbatim: marker pairs, head-width normalisation, min/max
weights and the 2-D head-rotation heuristics. Pure functions on a (68, 2) landmark array
(0-based iBUG indices, image coordinates with y pointing down).

Degrees for pitch and yaw: the paper maps its distances "into a rotation angle" without a
scale, so we derive one from face geometry. A point that lies `dz` in front of another moves
by dz * sin(angle) relative to it when the head turns, so a change of the normalised distance
by `delta` is about `delta / (dz / head_width)` radians:
- pitch (nose tip 30 vs subnasale 33): the tip lies about 0.11 head widths in front of the
  subnasale, so 1 unit = 1/0.11 rad = 520.9 degrees;
- yaw (nose tip 30 vs jaw point 2): the tip lies about 0.60 head widths in front of the
  jaw's side, so 1 unit = 1/0.60 rad = 95.5 degrees.
Roll is an angle already (degrees of the 16->15 jaw vector against the image's x axis).
All three are relative to their mean over the calibration take. docs/seed-profile.md has more.
"""

import math

import numpy as np

from device.core.arkit import SEED_SHAPES

# The paper's face_pairs table, 0-based, in the order of SEED_SHAPES.
FACE_PAIRS: tuple[tuple[int, int], ...] = (
    (33, 19), (33, 24), (66, 62), (8, 48), (8, 54), (37, 41), (44, 46),
)  # fmt: skip
assert len(FACE_PAIRS) == len(SEED_SHAPES)

NOSE_TIP, SUBNASALE, JAW_LEFT_IMAGE = 30, 33, 2
PITCH_DEG_PER_UNIT = math.degrees(1.0 / 0.11)
YAW_DEG_PER_UNIT = math.degrees(1.0 / 0.60)


def head_width(lm: np.ndarray) -> float:
    """The paper's scale: the horizontal extent of the jaw line, x[16] - x[0]."""
    return float(lm[16, 0] - lm[0, 0])


def pair_features(lm: np.ndarray) -> np.ndarray:
    """One value per seed shape: (y[first] - y[second]) / head width, so each grows with
    its expression (the eye pairs included: closing the eye brings 37 down towards 41)."""
    a = np.array([p[0] for p in FACE_PAIRS])
    b = np.array([p[1] for p in FACE_PAIRS])
    features: np.ndarray = (lm[a, 1] - lm[b, 1]) / head_width(lm)
    return features


def range_weights(features: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """weight = (feature - min) / (max - min), clamped to [0, 1]; a shape whose range is
    empty (never moved during calibration) stays at 0."""
    span = hi - lo
    safe = np.where(span > 0, span, 1.0)
    return np.where(span > 0, np.clip((features - lo) / safe, 0.0, 1.0), 0.0)


def rotation_features(lm: np.ndarray) -> np.ndarray:
    """[pitch, yaw, roll] before referencing: the two normalised distances and the angle
    (degrees) of the 16->15 vector against the image's x axis."""
    hw = head_width(lm)
    pitch = (lm[SUBNASALE, 1] - lm[NOSE_TIP, 1]) / hw
    yaw = (lm[NOSE_TIP, 0] - lm[JAW_LEFT_IMAGE, 0]) / hw
    v = lm[15] - lm[16]
    roll = math.degrees(math.atan2(v[1], v[0]))
    return np.array([pitch, yaw, roll])


def rotation_degrees(features: np.ndarray, reference: np.ndarray) -> tuple[float, float, float]:
    """(pitch, yaw, roll) in degrees relative to the calibration take's mean `reference`.
    pitch > 0 nose up, yaw > 0 nose towards the image's right, roll > 0 clockwise on screen."""
    d = features - reference
    roll = (d[2] + 180.0) % 360.0 - 180.0
    return float(d[0] * PITCH_DEG_PER_UNIT), float(d[1] * YAW_DEG_PER_UNIT), float(roll)
