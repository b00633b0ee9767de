"""Head pose, frontalisation and the One Euro filter against values known by construction."""

import numpy as np
import pytest

from device.core import expressions
from device.core.face3d import MEAN_FACE, HeadPose, PoseEstimator, euler_degrees, rotation_matrix
from device.core.filters import MovingAverage, OneEuro
from hw_sim import synth


def project(angles, translation=(0.05, -0.02, 4.5)):
    return HeadPose(rotation_matrix(*angles), np.array(translation), 640.0, (320.0, 240.0))


@pytest.mark.parametrize("angles", [(0, 0, 0), (12, 0, 0), (0, -20, 0), (0, 0, 15), (8, 15, -10)])
def test_euler_round_trip_and_pose_recovery(angles):
    assert euler_degrees(rotation_matrix(*angles)) == pytest.approx(angles, abs=1e-9)
    points = project(angles).project(MEAN_FACE)
    pose = PoseEstimator().estimate(points, (640, 480))
    assert pose.angles == pytest.approx(angles, abs=0.05)


def test_signs_follow_the_documented_conventions():
    frontal = project((0, 0, 0)).project(MEAN_FACE)
    yawed = project((0, 20, 0)).project(MEAN_FACE)
    pitched = project((20, 0, 0)).project(MEAN_FACE)
    rolled = project((0, 0, 20)).project(MEAN_FACE)
    ears = [0, 16]
    # yaw > 0: the nose turns to the image's right of the ears; pitch > 0: nose up
    assert (yawed[30, 0] - yawed[ears, 0].mean()) > (frontal[30, 0] - frontal[ears, 0].mean())
    assert (pitched[30, 1] - pitched[ears, 1].mean()) < (frontal[30, 1] - frontal[ears, 1].mean())
    # roll > 0 clockwise on screen: the chin swings to the image's left of the bridge
    assert rolled[8, 0] - rolled[27, 0] < frontal[8, 0] - frontal[27, 0] - 10


def test_frontalise_removes_head_motion_and_keeps_expressions():
    base = MEAN_FACE[:, :2]
    opened = synth.expression_landmarks(base, {"jawOpen": 1.0})
    model = np.column_stack([opened, MEAN_FACE[:, 2]])
    for angles in [(0, 0, 0), (0, 20, 0), (0, 0, 20), (10, -15, 5)]:
        pose = project(angles)
        frontal = pose.frontalise(pose.project(model))
        # the jaw drop survives the turn, in head widths, within a few hundredths
        drop = frontal[8, 1] - base[8, 1]
        assert drop == pytest.approx(synth.JAW_OPEN_DROP, abs=0.03), angles
        assert np.abs(frontal[27:36] - base[27:36]).max() < 1e-6  # the nose stays put


def test_every_scripted_expression_drives_its_own_feature():
    """The feature table and the generator agree: each expression, applied to the mean face,
    moves its own feature in its own direction, and every other shape's feature by less than
    a fifth of what that shape's own expression moves it (the geometry, before any fit)."""
    base = MEAN_FACE[:, :2]
    eyes = np.array([expressions.TYPICAL_EYE_CONTRAST] * 2)
    neutral = expressions.measure(base, eyes)
    sides = {}  # shape -> (feature index, +1 or -1)
    for i, f in enumerate(expressions.FEATURES):
        sides.update({f.positive: (i, 1), f.negative: (i, -1)})
    shapes = [s for s in synth.EXPRESSIONS if not s.startswith("eyeBlink")]  # from the eyes'
    # appearance, not the landmarks
    moves = {
        s: expressions.measure(base + synth.EXPRESSIONS[s](base, 1.0, 1.0), eyes) - neutral
        for s in shapes
    }
    own = {s: sides[s][1] * moves[s][sides[s][0]] for s in shapes}
    for shape in shapes:
        assert own[shape] > 0.005, shape  # jaw widths, in its own direction
        others = {k: sides[k][1] * moves[shape][sides[k][0]] / own[k] for k in shapes if k != shape}
        assert max(others.values()) < 0.2, (shape, max(others, key=others.get))


def test_one_euro_smooths_a_still_signal_more_than_sma5_and_follows_a_step_sooner():
    """At the scale of the default profile's features (head widths): landmark noise of about
    0.002, an expression of about 0.05."""
    rng = np.random.default_rng(3)
    noise = rng.normal(0, 0.002, 300)
    euro, sma = OneEuro(0.9, 6.0), MovingAverage(5)
    out_e = [float(euro.update(i / 30, np.array([v]))[0]) for i, v in enumerate(noise)]
    out_s = [float(sma.update(i / 30, np.array([v]))[0]) for i, v in enumerate(noise)]
    assert np.std(out_e[30:]) < 0.8 * np.std(out_s[30:])
    euro, sma = OneEuro(0.9, 6.0), MovingAverage(5)
    step = [0.0] * 30 + [0.05] * 30
    e = [float(euro.update(i / 30, np.array([v]))[0]) for i, v in enumerate(step)]
    s = [float(sma.update(i / 30, np.array([v]))[0]) for i, v in enumerate(step)]
    half = lambda y: next(i for i in range(30, 60) if y[i] >= 0.025) - 30  # noqa: E731
    assert half(e) <= half(s)


def test_one_euro_runs_on_timestamps_not_calls():
    a, b = OneEuro(1.0, 0.0), OneEuro(1.0, 0.0)
    a.update(0.0, np.array([0.0]))
    b.update(0.0, np.array([0.0]))
    slow = a.update(1.0, np.array([1.0]))[0]  # one second later
    fast = b.update(0.01, np.array([1.0]))[0]  # ten milliseconds later
    assert slow > fast > 0
    assert b.update(0.01, np.array([5.0]))[0] == fast  # a repeated timestamp changes nothing


def test_measure_is_each_features_own_definition():
    """`measure` runs as one matrix product: it must agree with the table's definitions on
    any input (a feature that is not linear in the points would break this)."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        points, eyes = rng.normal(size=(68, 2)), rng.uniform(0, 1, size=2)
        direct = [f.measure(points, eyes) for f in expressions.FEATURES]
        assert expressions.measure(points, eyes) == pytest.approx(direct, abs=1e-12)
