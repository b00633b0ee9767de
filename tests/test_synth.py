import numpy as np
import pytest

from hw_sim import synth


def test_expressions_move_whole_regions_not_only_the_seed_pairs():
    base = synth.base_face().landmarks
    hw = base[16, 0] - base[0, 0]
    jaw = synth.expression_landmarks(base, {"jawOpen": 1.0}) - base
    assert jaw[8, 1] == pytest.approx(synth.JAW_OPEN_DROP * hw)  # chin drops
    assert (jaw[[5, 6, 7, 9, 10, 11, 56, 57, 58, 65, 66, 67], 1] > 0).all()  # jaw line, lips
    assert (jaw[[27, 30, 33, 36, 45, 50, 51, 52, 62], :] == 0).all()  # upper face stays
    smile = synth.expression_landmarks(base, {"mouthSmileLeft": 1.0}) - base
    assert smile[54, 1] < 0 and smile[54, 0] > 0  # the image-right corner lifts, widens
    assert (smile[[53, 55, 64], 1] < 0).all() and (smile[48] == 0).all()


def test_render_is_deterministic_and_truth_matches_script(tmp_path):
    script = synth.Script()
    script.hold(2)
    script.bump("eyeBlinkRight", 0.8, ramp=2, hold=1, gap=0)
    a = list(synth.render_frames(script, noise=2.0, seed=5))
    b = list(synth.render_frames(script, noise=2.0, seed=5))
    assert len(a) == len(script.amounts)
    for (ia, la), (ib, lb) in zip(a, b, strict=True):
        assert np.array_equal(ia, ib) and np.array_equal(la, lb)
    # the blinking lid comes down in the truth on the scripted frames only
    lid = [lm[37, 1] for _, lm in a]
    assert lid[0] == lid[1] < max(lid)


def test_roll_pose_rotates_the_truth(tmp_path):
    face = synth.base_face()
    depths = synth.person_depths()
    centre = face.landmarks.mean(axis=0)
    pts = synth.posed(face.landmarks, depths, centre, synth.Pose(roll=20), face.head_width)
    v = pts[15] - pts[16]
    v0 = face.landmarks[15] - face.landmarks[16]
    turned = np.degrees(np.arctan2(v[1], v[0]) - np.arctan2(v0[1], v0[0]))
    assert abs(turned - 20) < 0.5  # the pinhole camera: 15 and 16 lie at slightly different depths


def test_written_video_reads_back_with_its_truth(calib_test_video, calib_test_truth):
    import cv2

    cap = cv2.VideoCapture(str(calib_test_video))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == len(calib_test_truth["frames"])
    start, end = calib_test_truth["takes"]["test"]
    assert calib_test_truth["takes"]["calibration"][1] == start < end == n
    amounts = [f["amounts"] for f in calib_test_truth["frames"][start:end]]
    for shape in synth.SEED_EXPRESSIONS:  # each at several amounts, not only the maximum
        peaks = {round(a.get(shape, 0), 2) for a in amounts}
        assert len(peaks) > 5
