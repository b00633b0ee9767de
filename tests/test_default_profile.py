"""The default profile against the seed on the same synthetic video, and its behaviour a user
notices: weights before any calibration, tracking instead of detecting, a neutral in the
calibration file. `facear bench track` prints the full comparison."""

import json

import numpy as np
import pytest

from device import config
from device.cmd_accuracy import measure
from device.factory import build_pipeline
from device.sources import VideoFile
from hw_sim.synth import SEED_EXPRESSIONS


@pytest.fixture(scope="module")
def results(calib_test_video):
    return {
        p: measure(config.load(None, {"tracking.profile": p}), calib_test_video)
        for p in ("seed", "default")
    }


def by_shape(result):
    return {s["shape"]: s for s in result["shapes"]}


def test_default_profile_follows_every_seed_shape(results):
    default = by_shape(results["default"])
    for shape in SEED_EXPRESSIONS:
        s = default[shape]
        assert s["pearson_all"] >= 0.9, (shape, s)
        assert s["spearman_driven"] >= 0.9, (shape, s)
        assert s["crosstalk"] <= 0.1, (shape, s)


def test_default_profile_beats_the_seed_where_the_seed_is_weak(results):
    seed, default = by_shape(results["seed"]), by_shape(results["default"])
    worst_seed = min(seed[s]["pearson_all"] for s in SEED_EXPRESSIONS)
    worst_default = min(default[s]["pearson_all"] for s in SEED_EXPRESSIONS)
    assert worst_default > worst_seed + 0.1
    assert max(default[s]["crosstalk"] for s in SEED_EXPRESSIONS) < max(
        seed[s]["crosstalk"] for s in SEED_EXPRESSIONS
    )
    assert results["default"]["lag_frames"] <= results["seed"]["lag_frames"]
    # the fits' larger boxes follow brows and lids further for a little more point error
    le = results["default"]["landmark_error"]
    assert le["face_share"] == 1.0 and le["mean_pct_iod"] < 2.0


def test_weights_before_calibration_and_tracking_mode(calib_test_video):
    pipeline = build_pipeline(config.load(None))
    camera = VideoFile(calib_test_video)
    results = [pipeline.process(f) for _, f in zip(range(60), camera.frames(), strict=False)]
    camera.close()
    assert all(r.face and not r.calibrated for r in results)
    assert len(results[0].weights) == 29  # every shape, from the built-in defaults
    jaw = [r.weights["jawOpen"] for r in results]
    assert max(jaw[25:40]) > min(jaw[:15]) + 0.3  # the take's jaw opening shows uncalibrated
    detected = sum(r.observation.detected for r in results)
    assert detected <= 3  # detect once, then track (plus a background check every 30)
    assert all(isinstance(a, float) for a in results[-1].rotation)


def test_calibration_file_has_a_neutral(calib_test_video, tmp_path):
    import subprocess
    import sys

    cal = tmp_path / "cal.json"
    r = subprocess.run(
        [sys.executable, "-m", "device", "track", str(calib_test_video), "--max-frames", "200",
         "--calibrate-frames", "198", "--save-calibration", str(cal), "--out", "/dev/null"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    doc = json.loads(cal.read_text())
    assert doc["profile"] == "default"
    jaw = doc["shapes"]["jaw_drop"]
    assert jaw["min"] <= jaw["neutral"] < jaw["max"]
    assert np.isfinite([v for s in doc["shapes"].values() for v in s.values()]).all()
