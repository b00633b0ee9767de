"""`facear track` as a user runs it: a real subprocess on real files."""

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from hw_sim import synth

FACEAR = [sys.executable, "-m", "device"]
RECORD_KEYS = {
    "frame",
    "t",
    "face",
    "box",
    "landmarks",
    "weights",
    "rotation",
    "rotation_camera",
    "calibrated",
}


def facear(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*FACEAR, *args], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def short_clip(calib_test_video: Path, tmp_path_factory) -> Path:
    """The first 60 frames of the synthetic video (calibration take: jaw, then smile)."""
    out = tmp_path_factory.mktemp("clip") / "clip.mkv"
    cap = cv2.VideoCapture(str(calib_test_video))
    writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"FFV1"), 30, synth.SIZE)
    for _ in range(60):
        ok, image = cap.read()
        assert ok
        writer.write(image)
    writer.release()
    return out


def read_jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_missing_input_is_exit_2_and_named(tmp_path):
    r = facear("track", str(tmp_path / "nope.mp4"))
    assert r.returncode == 2
    assert "nope.mp4: no such file" in r.stderr


def test_non_video_file_is_exit_2(tmp_path):
    junk = tmp_path / "notes.mp4"
    junk.write_text("this is not a video\n" * 20)
    r = facear("track", str(junk))
    assert r.returncode == 2
    assert "notes.mp4: not a readable video" in r.stderr


def test_video_without_a_face_gives_face_false_records(tmp_path):
    blank = tmp_path / "wall.mkv"
    writer = cv2.VideoWriter(str(blank), cv2.VideoWriter_fourcc(*"FFV1"), 30, (320, 240))
    for i in range(8):
        writer.write(np.full((240, 320, 3), 90 + i, np.uint8))
    writer.release()
    out = tmp_path / "wall.jsonl"
    r = facear("track", str(blank), "--out", str(out))
    assert r.returncode == 0, r.stderr
    recs = read_jsonl(out)
    assert len(recs) == 8
    for i, rec in enumerate(recs):
        assert set(rec) == RECORD_KEYS
        assert rec["frame"] == i and rec["face"] is False
        assert rec["box"] is None and rec["landmarks"] is None and rec["weights"] == {}
        assert rec["rotation"] == {"pitch": None, "yaw": None, "roll": None}
        assert rec["rotation_camera"] == rec["rotation"]
    assert "no face found" in r.stderr


def test_image_folder_and_single_image(tmp_path):
    face = synth.base_face().image
    folder = tmp_path / "shots"
    folder.mkdir()
    cv2.imwrite(str(folder / "b.png"), face)
    cv2.imwrite(str(folder / "a.jpg"), np.zeros((100, 100, 3), np.uint8))
    for backend in (("--landmarks", "dlib", "--detector", "hog"), ()):  # and the defaults (mesh)
        r = facear("track", str(folder), *backend)
        assert r.returncode == 0, r.stderr
        recs = [json.loads(line) for line in r.stdout.splitlines()]
        assert [rec["face"] for rec in recs] == [False, True], backend  # a.jpg (black), b.png
    r = facear("track", str(folder / "b.png"), "--landmarks", "dlib", "--detector", "haar")
    rec = json.loads(r.stdout)
    assert rec["face"] and len(rec["landmarks"]) == 68


def test_calibrate_frames_then_weights_and_saved_calibration(short_clip, tmp_path):
    out, cal = tmp_path / "t.jsonl", tmp_path / "cal.json"
    r = facear(
        "track",
        str(short_clip),
        "--profile",
        "seed",
        "--calibrate-frames",
        "40",
        "--save-calibration",
        str(cal),
        "--out",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    recs = read_jsonl(out)
    assert len(recs) == 60 and all(rec["face"] for rec in recs)
    assert all(not rec["calibrated"] and rec["weights"] == {} for rec in recs[:40])
    for rec in recs[40:]:
        assert rec["calibrated"]
        assert set(rec["weights"]) == {
            "browOuterUpLeft",
            "browOuterUpRight",
            "jawOpen",
            "mouthSmileLeft",
            "mouthSmileRight",
            "eyeBlinkLeft",
            "eyeBlinkRight",
        }
        assert rec["seed_weights"]["jaw_open"] == rec["weights"]["jawOpen"]
        assert all(0.0 <= v <= 1.0 for v in rec["weights"].values())
        assert all(isinstance(v, float) for v in rec["rotation"].values())
    assert recs[1]["t"] == pytest.approx(1 / 30, abs=1e-4)
    doc = json.loads(cal.read_text())
    assert doc["profile"] == "seed" and doc["landmarks"] == "dlib"
    assert set(doc["shapes"]) == {
        "left_brow_raise",
        "right_brow_raise",
        "jaw_open",
        "left_smile",
        "right_smile",
        "left_eye_closed",
        "right_eye_closed",
    }
    # the take (first 40 frames) opens the jaw fully: its range is real
    assert doc["shapes"]["jaw_open"]["max"] > doc["shapes"]["jaw_open"]["min"]

    # the saved calibration, loaded again, gives the same weights on the same frames
    again = tmp_path / "again.jsonl"
    r = facear(
        "track",
        str(short_clip),
        "--profile",
        "seed",
        "--calibration",
        str(cal),
        "--max-frames",
        "50",
        "--out",
        str(again),
    )
    assert r.returncode == 0, r.stderr
    recs2 = read_jsonl(again)
    assert len(recs2) == 50 and all(rec["calibrated"] for rec in recs2)
    assert recs2[45]["weights"] == recs[45]["weights"]

    # an input that ends with the take (--max-frames N = --calibrate-frames N) makes the same
    # calibration: the take completes at the end of its last frame
    short = tmp_path / "short.json"
    r = facear(
        "track",
        str(short_clip),
        "--profile",
        "seed",
        "--calibrate-frames",
        "40",
        "--max-frames",
        "40",
        "--save-calibration",
        str(short),
        "--out",
        os.devnull,
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(short.read_text())["shapes"] == doc["shapes"]


def test_bad_calibration_file_exit_4(short_clip, tmp_path):
    cal = tmp_path / "cal.json"
    cal.write_text('{"kind": "facear-calibration", "schema": 1, "shapes": {')
    r = facear("track", str(short_clip), "--calibration", str(cal))
    assert r.returncode == 4 and "cal.json: corrupt or truncated" in r.stderr


def test_missing_model_exit_3(short_clip, tmp_path):
    dlib = ("--landmarks", "dlib")
    r = facear("track", str(short_clip), *dlib, "--dlib-model", str(tmp_path / "none.dat"))
    assert r.returncode == 3
    assert "none.dat does not exist" in r.stderr and "face-recognition-models" in r.stderr
    bad = tmp_path / "bad.dat"
    bad.write_bytes(b"\x00" * 100)
    r = facear("track", str(short_clip), *dlib, "--dlib-model", str(bad))
    assert r.returncode == 3 and "bad.dat is unreadable" in r.stderr
    r = facear("track", str(short_clip), "--landmarks", "lbf")
    assert r.returncode == 3 and "tracking.lbf_model" in r.stderr


def test_bad_flag_value_exit_78(short_clip, tmp_path):
    r = facear("track", str(short_clip), "--calibrate-frames", "0")
    assert r.returncode == 78 and "--calibrate-frames" in r.stderr
    cfg = tmp_path / "c.toml"
    cfg.write_text('[tracking]\ndetector = "sonar"\n')
    r = facear("track", str(short_clip), "--config", str(cfg))
    assert r.returncode == 78
    assert "tracking.detector = 'sonar'" in r.stderr and "'lbp', 'haar', 'hog'" in r.stderr


def test_the_calibration_take_ends_at_its_frame_when_a_live_camera_skips_frames(caplog):
    """A live camera that cannot keep up skips frames (gaps in the sequence numbers, as the
    demo's file camera and V4L2 do): the take still ends at the video's frame N, not after N
    delivered frames (the demo said "calibrating" until frame 452 of a 198-frame take)."""
    from device.core.frame import Frame
    from device.tracking.pipeline import track_frames

    class Pipeline:
        take = None
        ended_at = None
        seen = -1

        def start_calibration(self, samples, until=None):
            self.take = object()
            self.until = until

        def finish_calibration(self):
            self.take, self.ended_at = None, self.seen

        def process(self, frame):
            self.seen = frame.seq
            return frame.seq

    pipeline = Pipeline()
    frames = [Frame(None, seq / 30, seq) for seq in range(0, 600, 3)]  # two of three skipped
    assert list(track_frames(pipeline, frames, calibrate_frames=198)) == list(range(0, 600, 3))
    assert pipeline.ended_at == 195  # the last frame before 198; 67 frames were delivered
    assert pipeline.until == "frame 198"  # the log names the end, not 10**9 samples
