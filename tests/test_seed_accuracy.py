"""The seed profile on the synthetic calibration-then-test video: the baseline figures.

Thresholds are the core issue's (what the seed can meet); `facear accuracy --profile seed`
prints the same figures as a table."""

import math

import pytest

from device.cli.cmd_accuracy import measure
from device.service import config
from hw_sim.synth import SEED_EXPRESSIONS


@pytest.fixture(scope="module")
def seed_result(calib_test_video):
    cfg = config.load(None, {"tracking.profile": "seed"})
    return measure(cfg, calib_test_video)


def test_every_frame_has_a_face_and_landmarks_are_close(seed_result):
    le = seed_result["landmark_error"]
    assert le["face_share"] == 1.0
    assert le["mean_pct_iod"] < 3.0  # dlib on the warped photo: about 1 %


def test_weights_follow_the_true_amounts(seed_result):
    by_shape = {s["shape"]: s for s in seed_result["shapes"]}
    assert set(by_shape) == set(SEED_EXPRESSIONS)
    assert by_shape["jawOpen"]["spearman_driven"] >= 0.85
    for shape, s in by_shape.items():
        assert s["spearman_driven"] >= 0.5, shape
        assert s["driven_frames"] > 20
        assert not math.isnan(s["pearson_all"]) and not math.isnan(s["crosstalk"])


def test_seed_delay_is_the_moving_average_half_window(seed_result):
    assert seed_result["lag_frames"] == 2  # SMA-5 lags by (5 - 1) / 2 frames


def test_seed_cross_talks_where_the_paper_predicts(seed_result):
    """Opening the jaw moves point 8, which both smile pairs read: the smiles light up when
    only the jaw moves, so their Pearson over all frames is poor."""
    by_shape = {s["shape"]: s for s in seed_result["shapes"]}
    assert by_shape["mouthSmileLeft"]["pearson_all"] < by_shape["jawOpen"]["pearson_all"]
