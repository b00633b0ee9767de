"""The synthetic generator's multi-person mode: photos of ../shared/devdata/faces (or
$FACEAR_FACES) turned into synthetic people. Skips where the folder is absent (a user's clone)."""

from pathlib import Path

import cv2
import numpy as np
import pytest
from helpers import require

from device.core.face3d import HEAD_POSE_POINTS, MEAN_FACE, PoseEstimator
from hw_sim import synth

FACES = synth.faces_dir()


@pytest.fixture
def faces() -> None:
    where = f"{FACES} (../shared/devdata/faces; or set FACEAR_FACES)"
    require((FACES / "landmarks.json").is_file(), f"no faces folder at {where}")


needs_faces = pytest.mark.usefixtures("faces")


def test_split_alternates_over_the_sorted_names():
    halves = synth.split(["carol", "alice", "bob", "dave"])
    assert halves == {"alice": "derive", "bob": "report", "carol": "derive", "dave": "report"}


@needs_faces
def test_split_of_the_people_is_deterministic_and_disjoint():
    names = synth.person_names()
    derive, report = synth.people("derive"), synth.people("report")
    assert len(names) == 120 and len(derive) == len(report) == 60
    assert not set(derive) & set(report) and set(derive) | set(report) == set(names)
    assert synth.split(reversed(names)) == synth.split(names)
    assert synth.people("derive") == derive


@pytest.fixture(scope="session")
def people_clips(synth_dir: Path) -> dict[str, Path]:
    """A few people (two of derive, one of report) in the short sampler scenario, cached;
    lossless, as the iris and patch checks measure tenths of a pixel."""
    names = [*synth.people("derive")[:2], synth.people("report")[0]]
    return {
        n: synth.cached_video("sampler", person=n, folder=synth_dir, lossless=True) for n in names
    }


def _frames(video: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(video))
    out = []
    while True:
        ok, frame = cap.read()
        if not ok:
            return out
        out.append(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY).astype(np.float32))


def _ncc(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a - a.mean(), b - b.mean()
    return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()))


def _patch(img: np.ndarray, p: np.ndarray, r: int = 7) -> np.ndarray:
    return cv2.getRectSubPix(img, (2 * r + 1, 2 * r + 1), (float(p[0]), float(p[1])))


def _peak(truth: dict, take: str, key) -> int:
    a, b = truth["takes"][take]
    return max(range(a, b), key=lambda i: key(truth["frames"][i]))


@needs_faces
def test_people_clips_truth_follows_the_frames(people_clips):
    """Where the truth moves a point, the image moved with it: the patch around the true
    point at the take's peak matches the still frame's patch around its rest position, and
    better than the patch left at the rest position does (the lower lip on jawOpen, the inner
    eye corners on the pitch and yaw swings: points the warp moves without much deforming)."""
    for name, video in people_clips.items():
        truth = synth.load_truth(synth.truth_path(video))
        assert truth["person"] == name and truth["split"] in synth.SPLITS
        assert truth["codec"] == synth.LOSSLESS_CODEC and truth["size"] == [640, 480]
        frames = _frames(video)
        assert len(frames) == len(truth["frames"])
        rest = np.asarray(truth["frames"][0]["landmarks"])
        jaw = rest[16, 0] - rest[0, 0]
        assert synth.PERSON_JAW_PX[0] - 1 < jaw < synth.PERSON_JAW_PX[1] + 1  # the placement
        checks = [
            ("jawOpen", lambda f: f["amounts"].get("jawOpen", 0), (57,)),
            ("pitch", lambda f: f["pose"]["pitch"], (39, 42)),
            ("yaw", lambda f: -f["pose"]["yaw"], (39, 42)),
        ]
        for take, key, points in checks:
            i = _peak(truth, take, key)
            at_truth, left_behind = [], []
            for point in points:
                moved = np.asarray(truth["frames"][i]["landmarks"])[point]
                assert np.linalg.norm(moved - rest[point]) > 8, (name, take, point)
                ref = _patch(frames[0], rest[point])
                at_truth.append(_ncc(_patch(frames[i], moved), ref))
                left_behind.append(_ncc(_patch(frames[i], rest[point]), ref))
            score, stale = np.mean(at_truth), np.mean(left_behind)
            assert score > 0.8 and score > stale + 0.05, (name, take, score, stale)


@needs_faces
def test_lips_roll_in_thinner_on_mouth_roll(people_clips):
    for video in people_clips.values():
        truth = synth.load_truth(synth.truth_path(video))
        i = _peak(truth, "mouthRollLower", lambda f: f["amounts"].get("mouthRollLower", 0))
        rest, rolled = (np.asarray(truth["frames"][k]["landmarks"]) for k in (0, i))
        # the lower lip's red (outer edge 57 to inner edge 66) keeps a quarter of its height
        assert rolled[57, 1] - rolled[66, 1] == pytest.approx(
            0.25 * (rest[57, 1] - rest[66, 1]), abs=0.05
        )
        assert np.allclose(rolled[60:68], rest[60:68])  # the inner edge stays


def _dark_centroid(img: np.ndarray, eye: np.ndarray) -> np.ndarray:
    """The centroid of the darkest third of the pixels inside the eye's outline."""
    mask = np.zeros(img.shape, np.uint8)
    cv2.fillPoly(mask, [np.round(eye).astype(np.int32)], 1)
    ys, xs = np.nonzero(mask)
    vals = img[ys, xs]
    dark = vals <= np.percentile(vals, 33)
    return np.array([xs[dark].mean(), ys[dark].mean()])


@needs_faces
def test_the_iris_moves_inside_the_eye_on_eye_look(people_clips):
    """eyeLookOutLeft moves the subject's left eye's (image right) dark iris to the image's
    right, the lids and the other eye stay; eyeLookUpRight moves the other eye's true iris up
    and leaves this eye as it was. (The dark centroid is checked sideways only: with the lids
    still, as the generator keeps them, a vertical gaze of a few pixels barely moves it.)"""
    for name, video in people_clips.items():
        truth = synth.load_truth(synth.truth_path(video))
        frames = _frames(video)
        rest = np.asarray(truth["frames"][0]["landmarks"])
        for take, moving, still, axis, sign in (
            ("eyeLookOutLeft", slice(42, 48), slice(36, 42), 0, 1),
            ("eyeLookUpRight", slice(36, 42), slice(42, 48), 1, -1),
        ):
            i = _peak(truth, take, lambda f, t=take: f["amounts"].get(t, 0))
            assert np.allclose(truth["frames"][i]["landmarks"], rest)  # the lids stay
            side = "left" if moving.start == 42 else "right"
            iris = np.subtract(truth["frames"][i]["iris"][side], truth["frames"][0]["iris"][side])
            assert sign * iris[axis] > 1.5, (name, take, iris)
            other = _dark_centroid(frames[i], rest[still]) - _dark_centroid(frames[0], rest[still])
            assert np.abs(other).max() < 0.05, (name, take, other)
            if axis == 0:
                shift = _dark_centroid(frames[i], rest[moving]) - _dark_centroid(
                    frames[0], rest[moving]
                )
                assert shift[0] > 0.1 * iris[0], (name, take, shift, iris)


@needs_faces
def test_a_gaze_moves_nothing_outside_the_eyes():
    """The iris points connect only to the lids: a frame looking sideways and up differs from
    the still one inside the eyes' outlines alone (rendered exactly, without a codec)."""
    face = synth.load_person(synth.people("report")[1])
    script = synth.Script()
    script.hold(1)
    script.hold(1, {"eyeLookOutLeft": 1.0, "eyeLookUpRight": 1.0})
    (still, lm), (looking, _) = synth.render_frames(script, face=face)
    inside = np.zeros(still.shape[:2], np.uint8)
    for eye in (slice(36, 42), slice(42, 48)):
        cv2.fillPoly(inside, [np.round(lm[eye]).astype(np.int32)], 1)
    inside = cv2.dilate(inside, np.ones((3, 3), np.uint8))
    changed = np.any(still != looking, axis=2)
    assert changed[inside > 0].sum() > 20  # the irises moved
    assert not changed[inside == 0].any()


@needs_faces
@pytest.mark.parametrize("axis", ["pitch", "yaw", "roll"])
def test_a_turn_of_a_person_changes_its_angle_by_the_scripted_amount(axis):
    """The head's angles, solved against the person's own 3-D face, change by the scripted
    turn alone, whatever the photo's own pose (one near-frontal, one turned photo)."""
    for name in (synth.people("report")[0], "Adam_Sandler_01"):  # the latter: yaw ~17 degrees
        face = synth.load_person(name)
        model = np.column_stack([MEAN_FACE[:, :2], synth.region_depths(synth._person_seed(name))])
        warper = synth.Warper(face)
        angles = []
        for deg in (0.0, 15.0):
            pts = warper.mesh(face.landmarks, synth.Pose(**{axis: deg}))[:68]
            angles.append(PoseEstimator(model, HEAD_POSE_POINTS).estimate(pts, synth.SIZE).angles)
        change = dict(zip(("pitch", "yaw", "roll"), np.subtract(angles[1], angles[0]), strict=True))
        assert change[axis] == pytest.approx(15.0, abs=1.5), (name, change)
        assert max(abs(v) for k, v in change.items() if k != axis) < 1.5, (name, change)


def test_head_scenario_sweeps_one_axis_at_a_time_to_20_degrees():
    s = synth.SCENARIOS["head"](0)
    for take, (a, b) in s.takes.items():
        axis = take.rpartition("-")[2]
        held = synth.HELD.get(take.rpartition("-")[0] or take, {})
        for amounts, pose in zip(s.amounts[a:b], s.poses[a:b], strict=True):
            assert amounts == held
            for other in synth.HEAD_AXES:
                if other != axis:
                    assert getattr(pose, other) == 0.0
        if axis in synth.HEAD_AXES:
            swing = [getattr(p, axis) for p in s.poses[a:b]]
            assert max(swing) == pytest.approx(20.0, abs=0.1) and min(swing) < -19.9


def test_every_arkit_shape_is_scripted_or_named_as_not():
    from device.core.arkit import ARKIT_NAMES

    scripted = set(synth.ALL_SHAPES)
    assert scripted.isdisjoint(synth.NOT_SCRIPTED)
    assert scripted | set(synth.NOT_SCRIPTED) == set(ARKIT_NAMES)
    more = synth.SCENARIOS["more-shapes"](0)
    driven = {k for a in more.amounts for k, v in a.items() if v > 0}
    assert driven == set(synth.NEW_SHAPES) and "cheekPuff" in synth.NOT_SCRIPTED


def test_astronaut_truth_says_who_it_is(calib_test_truth):
    assert calib_test_truth["person"] == "astronaut" and calib_test_truth["split"] is None
    assert calib_test_truth["codec"] == synth.LOSSY_CODEC
    assert calib_test_truth["photo_pose"] == {"pitch": 0.0, "yaw": 0.0, "roll": 0.0}


def test_an_unknown_person_is_named_with_the_folder(tmp_path):
    (tmp_path / "landmarks.json").write_text('{"faces": {"a.jpg": [[0, 0]]}}')
    with pytest.raises(ValueError, match=r"landmarks.json: faces\['a.jpg'\]: expected 68"):
        synth.person_names(tmp_path)
    with pytest.raises(FileNotFoundError, match="landmarks.json: no such file"):
        synth.load_person("x", tmp_path / "none")


@needs_faces
def test_synth_cli_writes_one_person_and_names_an_unknown_one(tmp_path):
    import subprocess
    import sys

    def facear(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "device", *args], capture_output=True, text=True, timeout=300
        )

    name = synth.people("report")[2]
    done = facear("synth", str(tmp_path / "p.avi"), "--person", name, "--scenario", "sampler")
    assert done.returncode == 0, done.stderr
    truth = synth.load_truth(tmp_path / "p.truth.json")
    assert truth["person"] == name and truth["split"] == "report" and truth["codec"] == "MJPG"
    bad = facear("synth", str(tmp_path / "x.mkv"), "--person", "Nobody_00")
    assert bad.returncode == 2 and "no person 'Nobody_00'" in bad.stderr
    assert not (tmp_path / "x.mkv").exists()


@needs_faces
def test_the_default_profile_reads_a_nod_and_a_turn_of_these_people_to_3_degrees(people_clips):
    """On the sampler's pitch and yaw swings (to 20 degrees), the head angles the default
    profile reports (before smoothing) follow the scripted turn: mean absolute error over the
    three people below 3 degrees on each axis, from the still face's angle. Solved with the
    mesh's depth weighted as its image positions (mesh_features.DEPTH_WEIGHT = 1) the nods
    read 3.6 degrees off: 0.65-0.85 of the pitch."""
    from device.core import mesh_features
    from device.service import config
    from device.service.config import pipeline_for
    from device.tracking.sources import VideoFile

    errors: dict[str, list[float]] = {"pitch": [], "yaw": []}
    for video in people_clips.values():
        truth = synth.load_truth(synth.truth_path(video))
        cfg = config.load(None)
        tracker = pipeline_for(cfg).tracker
        camera = VideoFile(video)
        angles = []
        for frame in camera.frames():
            points = tracker.track(frame.gray, frame.color).mesh.points
            head = mesh_features.head_pose(points, mesh_features.solve_pose(points))
            angles.append(head.angles)
        camera.close()
        rest = np.median(angles[slice(*truth["takes"]["still"])], axis=0)
        for k, axis in enumerate(("pitch", "yaw")):
            a, b = truth["takes"][axis]
            got = [angles[i][k] - rest[k] for i in range(a, b)]
            true = [truth["frames"][i]["pose"][axis] for i in range(a, b)]
            errors[axis].append(float(np.mean(np.abs(np.subtract(got, true)))))
    assert np.mean(errors["pitch"]) < 3.0, errors
    assert np.mean(errors["yaw"]) < 3.0, errors
