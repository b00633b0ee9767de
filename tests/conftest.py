"""Shared fixtures. The synthetic face videos are generated once per test session."""

from pathlib import Path

import pytest

from hw_sim import synth


@pytest.fixture(scope="session")
def synth_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("synth")


@pytest.fixture(scope="session")
def calib_test_video(synth_dir: Path) -> Path:
    """The calibration-then-test synthetic video (seed 0); its truth is beside it."""
    return synth.cached_video("calib-test", seed=0, folder=synth_dir)


@pytest.fixture(scope="session")
def calib_test_truth(calib_test_video: Path) -> dict:
    return synth.load_truth(synth.truth_path(calib_test_video))
