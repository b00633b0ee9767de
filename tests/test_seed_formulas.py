"""The seed paper's formulas against values computed by hand."""

import math

import numpy as np
import pytest

from device.core import seed
from device.core.arkit import SEED_SHAPES


def face() -> np.ndarray:
    """A hand-made 68-point face: jaw 0..16 spread over x 0..100; the pair points placed."""
    lm = np.zeros((68, 2))
    lm[:17, 0] = np.linspace(0, 100, 17)
    lm[:17, 1] = 50
    lm[33] = (50, 60)  # subnasale
    lm[19] = (30, 20)  # brow over the image-left eye
    lm[24] = (70, 25)
    lm[62] = (50, 70)  # inner upper lip
    lm[66] = (50, 74)  # inner lower lip
    lm[8] = (50, 100)  # chin
    lm[48] = (38, 72)
    lm[54] = (62, 71)
    lm[37] = (32, 38)  # upper lid, image-left eye
    lm[41] = (32, 42)
    lm[44] = (68, 37)
    lm[46] = (68, 42)
    lm[30] = (50, 52)  # nose tip
    lm[2] = (12.5, 50)
    lm[16] = (100, 50)
    lm[15] = (100, 60)  # straight below 16: the 16->15 vector points down the image
    return lm


def test_head_width_is_x16_minus_x0():
    assert seed.head_width(face()) == 100.0


def test_pair_features_by_hand():
    f = seed.pair_features(face())
    # (y[first] - y[second]) / 100 for {33,19},{33,24},{66,62},{8,48},{8,54},{37,41},{44,46}
    expected = [(60 - 20), (60 - 25), (74 - 70), (100 - 72), (100 - 71), (38 - 42), (37 - 42)]
    np.testing.assert_allclose(f, np.array(expected) / 100.0)
    assert len(f) == len(SEED_SHAPES)


def test_pair_features_grow_with_each_expression():
    base = seed.pair_features(face())
    moves = {
        0: (19, 1, -5),  # brow up
        1: (24, 1, -5),
        2: (66, 1, +6),  # jaw drops the inner lower lip
        3: (48, 1, -4),  # smile lifts the corner
        4: (54, 1, -4),
        5: (37, 1, +3),  # upper lid comes down
        6: (44, 1, +3),
    }
    for k, (point, axis, delta) in moves.items():
        lm = face()
        lm[point, axis] += delta
        assert seed.pair_features(lm)[k] > base[k], SEED_SHAPES[k]


def test_scale_invariance():
    lm = face()
    np.testing.assert_allclose(seed.pair_features(lm * 2.5 + 7), seed.pair_features(lm))


def test_range_weights_clamp_and_empty_range():
    lo = np.array([0.1, 0.2, 0.3])
    hi = np.array([0.3, 0.2, 0.5])
    w = seed.range_weights(np.array([0.15, 0.9, 0.9]), lo, hi)
    np.testing.assert_allclose(w, [0.25, 0.0, 1.0])
    assert seed.range_weights(np.array([-1.0]), np.array([0.0]), np.array([1.0]))[0] == 0.0


def test_rotation_features_by_hand():
    pitch, yaw, roll = seed.rotation_features(face())
    assert pitch == pytest.approx((60 - 52) / 100)
    assert yaw == pytest.approx((50 - 12.5) / 100)
    assert roll == pytest.approx(90.0)


def test_rotation_degrees_scale_and_signs():
    ref = seed.rotation_features(face())
    lm = face()
    lm[30, 1] -= 1.1  # nose tip up by 0.011 head widths: nose up
    lm[30, 0] += 6.0  # nose towards the image's right by 0.06
    pitch, yaw, _ = seed.rotation_degrees(seed.rotation_features(lm), ref)
    assert pitch == pytest.approx(0.011 * math.degrees(1 / 0.11))  # 5.73 degrees
    assert pitch == pytest.approx(5.7296, abs=1e-3)
    # by hand: 0.06 / 0.60 = 0.1 rad = 5.7296 degrees (the tip 0.60 head widths in front)
    assert yaw == pytest.approx(5.7296, abs=1e-3)
    assert yaw > 0


def test_roll_positive_when_head_turns_clockwise_on_screen():
    ref = seed.rotation_features(face())
    centre = np.array([50.0, 50.0])
    a = math.radians(10)
    # clockwise on screen, in image coordinates with y down
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    lm = (face() - centre) @ rot.T + centre
    _, _, roll = seed.rotation_degrees(seed.rotation_features(lm), ref)
    assert roll == pytest.approx(10.0)


def test_roll_wraps_to_plus_minus_180():
    assert seed.rotation_degrees(np.array([0, 0, -170.0]), np.array([0, 0, 170.0]))[2] == (
        pytest.approx(20.0)
    )
