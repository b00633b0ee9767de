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


def test_the_video_is_small_and_lossy_unless_asked(calib_test_video, calib_test_truth):
    """VP8: about 12 MB a minute at 640x480 (FFV1 made 600); the truth says which codec."""
    minutes = len(calib_test_truth["frames"]) / calib_test_truth["fps"] / 60
    assert calib_test_video.stat().st_size / minutes < 20e6
    assert calib_test_truth["codec"] == synth.LOSSY_CODEC == "VP80"


def _fake_video(folder, name: str, size: int, age: float) -> None:
    import os

    video = folder / name
    video.write_bytes(b"\0" * size)
    synth.truth_path(video).write_text("{}")
    os.utime(video, (1e9 + age, 1e9 + age))


def test_the_cache_drops_stale_then_least_recently_used_videos(tmp_path):
    v = synth.GENERATOR_VERSION
    _fake_video(tmp_path, f"synth-v{v - 1}-still-s0-n2-vp8.mkv", 10, 0)  # older generator
    _fake_video(tmp_path, f"synth-v{v}-still-s0-n2.mkv", 10, 1)  # older naming (FFV1 era)
    _fake_video(tmp_path, f"synth-v{v}-step-s0-n0-vp8.mkv", 400, 2)  # least recently used
    _fake_video(tmp_path, f"synth-v{v}-motion-s0-n0-vp8.mkv", 400, 3)
    keep = tmp_path / f"synth-v{v}-calib-test-s0-n0-vp8.mkv"
    _fake_video(tmp_path, keep.name, 400, 0)  # just written (its mtime does not matter)
    removed = synth.prune_cache(tmp_path, keep=keep, limit=1000)
    assert sorted(p.name for p in removed) == sorted(
        [
            f"synth-v{v - 1}-still-s0-n2-vp8.mkv",
            f"synth-v{v}-still-s0-n2.mkv",
            f"synth-v{v}-step-s0-n0-vp8.mkv",
        ]
    )
    assert sorted(p.name for p in tmp_path.glob("*.mkv")) == sorted(
        [keep.name, f"synth-v{v}-motion-s0-n0-vp8.mkv"]
    )
    assert not synth.truth_path(tmp_path / f"synth-v{v}-step-s0-n0-vp8.mkv").exists()


def test_facear_cache_lists_and_cleans(tmp_path):
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    folder = tmp_path / "facear"
    folder.mkdir()
    _fake_video(folder, "synth-v5-still-s0-n2-vp8.mkv", 1000, 0)
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path)}
    cmd = [sys.executable, "-m", "device", "cache", "--json"]
    doc = json.loads(
        subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True, check=True).stdout
    )
    assert doc["folder"] == str(folder) and doc["bytes"] == 1002 and len(doc["files"]) == 2
    out = subprocess.run(
        [*cmd[:-1], "--clean"], cwd=root, env=env, capture_output=True, text=True, check=True
    ).stdout
    assert "removed 2 files" in out and not any(folder.iterdir())


def test_head_leakage_counts_lost_faces_but_not_the_frames_the_lag_leaves_unpaired():
    """The last take of a head video ends the video: records `lag` frames behind the truth
    leave its last frames without a record, which are no lost face (they made every shape's
    movement under pitch with a held expression read 1.0)."""
    from hw_sim import evaluate

    truth = {"takes": {"neutral": [0, 10], "pitch": [10, 20]}}

    def record(i: int, face: bool = True) -> dict:
        return {"frame": i, "face": face, "weights": {"jawOpen": 0.1} if face else {}}

    lag = 2
    records = [record(i) for i in range(20)]  # frames 0-19: truth frames 18, 19 unpaired
    assert evaluate.head_leakage(records, truth, lag)["pitch"]["jawOpen"] == 0.0
    records[15] = record(15, face=False)
    assert evaluate.head_leakage(records, truth, lag)["pitch"]["jawOpen"] == 1.0


def test_head_leakage_leaves_out_the_records_of_the_next_takes_first_frames():
    """A sweep followed by a take that starts with an expression held (the head scenario's
    "jaw" after "pitch"): with records `lag` frames behind, the sweep's last truth frames
    pair with records of the jaw take, whose jawOpen is no movement under pitch."""
    from hw_sim import evaluate

    truth = {"takes": {"neutral": [0, 10], "pitch": [10, 20], "jaw": [20, 30]}}
    lag = 2
    records = [
        {"frame": i, "face": True, "weights": {"jawOpen": 0.6 if i >= 20 else 0.1}}
        for i in range(30)
    ]
    assert evaluate.head_leakage(records, truth, lag)["pitch"]["jawOpen"] == 0.0
    records[17]["weights"] = {"jawOpen": 0.4}  # truth frame 15, in the sweep: a real leak
    assert evaluate.head_leakage(records, truth, lag)["pitch"]["jawOpen"] == pytest.approx(0.3)
