import json
import os

import numpy as np
import pytest

from device.core.arkit import SEED_SHAPES, arkit_name, swap_side
from device.core.calibration import Calibration, CalibrationTake
from device.core.errors import CalibrationFileError
from device.core.filters import MovingAverage


def test_sma_is_a_true_sliding_window():
    sma = MovingAverage(5)
    outs = [float(sma.update(v / 30, np.array([float(v)]))[0]) for v in range(1, 9)]
    # the mean of what is in the window so far, then of the last five
    assert outs[:5] == [1.0, 1.5, 2.0, 2.5, 3.0]
    assert outs[5:] == [4.0, 5.0, 6.0]
    assert sma.ready
    sma.reset()
    assert not sma.ready


def test_sma_averages_each_landmark():
    sma = MovingAverage(2)
    sma.update(0, np.array([[0.0, 10.0], [4.0, 4.0]]))
    out = sma.update(0, np.array([[2.0, 20.0], [4.0, 8.0]]))
    np.testing.assert_allclose(out, [[1.0, 15.0], [4.0, 6.0]])


def test_seed_names_map_to_the_subjects_side():
    assert arkit_name("left_brow_raise") == "browOuterUpRight"
    assert arkit_name("left_smile") == "mouthSmileRight"
    assert arkit_name("right_eye_closed") == "eyeBlinkLeft"
    assert arkit_name("jaw_open") == "jawOpen"
    assert arkit_name("left_smile", mirror=True) == "mouthSmileLeft"
    assert swap_side("eyeBlinkLeft") == "eyeBlinkRight"


def calibration() -> Calibration:
    return Calibration(
        profile="seed",
        landmarks="dlib",
        lo={s: 0.1 for s in SEED_SHAPES},
        hi={s: 0.3 for s in SEED_SHAPES},
        rotation_reference={"pitch": 0.08, "yaw": 0.47, "roll": 91.0},
        samples=500,
    )


def test_calibration_round_trip(tmp_path):
    path = tmp_path / "cal.json"
    calibration().save(path)
    doc = json.loads(path.read_text())
    assert doc["kind"] == "facear-calibration" and doc["schema"] == 1
    assert doc["profile"] == "seed" and doc["landmarks"] == "dlib" and doc["created"]
    assert doc["shapes"]["jaw_open"] == {"min": 0.1, "max": 0.3}
    back = Calibration.load(path)
    assert back.lo == calibration().lo and back.rotation_reference["roll"] == 91.0
    assert [p.name for p in tmp_path.iterdir()] == ["cal.json"]  # no temp file left


@pytest.mark.parametrize(
    "content, message",
    [
        ("", "corrupt or truncated"),
        ('{"kind": "facear-calibration", "schema": 1, "shapes": {"jaw_open": {"min"', "truncated"),
        ('{"kind": "facear-calibration", "schema": 99}', "schema 99 is not supported"),
        ('{"something": "else"}', "not a FaceAR calibration file"),
        (
            '{"kind": "facear-calibration", "schema": 1, "profile": "seed", '
            '"shapes": {"jaw_open": {"min": "a", "max": 1}}}',
            'shape "jaw_open"',
        ),
    ],
)
def test_bad_calibration_files_are_named(tmp_path, content, message):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(CalibrationFileError, match=message) as e:
        Calibration.load(path)
    assert str(path) in str(e.value)


def test_missing_calibration_file(tmp_path):
    with pytest.raises(CalibrationFileError, match="no such calibration file"):
        Calibration.load(tmp_path / "nope.json")


def test_save_replaces_atomically(tmp_path):
    path = tmp_path / "cal.json"
    path.write_text("old")
    os.chmod(path, 0o600)
    calibration().save(path)
    assert Calibration.load(path).samples == 500


def test_take_stops_at_needed():
    take = CalibrationTake(2)
    for _ in range(3):
        take.add(np.zeros(7), np.zeros(3))
    assert take.done and take.collected == 2
