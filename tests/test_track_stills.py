"""`facear track` on images: a folder of photos is a set of unrelated stills, each tracked on
its own (the same record in the folder as alone), a calibration take over photos of one person
takes one sample per photo, and `--sequence` tracks a folder of a video's frames as the video."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import pytest
from helpers import need_shared

from hw_sim import synth

SEED_CAL = ("--profile", "seed")


def facear(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "device", *args], capture_output=True, text=True, timeout=300
    )


def track(*args: str) -> list[dict]:
    r = facear("track", *args)
    assert r.returncode == 0, r.stderr
    return [json.loads(line) for line in r.stdout.splitlines()]


def without_place(record: dict) -> dict:
    """A record less its place in the input (frame number and time)."""
    return {k: v for k, v in record.items() if k not in ("frame", "t")}


def write_photos(folder: Path, shots: list[tuple[dict, synth.Pose]]) -> list[Path]:
    """Synthetic photos of the astronaut (colour PNG), one per (expression amounts, pose)."""
    folder.mkdir()
    script = synth.Script(amounts=[a for a, _ in shots], poses=[p for _, p in shots])
    paths = []
    for i, (image, _) in enumerate(synth.render_frames(script)):
        paths.append(folder / f"photo{i}.png")
        cv2.imwrite(str(paths[-1]), image)
    return paths


@pytest.fixture(scope="module")
def photos(tmp_path_factory) -> list[Path]:
    """Two unlike photos: at rest facing the camera; jaw open, turned, smaller and elsewhere."""
    return write_photos(
        tmp_path_factory.mktemp("stills") / "photos",
        [
            ({}, synth.Pose()),
            ({"jawOpen": 1.0}, synth.Pose(yaw=25.0, pitch=-10.0, tx=70.0, ty=25.0, scale=0.8)),
        ],
    )


@pytest.fixture(scope="module")
def take(tmp_path_factory) -> tuple[list[dict], Path]:
    """`--calibrate-frames 3` (seed) over four photos of one person: at rest, jaw open,
    smiling, then one with the jaw half open; its records and the calibration it saved."""
    folder = tmp_path_factory.mktemp("take") / "person"
    write_photos(
        folder,
        [
            ({}, synth.Pose()),
            ({"jawOpen": 1.0}, synth.Pose()),
            ({"mouthSmileLeft": 1.0, "mouthSmileRight": 1.0}, synth.Pose()),
            ({"jawOpen": 0.5}, synth.Pose()),
        ],
    )
    cal = folder.parent / "seed.json"
    recs = track(str(folder), *SEED_CAL, "--calibrate-frames", "3", "--save-calibration", str(cal))
    return recs, cal


def assert_same_as_alone(folder: Path, paths: list[Path], *args: str) -> list[dict]:
    together = track(str(folder), *args)
    assert [r["frame"] for r in together] == list(range(len(paths)))
    for path, rec in zip(paths, together, strict=True):
        alone = track(str(path), *args)
        assert len(alone) == 1
        assert without_place(rec) == without_place(alone[0]), path.name
    return together


@pytest.mark.parametrize("profile", ["default", "seed"])
def test_a_folder_of_photos_gives_each_photo_what_it_gives_alone(photos, profile, request):
    args = ("--profile", profile)
    if profile == "seed":  # the seed has weights and a pose only once calibrated
        args += ("--calibration", str(request.getfixturevalue("take")[1]))
    recs = assert_same_as_alone(photos[0].parent, photos, *args)
    assert all(r["face"] and r["weights"] for r in recs)
    yaw = [r["rotation"]["yaw"] for r in recs]
    assert yaw[1] - yaw[0] > 15  # the second head is turned 25 degrees: no pose carried over
    assert recs[1]["weights"]["jawOpen"] > recs[0]["weights"]["jawOpen"] + 0.25
    if profile == "default":  # uncalibrated: weights against the typical face, not the photo's
        # own rest learnt from itself (which would read every photo as neutral)
        assert max(recs[1]["weights"].values()) > 0.5 and not recs[1]["calibrated"]


def test_unrelated_real_photos_in_a_folder_match_the_photos_alone(tmp_path):
    faces = need_shared("devdata", "faces")
    folder = tmp_path / "people"
    folder.mkdir()
    paths = [folder / name for name in ("Adam_Sandler_01.jpg", "Andy_Roddick_21.jpg")]
    for path in paths:
        shutil.copy(faces / path.name, path)
    recs = assert_same_as_alone(folder, paths)  # the default profile on the mesh backend
    assert all(r["face"] for r in recs)


def test_a_calibration_take_over_photos_takes_one_sample_per_photo(take):
    recs, cal = take
    doc = json.loads(cal.read_text())
    assert doc["samples"] == 3  # a still's measurement is whole: no smoother to fill first
    jaw = doc["shapes"]["jaw_open"]
    assert jaw["max"] - jaw["min"] > 0.05  # the second photo's open jaw spans the range
    assert [r["calibrated"] for r in recs] == [False, False, False, True]
    assert 0.2 < recs[3]["weights"]["jawOpen"] < 0.8  # half open, against the take's range


def test_sequence_tracks_a_folder_of_frames_as_the_video(calib_test_video, tmp_path):
    frames = 20
    folder = tmp_path / "frames"
    folder.mkdir()
    cap = cv2.VideoCapture(str(calib_test_video))
    for i in range(frames):
        ok, image = cap.read()
        assert ok
        cv2.imwrite(str(folder / f"{i:04d}.png"), image)  # lossless: the same colour frames
    cap.release()
    video = track(str(calib_test_video), "--max-frames", str(frames))
    sequence = track(str(folder), "--sequence")
    assert len(sequence) == frames and all(r["face"] for r in sequence)
    assert sequence == video  # the same tracking, smoothing and auto neutral frame by frame


def test_bench_stills_tells_photos_tracked_alone_from_photos_tracked_as_a_video(photos):
    r = facear("bench", "stills", "--faces", str(photos[0].parent), "--json")
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert report["photos"] == 2
    for res in report["results"]:  # default, then the seed (calibrated on the photos)
        assert res["alone"]["faces"] == 2, res["profile"]
        assert res["folder"] == {
            "faces": 2,
            "face_differs": 0,
            "max_pose_diff_deg": 0.0,
            "max_weight_diff": 0.0,
            "same_record": 2,
        }
        # as a video, the turned head's pose is smoothed from the first photo's (a frame
        # later: a few degrees short of the turn)
        assert res["sequence"]["max_pose_diff_deg"] > 1.0, res
        assert res["sequence"]["same_record"] < 2


def test_sequence_on_a_video_says_it_changes_nothing(calib_test_video):
    r = facear("track", str(calib_test_video), "--sequence", "--max-frames", "3")
    assert r.returncode == 0, r.stderr
    assert "--sequence is for a folder of images" in r.stderr
    assert r.stdout == facear("track", str(calib_test_video), "--max-frames", "3").stdout
