"""Shared fixtures. The synthetic face videos are generated once per test session."""

import os
from pathlib import Path

import pytest
from helpers import require

from hw_sim import synth

# Fixtures that generate a synthetic face video (seconds to tens of seconds, once a session):
# a test that needs one, directly or through another fixture, is `slow`, as are the ones
# marked so by hand (a browser, a real clip); `make check` runs the rest.
VIDEO_FIXTURES = frozenset({"calib_test_video", "calib_test_video_lossless", "people_clips"})


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if VIDEO_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope="session")
def synth_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("synth")


@pytest.fixture(scope="session")
def calib_test_video(synth_dir: Path) -> Path:
    """The calibration-then-test synthetic video (seed 0); its truth is beside it."""
    return synth.cached_video("calib-test", seed=0, folder=synth_dir)


@pytest.fixture(scope="session")
def calib_test_video_lossless(synth_dir: Path) -> Path:
    """The same, FFV1: for checks of the 68-point profile's appearance heuristics at rest,
    which were tuned on exact pixels (VP8's blocks move its cheek edges by a pixel)."""
    return synth.cached_video("calib-test", seed=0, folder=synth_dir, lossless=True)


@pytest.fixture(scope="session")
def calib_test_truth(calib_test_video: Path) -> dict:
    return synth.load_truth(synth.truth_path(calib_test_video))


# --- the qemu VM harness (hw_sim/vm, docs/vm-harness.md) ----------------------------------
# One boot per test session runs every registered guest check; tests read `vm.result(name)`.
_vm_runs: list = []


def _vm_progress(config: pytest.Config):
    """The VM's phases as they happen, past pytest's capture: a boot takes minutes."""
    reporter = config.pluginmanager.get_plugin("terminalreporter")
    capture = config.pluginmanager.get_plugin("capturemanager")

    def show(line: str) -> None:
        # a fixture's output is captured (fd 1 itself): the line goes past that capture, and is
        # flushed, as a CI log is a file or a pipe
        with capture.global_and_fixture_disabled():
            reporter.write_line(f"vm: {line}")
            reporter.flush()

    return show


@pytest.fixture(scope="session")
def vm(tmp_path_factory: pytest.TempPathFactory, pytestconfig: pytest.Config):
    """The VM run with every guest check's result (missing, helpers.require, only where qemu
    cannot run: a failure in CI, a skip elsewhere)."""
    from hw_sim import vm as harness

    reason = harness.unavailable_reason()
    require(reason is None, f"VM harness cannot run here: {reason}")
    checks = list(harness.discover().values())
    try:
        run = harness.run_checks(
            checks, tmp_path_factory.mktemp("vm"), progress=_vm_progress(pytestconfig)
        )
    except harness.VMFailed as e:
        pytest.fail(str(e), pytrace=False)
    _vm_runs.append(run)
    return run


@pytest.fixture(scope="session")
def vm_systemd(tmp_path_factory: pytest.TempPathFactory, pytestconfig: pytest.Config):
    """The second boot, with systemd as PID 1 on what `facear install-service --root` made
    (hw_sim/vm/systemd_boot.py): its "systemd" guest checks' results, one boot per session."""
    from hw_sim import vm as harness
    from hw_sim.vm.systemd_boot import run_systemd_checks

    reason = harness.unavailable_reason()
    require(reason is None, f"VM harness cannot run here: {reason}")
    try:
        run = run_systemd_checks(
            tmp_path_factory.mktemp("vm-systemd"), progress=_vm_progress(pytestconfig)
        )
    except harness.VMFailed as e:
        pytest.fail(str(e), pytrace=False)
    _vm_runs.append(run)
    return run


def pytest_terminal_summary(terminalreporter) -> None:
    for run in _vm_runs:
        terminalreporter.section("VM harness")
        terminalreporter.write_line(run.report())


# --- hypothesis: `make test` runs a few hundred examples per fuzz test, `make fuzz` many more
# (HYPOTHESIS_PROFILE=fuzz); each example has 2 s (the budget per input) of CPU time,
# which tests/fuzz_budget.py checks: no wall-clock deadline, which load would decide.
try:
    from hypothesis import HealthCheck, settings
except ImportError:  # hypothesis is a dev extra: the fuzz tests skip without it
    pass
else:
    _slow_ok = [HealthCheck.too_slow, HealthCheck.data_too_large]
    settings.register_profile(
        "default", max_examples=200, deadline=None, suppress_health_check=_slow_ok
    )
    settings.register_profile(
        "fuzz", max_examples=5000, deadline=None, suppress_health_check=_slow_ok
    )
    settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))
