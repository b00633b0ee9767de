"""The default profile against the seed on the same synthetic video, and its behaviour a user
notices: weights before any calibration, tracking instead of detecting, a neutral in the
calibration file. `facear bench track` prints the full comparison."""

import json

import numpy as np
import pytest

from device.cli.cmd_accuracy import measure
from device.service import config
from device.service.config import pipeline_for
from device.tracking.sources import VideoFile
from hw_sim.synth import SEED_EXPRESSIONS

# The default profile on the 68 points (dlib): the mesh backend's has tests/test_mesh_features.py
# and tests/test_mesh_profile.py.
DLIB = {"tracking.landmarks": "dlib"}


@pytest.fixture(scope="module")
def results(calib_test_video):
    return {
        p: measure(config.load(None, {"tracking.profile": p, **DLIB}), calib_test_video)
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


def test_weights_before_calibration_and_tracking_mode(calib_test_video_lossless):
    cfg = config.load(None, DLIB)
    pipeline = pipeline_for(cfg)
    camera = VideoFile(calib_test_video_lossless)
    results = [pipeline.process(f) for _, f in zip(range(60), camera.frames(), strict=False)]
    camera.close()
    assert all(r.face and not r.calibrated for r in results)
    assert len(results[0].weights) == 29  # every shape, from the built-in defaults
    jaw = [r.weights["jawOpen"] for r in results]
    assert max(jaw[25:40]) > min(jaw[:15]) + 0.3  # the take's jaw opening shows uncalibrated
    # the face at rest (the video's first 20 frames) reads as at rest, although it is not the
    # mean face the defaults were built on: the neutral is the face's own
    at_rest = [max(r.weights.values()) for r in results[8:20]]
    assert max(at_rest) < 0.15, at_rest
    # and what the console shows as the defaults is that neutral, not the mean face's
    shown = pipeline.profile.default_calibration().neutral
    assert np.allclose(list(shown.values()), pipeline.profile.auto_neutral.value)
    detected = sum(r.observation.detected for r in results)
    assert detected <= 3  # detect once, then track (plus a background check every 30)
    assert all(isinstance(a, float) for a in results[-1].rotation)


def test_calibration_file_has_a_neutral(calib_test_video, tmp_path):
    import subprocess
    import sys

    cal = tmp_path / "cal.json"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "device",
            "track",
            str(calib_test_video),
            "--max-frames",
            "200",
            "--calibrate-frames",
            "198",
            "--save-calibration",
            str(cal),
            "--out",
            "/dev/null",
            "--landmarks",
            "dlib",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads(cal.read_text())
    assert doc["profile"] == "default"
    jaw = doc["shapes"]["jaw_drop"]
    assert jaw["min"] <= jaw["neutral"] < jaw["max"]
    assert np.isfinite([v for s in doc["shapes"].values() for v in s.values()]).all()


def test_eye_patch_keeps_its_height_when_the_head_turns():
    """A turned eye narrows in the image but keeps its height; so must the patch read."""
    from device.core.appearance import eye_patch_model
    from device.core.face3d import MEAN_FACE, HeadPose, rotation_matrix

    patches = eye_patch_model(MEAN_FACE)

    def sides(yaw: float) -> np.ndarray:
        pose = HeadPose(rotation_matrix(0, yaw, 0), np.array([0, 0, 2.5]), 640.0, (320, 240))
        c = pose.project(patches).reshape(2, 3, 2)
        return np.stack(
            [np.linalg.norm(c[:, 1] - c[:, 0], axis=1), np.linalg.norm(c[:, 2] - c[:, 0], axis=1)]
        )

    front = sides(0.0)
    for yaw in (-20.0, 20.0):
        width, height = sides(yaw) / front
        assert np.all(np.abs(height - 1) < 0.07), height  # perspective only
        # the far eye narrows; a patch sized by the projected corners would shrink its height
        assert np.min(width) < 0.85, width


def test_eye_contrast_shrugs_off_resampling(monkeypatch):
    """Resampling by a fraction of a pixel (any turned head) softens fine texture; the
    filtered patch's contrast (median, then blur) moves less under it than the raw patch's."""
    import cv2

    from device.core import appearance

    rng = np.random.default_rng(3)
    gray = np.full((120, 160), 150.0)
    gray += rng.normal(0, 12, gray.shape)  # skin texture
    cv2.circle(gray, (80, 60), 9, 60.0, -1)  # the iris
    gray = np.clip(gray, 0, 255).astype(np.uint8)
    yy, xx = np.mgrid[0:120, 0:160].astype(np.float32)
    shifted = cv2.remap(gray, xx + 0.5, yy + 0.5, cv2.INTER_LINEAR)
    corners = np.array([[50, 45], [110, 45], [50, 75]] * 2, dtype=np.float64)

    def change() -> float:
        a, b = (
            appearance.eye_contrasts(gray, corners)[0],
            appearance.eye_contrasts(shifted, corners - 0.5)[0],
        )
        return abs(a - b) / a

    filtered = change()
    monkeypatch.setattr(appearance, "BLUR", (1, 1))
    monkeypatch.setattr(appearance, "MEDIAN", 1)
    assert filtered < 0.5 * change()


def test_a_catchlight_barely_moves_the_eye_contrast(monkeypatch):
    """The light's reflection in the eye is a bright speck that comes and goes with the gaze
    and the head's turn; the eye's openness must not follow it, and a closing lid must still
    move the contrast further than the speck does."""
    import cv2

    from device.core import appearance

    def eye(catchlight: bool, lid: int = 0) -> np.ndarray:
        gray = np.full((120, 160), 150, np.uint8)
        cv2.ellipse(gray, (80, 60), (26, 11), 0, 0, 360, 215, -1)  # the sclera
        cv2.circle(gray, (80, 60), 11, 60, -1)  # the iris
        if catchlight:
            cv2.circle(gray, (84, 56), 1, 255, -1)  # 3 pixels: under 2 samples
        gray[45 : 45 + lid] = 150  # the upper lid's skin closing over the eye
        return gray

    corners = np.array([[50, 45], [110, 45], [50, 75]] * 2, dtype=np.float64)

    def contrast(gray: np.ndarray) -> float:
        return float(appearance.eye_contrasts(gray, corners)[0])

    def speck_against_blink() -> float:
        speck = abs(contrast(eye(True)) - contrast(eye(False)))
        return speck / (contrast(eye(False)) - contrast(eye(False, lid=14)))

    assert speck_against_blink() < 0.02
    monkeypatch.setattr(appearance, "MEDIAN", 1)  # no median: the speck counts
    assert speck_against_blink() > 0.06


def test_calibration_extents_reach_briefly_held_shapes_but_skip_a_stray_frame():
    """29 shapes pulled in turn each fill ~3 % of a take: the extent must still be the
    shape's full pull, not half of it, while one stray frame does not set it."""
    from device.core.calibration import CalibrationTake
    from device.core.default_profile import DefaultProfile
    from device.core.expressions import FEATURES, default_extents

    profile = DefaultProfile()
    n = len(FEATURES)
    pull = 0.8 * np.maximum(*default_extents())  # each feature's, towards its + side
    take = CalibrationTake(800)
    ramp = np.sin(np.linspace(0, np.pi / 2, 7)[1:]) ** 2
    bump = np.concatenate([ramp, np.ones(4), ramp[::-1], np.zeros(9)])  # a pull, held
    for k in range(32 * 25):
        f = np.zeros(n)
        if k >= 25:
            i = (k // 25) % n
            f[i] = pull[i] * bump[k % 25]
        if k == 400:
            f[0] = 1.0  # a stray frame
        take.add(f, np.zeros(3))
    cal = profile.calibrate(take, "test")
    extents = np.array([cal.hi[f.name] - cal.neutral[f.name] for f in FEATURES])
    assert np.all(np.abs(extents / pull - 1) < 0.06), extents / pull


def test_a_side_the_take_only_nudged_keeps_its_default_extent():
    """A seven-shape take moves other features a little (a smile nudges the jaw sideways):
    that must not become their extent, or those shapes fire at every smile."""
    from device.core.calibration import CalibrationTake
    from device.core.default_profile import DefaultProfile
    from device.core.expressions import FEATURE_NAMES, default_extents

    neg, pos = default_extents()
    jaw, smile = FEATURE_NAMES.index("jaw_side"), FEATURE_NAMES.index("corner_lift_right")
    take = CalibrationTake(200)
    for k in range(200):
        f = np.zeros(len(FEATURE_NAMES))
        if k >= 20 and k % 40 < 20:  # smiles, each nudging the jaw by a fifth of a jawLeft
            f[smile], f[jaw] = pos[smile], 0.2 * pos[jaw]
        take.add(f, np.zeros(3))
    cal = DefaultProfile().calibrate(take, "test")
    assert cal.hi["corner_lift_right"] == pytest.approx(pos[smile])  # pulled: learned
    assert cal.hi["jaw_side"] == pytest.approx(pos[jaw])  # nudged: the default


def test_uncalibrated_weights_follow_the_expressions_and_name_what_fires(calib_test_video):
    """Out of the box (no take), the seed's shapes follow the face with little cross-talk; the
    report also names the shapes the video never drives that fire anyway."""
    result = measure(config.load(None, DLIB), calib_test_video, calibrate=False)
    assert result["calibrated"] is False
    for s in result["shapes"]:
        assert s["spearman_driven"] >= 0.9 and s["crosstalk"] <= 0.1, s
    undriven = result["undriven_p95"]
    assert len(undriven) == 29 - len(SEED_EXPRESSIONS)
    assert list(undriven.values()) == sorted(undriven.values(), reverse=True)


def test_accuracy_refuses_an_uncalibrated_seed_profile():
    import subprocess
    import sys

    r = subprocess.run(
        [sys.executable, "-m", "device", "accuracy", "--uncalibrated", "--profile", "seed"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2
    assert "--uncalibrated" in r.stderr and "seed profile has no weights" in r.stderr
