"""The default profile's expression features: measured on frontalised landmarks (the head's
own frame, x to the image's right, y down, in jaw widths; see face3d.HeadPose.frontalise),
so turning or tilting the head does not move them. Pure functions.

Each feature is a signed distance. Its calibrated neutral value is the resting face; moving
one way from neutral drives the `positive` shape, the other way the `negative` one, each
reaching 1 at its extent. "Left"/"Right" are the subject's (ARKit's): the subject's left is
the image's right on a non-mirrored camera, i.e. points 8..16, 22..26, 42..47, 52..56.
docs/default-profile.md tabulates the definitions.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

# The lengths below also measure many faces at once, stacked along a last axis (how
# `_linear_form` reads their weights): hence means along the first axis, and `Length`.
Length = Any  # a float, or an array of floats for stacked faces


def _y(f: np.ndarray, *idx: int) -> Length:
    return f[list(idx), 1].mean(axis=0)


def _x(f: np.ndarray, *idx: int) -> Length:
    return f[list(idx), 0].mean(axis=0)


def _midline(f: np.ndarray) -> Length:
    return _x(f, 27, 28, 29, 30)


def _mouth_centre_x(f: np.ndarray) -> Length:
    return _x(f, 51, 57, 62, 66)


def _mouth_centre_y(f: np.ndarray) -> Length:
    return _y(f, 51, 57, 62, 66)


def _eye_line_y(f: np.ndarray) -> Length:
    return _y(f, 36, 39, 42, 45)


@dataclass(frozen=True)
class Feature:
    name: str
    measure: Callable[[np.ndarray, np.ndarray], Length]  # (frontal landmarks, eye contrasts)
    positive: str | None  # ARKit shape driven by an increase
    negative: str | None  # ARKit shape driven by a decrease
    # default distance from neutral to a full expression as the landmark fit shows it (jaw
    # widths; see the note above FEATURES)
    extent_pos: float
    extent_neg: float
    doc: str


# The default extents are what the dlib fit shows of each full expression on the synthetic
# person (the 99.5th-percentile pulls of the all-shapes scenario's calibration take, left and
# right averaged), not how far the generator moves the points: the fit follows most
# expressions a third to two thirds of the way. They stand in for a calibration, and decide
# which sides a calibration take drove (default_profile.DRIVEN_FRACTION).
FEATURES: tuple[Feature, ...] = (
    Feature("jaw_drop", lambda f, e: _y(f, 8) - _y(f, 33), "jawOpen", None, 0.14, 0.0,
            "chin (8) below the subnasale (33)"),
    Feature("jaw_side", lambda f, e: _x(f, 8) - _midline(f), "jawLeft", "jawRight", 0.041, 0.041,
            "chin (8) beside the nose's midline (27-30)"),
    Feature("lip_close", lambda f, e: _y(f, 8) - _y(f, 66), "mouthClose", None, 0.038, 0.0,
            "inner lower lip (66) raised towards the nose, relative to the chin (8)"),
    Feature("lip_thin_centre", lambda f, e: -((_y(f, 62) - _y(f, 51)) + (_y(f, 57) - _y(f, 66))),
            "mouthFunnel", None, 0.009, 0.0,
            "centre lips thinning as they roll out: upper 51-62 plus lower 66-57, negated"),
    Feature("mouth_width", lambda f, e: -(_x(f, 54) - _x(f, 48)), "mouthPucker", None, 0.065, 0.0,
            "mouth corners (48, 54) drawing together, negated width"),
    Feature("mouth_shift", lambda f, e: _x(f, 51, 62) - _midline(f), "mouthLeft", "mouthRight",
            0.025, 0.025, "upper lip centre (51, 62) beside the nose's midline"),
    # A corner with the lip points above and below it, against the mouth's centre on all four
    # midline lip points: the fitted corner alone drifts up or down as the head turns
    # (mouthSmileRight moved 0.230 under 20 degrees of yaw, now 0.092), and the neighbours
    # part evenly about the centre when the jaw opens.
    Feature("corner_lift_left", lambda f, e: _mouth_centre_y(f) - _y(f, 53, 54, 55),
            "mouthSmileLeft", "mouthFrownLeft", 0.026, 0.022,
            "corner 54 with 53 and 55 beside it, above the mouth's centre (51, 57, 62, 66)"),
    Feature("corner_lift_right", lambda f, e: _mouth_centre_y(f) - _y(f, 48, 49, 59),
            "mouthSmileRight", "mouthFrownRight", 0.026, 0.022,
            "corner 48 with 49 and 59 beside it, above the mouth's centre (51, 57, 62, 66)"),
    Feature("corner_out_left", lambda f, e: _x(f, 54) - _mouth_centre_x(f), "mouthStretchLeft",
            None, 0.036, 0.0, "mouth corner 54 out from the mouth's centre (51, 57, 62, 66)"),
    Feature("corner_out_right", lambda f, e: _mouth_centre_x(f) - _x(f, 48), "mouthStretchRight",
            None, 0.036, 0.0, "mouth corner 48 out from the mouth's centre"),
    Feature("lip_thin_left", lambda f, e: -((_y(f, 63) - _y(f, 53)) + (_y(f, 55) - _y(f, 65))),
            "mouthPressLeft", None, 0.017, 0.0,
            "lips pressed thin beside corner 54 (53 on the lip's edge): 53-63 plus 65-55, negated"),
    Feature("lip_thin_right", lambda f, e: -((_y(f, 61) - _y(f, 49)) + (_y(f, 59) - _y(f, 67))),
            "mouthPressRight", None, 0.017, 0.0,
            "lips pressed thin beside corner 48 (49 on the lip's edge): 49-61 plus 67-59, negated"),
    # Blinks from the eye's appearance (see appearance.py): the fit barely closes the lids.
    Feature("eye_shut_left", lambda f, e: -e[0], "eyeBlinkLeft", None, 0.076, 0.0,
            "grey-level contrast of the eye region around corners 42 and 45, negated"),
    Feature("eye_shut_right", lambda f, e: -e[1], "eyeBlinkRight", None, 0.076, 0.0,
            "grey-level contrast of the eye region around corners 36 and 39, negated"),
    Feature("upper_lid_left", lambda f, e: _y(f, 27, 28) - _y(f, 43, 44), "eyeWideLeft", None,
            0.009, 0.0, "upper lid (43, 44) raised towards the nose bridge (27, 28)"),
    Feature("upper_lid_right", lambda f, e: _y(f, 27, 28) - _y(f, 37, 38), "eyeWideRight", None,
            0.009, 0.0, "upper lid (37, 38) raised towards the nose bridge (27, 28)"),
    Feature("lower_lid_left", lambda f, e: _y(f, 42, 45) - _y(f, 46, 47), "eyeSquintLeft", None,
            0.0075, 0.0, "lower lid (46, 47) raised towards the eye's corners (42, 45)"),
    Feature("lower_lid_right", lambda f, e: _y(f, 36, 39) - _y(f, 40, 41), "eyeSquintRight", None,
            0.0075, 0.0, "lower lid (40, 41) raised towards the eye's corners (36, 39)"),
    # The contour's points slide along it freely, so a cheek is seen by its width.
    Feature("cheek_left", lambda f, e: _x(f, 14, 15) - _midline(f), "cheekSquintLeft", None,
            0.025, 0.0, "cheek contour (14, 15, on the face's edge) bulging out from the midline"),
    Feature("cheek_right", lambda f, e: _midline(f) - _x(f, 1, 2), "cheekSquintRight", None,
            0.025, 0.0, "cheek contour (1, 2, on the face's edge) bulging out from the midline"),
    # The inner and whole brows are measured from the nose bridge: the landmark fit drags the
    # inner eye corners along when the brows rise or knit. The outer brows are measured from
    # all four eye corners, which slide less than the bridge as the head turns (on the
    # synthetic video: browOuterUpLeft moved 0.107 under 20 degrees of yaw, against 0.148).
    Feature("brow_inner", lambda f, e: _y(f, 27, 28) - _y(f, 21, 22), "browInnerUp", None, 0.036,
            0.0, "inner brows (21, 22) above the nose bridge (27, 28)"),
    Feature("brow_outer_left", lambda f, e: _eye_line_y(f) - _y(f, 24, 25, 26), "browOuterUpLeft",
            None, 0.061, 0.0, "outer brow (24, 25, 26) above the eyes' corners (36, 39, 42, 45)"),
    Feature("brow_outer_right", lambda f, e: _eye_line_y(f) - _y(f, 17, 18, 19),
            "browOuterUpRight", None, 0.061, 0.0,
            "outer brow (17, 18, 19) above the eyes' corners (36, 39, 42, 45)"),
    Feature("brow_left", lambda f, e: _y(f, 27, 28) - _y(f, 22, 23, 24, 25, 26), None,
            "browDownLeft", 0.0, 0.02, "whole brow (22-26) above the nose bridge, lowered"),
    Feature("brow_right", lambda f, e: _y(f, 27, 28) - _y(f, 17, 18, 19, 20, 21), None,
            "browDownRight", 0.0, 0.02, "whole brow (17-21) above the nose bridge, lowered"),
)  # fmt: skip

FEATURE_NAMES: tuple[str, ...] = tuple(f.name for f in FEATURES)
SHAPES: tuple[str, ...] = tuple(
    s for f in FEATURES for s in (f.positive, f.negative) if s is not None
)


def _linear_form() -> np.ndarray:
    """Every feature is a sum of point coordinates and eye contrasts with fixed signs and
    weights, i.e. linear in them: its coefficients, read once by measuring unit inputs, make
    `measure` one matrix product instead of dozens of small numpy calls a frame. The unit
    inputs are measured all at once, stacked (a tenth of a second at every start, one by
    one)."""
    units = np.eye(N_INPUTS)
    return np.array(
        [f.measure(units[:136].reshape(68, 2, N_INPUTS), units[136:]) for f in FEATURES]
    )


N_INPUTS = 68 * 2 + 2  # the landmarks' x, y and the two eye contrasts
_COEFFICIENTS = _linear_form()


def measure(frontal: np.ndarray, eyes: np.ndarray) -> np.ndarray:
    """Every feature of one frontalised face and its eye contrasts, in FEATURES order."""
    features: np.ndarray = _COEFFICIENTS @ np.concatenate([np.ravel(frontal), eyes])
    return features


def signed_weights(
    values: np.ndarray, neutral: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Unclamped (positive-side, negative-side) weights: the distance from neutral over the
    distance from neutral to `hi` (resp. `lo`); 0 where a side has no extent."""
    d = values - neutral
    up, down = hi - neutral, neutral - lo
    pos = np.where(up > 0, d / np.where(up > 0, up, 1.0), 0.0)
    neg = np.where(down > 0, -d / np.where(down > 0, down, 1.0), 0.0)
    return pos, neg


TYPICAL_EYE_CONTRAST = 0.31  # of an open eye on the synthetic person; light changes it


def default_neutral() -> np.ndarray:
    """The features of the mean face: the neutral before any calibration, until the face's
    own rest is known (default_profile.AutoNeutral)."""
    from device.core.face3d import MEAN_FACE

    return measure(MEAN_FACE[:, :2], np.array([TYPICAL_EYE_CONTRAST] * 2))


def default_extents() -> tuple[np.ndarray, np.ndarray]:
    return (np.array([f.extent_neg for f in FEATURES]), np.array([f.extent_pos for f in FEATURES]))
