import cv2
import numpy as np

from device.core.face3d import MEAN_FACE
from device.tracking.detect import make_detector
from device.tracking.landmarks import DlibLandmarker, Supersampled
from device.tracking.tracker import LandmarkTracker, box_from_landmarks, shape_residual
from hw_sim import synth


def test_shape_check_accepts_faces_and_rejects_junk():
    face = synth.base_face().landmarks
    assert shape_residual(face, MEAN_FACE[:, :2]) < 0.05
    opened = synth.expression_landmarks(face, {"jawOpen": 1.0, "mouthSmileLeft": 1.0})
    assert shape_residual(opened, MEAN_FACE[:, :2]) < 0.12
    junk = np.random.default_rng(0).uniform(0, 200, (68, 2))
    assert shape_residual(junk, MEAN_FACE[:, :2]) > 0.12


def test_tracker_follows_then_loses_then_finds_the_face():
    face = synth.base_face()
    gray = face.image.mean(axis=2).astype(np.uint8)
    blank = np.full_like(gray, 128)
    tracker = LandmarkTracker(make_detector("lbp"), Supersampled(DlibLandmarker()), 5)
    seen = [tracker.track(gray) for _ in range(12)]
    assert all(o is not None for o in seen)
    assert [o.detected for o in seen].count(True) <= 3  # first frame + background checks
    err = np.linalg.norm(seen[-1].landmarks - face.landmarks, axis=1).mean()
    assert err < 2.0  # pixels, supersampled fit on the photo itself
    box = box_from_landmarks(seen[-1].landmarks)
    assert box[0] < face.landmarks[30, 0] < box[0] + box[2]
    gone = [tracker.track(blank) for _ in range(30)]
    assert gone[-1] is None  # the background checks stop following an empty picture
    back = tracker.track(gray)
    assert back is not None and back.detected


def test_refined_brows_follow_a_raise_the_fit_stops_short_of():
    """dlib's shape prior holds a raised brow down; refine_points finds the brow's dark line."""
    from device.core.appearance import refine_points

    script = synth.Script()
    for amount in (0.0, 0.5, 1.0):
        script.hold(1, {"browOuterUpRight": amount})
    tracker = LandmarkTracker(make_detector("lbp"), Supersampled(DlibLandmarker()), 30)
    raised = {"fit": [], "refined": [], "true": []}
    for image, truth in synth.render_frames(script):
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        for _ in range(3):  # let the tracking-mode fit settle on this frame
            lm = tracker.track(gray).landmarks
        brow = [17, 18, 19]
        raised["fit"].append(-lm[brow, 1].mean())
        raised["refined"].append(-refine_points(gray, lm)[brow, 1].mean())
        raised["true"].append(-truth[brow, 1].mean())
    true = np.subtract(raised["true"][1:], raised["true"][0])
    fit = np.subtract(raised["fit"][1:], raised["fit"][0])
    refined = np.subtract(raised["refined"][1:], raised["refined"][0])
    assert (refined > 0.6 * true).all() and (refined < 1.3 * true).all(), (refined, true)
    assert np.abs(refined - true).max() < np.abs(fit - true).max()


def refinement_gain(shape, measure):
    """How far `measure` (points -> one number) moves from a neutral frame to one with
    `shape` at 1.0: on the true points, the tracking-mode fit and the refined fit."""
    from device.core.appearance import refine_points

    script = synth.Script()
    for amount in (0.0, 1.0):
        script.hold(1, {shape: amount})
    tracker = LandmarkTracker(make_detector("lbp"), Supersampled(DlibLandmarker()), 30)
    out = {"fit": [], "refined": [], "true": []}
    for image, truth in synth.render_frames(script):
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        for _ in range(3):  # let the tracking-mode fit settle on this frame
            lm = tracker.track(gray).landmarks
        for key, pts in (("fit", lm), ("refined", refine_points(gray, lm)), ("true", truth)):
            out[key].append(measure(pts))
    return tuple(v[1] - v[0] for v in (out["true"], out["fit"], out["refined"]))


def test_refined_brows_follow_a_lowered_brow_further_than_the_fit():
    """A lowered brow ends up below the fitted points; the search reaches down to it."""
    true, fit, refined = refinement_gain(
        "browDownLeft", lambda p: p[[22, 23, 24, 25, 26], 1].mean()
    )
    assert abs(refined - true) < 0.7 * abs(fit - true), (refined, fit, true)


def test_refined_cheeks_follow_a_bulge_further_than_the_fit():
    """The fit holds the cheek's contour; refine_points moves it onto the face's edge."""
    true, fit, refined = refinement_gain("cheekSquintRight", lambda p: -p[[1, 2], 0].mean())
    assert abs(refined - true) < 0.7 * abs(fit - true), (refined, fit, true)


def test_refined_lips_follow_a_press_further_than_the_fit():
    """The fit barely thins pressed lips; refine_points moves the upper lip's outer edge."""
    # the upper lip's outer edge beside corner 48
    true, fit, refined = refinement_gain("mouthPressRight", lambda p: p[49, 1])
    assert abs(refined - true) < 0.7 * abs(fit - true), (refined, fit, true)


def test_tracker_keeps_a_rolled_face_through_its_background_checks():
    """The detector finds only upright faces: the background check turns the frame upright
    about the tracked face first, or a head held at 20 degrees of roll would be dropped."""
    script = synth.Script()
    script.amounts.append({})
    script.poses.append(synth.Pose(roll=20.0))
    image, truth = next(synth.render_frames(script))
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    tracker = LandmarkTracker(make_detector("lbp"), Supersampled(DlibLandmarker()), 5)
    upright = synth.base_face().image.mean(axis=2).astype(np.uint8)
    assert tracker.track(upright) is not None  # acquired upright, then the head rolls
    seen = [tracker.track(gray) for _ in range(30)]  # six background checks
    assert all(o is not None for o in seen)
    err = np.linalg.norm(seen[-1].landmarks - truth, axis=1).mean()
    assert err < 3.0  # pixels
