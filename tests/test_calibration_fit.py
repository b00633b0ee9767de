"""A calibration file is checked against the profile that will use it, at load time: one made
with the other profile, with a shape or the neutral missing, or with a landmark backend of
other scales is the documented error (exit 4 in `facear track`), never a KeyError on the first
frame. The service reports it once, moves the file aside and runs on the defaults, at start
and on a SIGHUP that changes the profile."""

import dataclasses
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import wait_until
from test_service_faults import Running, make_service

from device.core.arkit import SEED_SHAPES
from device.core.calibration import Calibration, load_calibration
from device.core.errors import CalibrationFileError
from device.core.expressions import FEATURE_NAMES
from device.core.profiles import requirements
from device.service import config
from device.service.control import request
from device.service.status import status_line
from device.service.store import CalibrationStore
from device.tracking.video_camera import VideoCamera

ROOT = Path(__file__).resolve().parent.parent


def seed_calibration() -> Calibration:
    return Calibration(
        profile="seed",
        landmarks="dlib",
        lo=dict.fromkeys(SEED_SHAPES, 0.1),
        hi=dict.fromkeys(SEED_SHAPES, 0.4),
        rotation_reference={"pitch": 0.1, "yaw": 0.5, "roll": -90.0},
        samples=56,
    )


def default_calibration(**changes) -> Calibration:
    cal = Calibration(
        profile="default",
        landmarks="dlib",
        lo=dict.fromkeys(FEATURE_NAMES, -1.0),
        hi=dict.fromkeys(FEATURE_NAMES, 1.0),
        neutral=dict.fromkeys(FEATURE_NAMES, 0.0),
        rotation_reference={"pitch": 0.0, "yaw": 0.0, "roll": 0.0},
        samples=200,
    )
    return dataclasses.replace(cal, **changes)


def without(d: dict, key: str) -> dict:
    return {k: v for k, v in d.items() if k != key}


@pytest.mark.parametrize(
    "cal, why",
    [
        (seed_calibration(), 'made with profile "seed", tracking uses profile "default"'),
        (
            default_calibration(
                lo=without(dict.fromkeys(FEATURE_NAMES, -1.0), "jaw_drop"),
                hi=without(dict.fromkeys(FEATURE_NAMES, 1.0), "jaw_drop"),
            ),
            "shapes missing for profile default: jaw_drop",
        ),
        (default_calibration(neutral={}), 'no "neutral" for shapes'),
        (
            default_calibration(rotation_reference={"pitch": 0.0}),
            '"rotation_reference" needs pitch, yaw, roll; missing yaw, roll',
        ),
        (
            default_calibration(neutral=dict.fromkeys(FEATURE_NAMES, 5.0)),
            "needs min <= neutral <= max",
        ),
        (default_calibration(landmarks="mesh"), "made with the mesh landmark backend"),
    ],
)
def test_a_calibration_that_does_not_fit_the_profile_is_refused_naming_why(tmp_path, cal, why):
    path = tmp_path / "cal.json"
    cal.save(path)
    with pytest.raises(CalibrationFileError, match="cal.json: ") as e:
        load_calibration(path, requirements("default", "dlib"))
    assert why in str(e.value)
    assert e.value.exit_code == 4


def test_same_profile_and_a_landmark_backend_of_the_same_family_fits(tmp_path, caplog):
    path = tmp_path / "cal.json"
    default_calibration().save(path)
    assert load_calibration(path, requirements("default", "dlib")).samples == 200
    assert "landmarks" not in caplog.text
    assert load_calibration(path, requirements("default", "lbf")).samples == 200
    assert "made with the dlib landmarks, tracking with lbf" in caplog.text  # a warning
    seed_calibration().save(path)
    assert load_calibration(path, requirements("seed", "dlib")).profile == "seed"
    with pytest.raises(CalibrationFileError, match="mesh"):
        seed_calibration().check(requirements("seed", "mesh"))


def test_track_with_a_mismatched_calibration_exits_4_without_traceback(calib_test_video, tmp_path):
    cal = tmp_path / "seed.json"
    seed_calibration().save(cal)
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "device",
            "track",
            str(calib_test_video),
            "--calibration",
            str(cal),
            "--max-frames",
            "3",
            "--out",
            os.devnull,
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert r.returncode == 4, r.stderr
    assert "Traceback" not in r.stderr
    assert f'{cal}: made with profile "seed", tracking uses profile "default"' in r.stderr


def test_the_store_sets_a_misfit_aside_once_and_keeps_it(tmp_path, caplog):
    path = tmp_path / "calibration.json"
    seed_calibration().save(path)
    text = path.read_text()
    store = CalibrationStore(tmp_path)
    assert store.load(requirements("default", "dlib")) is None  # never an exception
    assert not path.exists()
    (aside,) = tmp_path.glob("calibration.json.rejected-*")
    assert aside.read_text() == text  # moved, not deleted or changed
    assert store.rejected == aside and 'made with profile "seed"' in store.error
    assert caplog.text.count("ignoring the saved calibration") == 1
    assert f"moved to {aside}" in caplog.text
    # the next start does not meet it again; a second misfit is kept beside the first
    assert store.load(requirements("default", "dlib")) is None
    assert caplog.text.count("ignoring the saved calibration") == 1
    seed_calibration().save(path)
    store.load(requirements("default", "dlib"))
    assert len(list(tmp_path.glob("calibration.json.rejected-*"))) == 2


def test_run_with_another_profiles_calibration_at_boot_keeps_running(calib_test_video, tmp_path):
    """The issue's reproduction: a seed calibration in the state folder of a default-profile
    `facear run` (it used to exit 1 on the first frame, a crash loop under systemd)."""
    state = tmp_path / "state"
    state.mkdir()
    seed_calibration().save(state / "calibration.json")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "device",
            "run",
            "--camera",
            str(calib_test_video),
            "--state-dir",
            str(state),
            "--duration",
            "4",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr and "KeyError" not in r.stderr
    assert r.stderr.count("ignoring the saved calibration") == 1
    assert list(state.glob("calibration.json.rejected-*"))
    assert " 0 with a face" not in r.stdout  # it tracked the face, on the defaults


def test_sighup_to_another_profile_sets_the_calibration_aside(calib_test_video, tmp_path):
    state = tmp_path / "state"
    state.mkdir()
    default_calibration().save(state / "calibration.json")
    conf = tmp_path / "c.toml"
    # the 68-point default profile, whose calibration default_calibration() is
    base = f'[service]\nstate_dir = "{state}"\ncalibrate_at_start = "never"\n[tracking]\n'
    conf.write_text(base + 'landmarks = "dlib"\n')
    service = make_service(
        conf.read_text(),
        lambda: VideoCamera(calib_test_video, loop=True),
        load_config=lambda: config.load(conf),
    )
    run = Running(service)
    try:
        run.ready()
        assert service.snapshot().calibration.state == "calibrated"
        conf.write_text(base + 'profile = "seed"\n')
        assert service.reload()  # accepted: the calibration goes, the config stays
        assert wait_until(lambda: service.loop.pipeline.profile.name == "seed")
        done = service.loop.stats.processed
        assert wait_until(lambda: service.loop.stats.processed > done + 10)
        assert service.loop.error is None and service.state == "running"
        snap = service.snapshot()
    finally:
        run.stop()
    assert not (state / "calibration.json").exists()
    assert list(state.glob("calibration.json.rejected-*"))
    cal = snap.to_json()["calibration"]
    assert cal["state"] == "uncalibrated" and cal["rejected"] and cal["source"] is None
    assert 'made with profile "default", tracking uses profile "seed"' in cal["error"]
    assert "bad saved file set aside" in status_line(snap)


def test_sighup_in_a_real_process_with_a_misfit_keeps_it_running(calib_test_video, tmp_path):
    """The same through a real `facear run` and a real SIGHUP: it goes on tracking (its
    control socket's status counts the frames) and stops cleanly."""
    state = tmp_path / "state"
    state.mkdir()
    default_calibration().save(state / "calibration.json")
    conf, log, sock = tmp_path / "c.toml", tmp_path / "run.log", tmp_path / "control.sock"
    conf.write_text('[service]\ncalibrate_at_start = "never"\n[tracking]\nlandmarks = "dlib"\n')
    with open(log, "w") as err:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "device",
                "run",
                "--camera",
                str(calib_test_video),
                "--loop",
                "--state-dir",
                str(state),
                "--config",
                str(conf),
                "--control-socket",
                str(sock),
            ],
            stdout=subprocess.DEVNULL,
            stderr=err,
            cwd=ROOT,
        )

    def status() -> dict:
        return request(sock, {"cmd": "status"})["status"]

    try:
        assert wait_until(lambda: "ready in" in log.read_text()), log.read_text()
        assert status()["calibration"]["state"] == "calibrated"
        conf.write_text('[service]\ncalibrate_at_start = "never"\n[tracking]\nprofile = "seed"\n')
        proc.send_signal(signal.SIGHUP)
        assert wait_until(lambda: "config reloaded" in log.read_text())
        done = status()["run"]["processed"]
        assert wait_until(lambda: status()["run"]["processed"] > done + 10)
        assert proc.poll() is None and status()["calibration"]["state"] == "uncalibrated"
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
    text = log.read_text()
    assert proc.returncode == 0, text
    assert "Traceback" not in text and text.count("ignoring the saved calibration") == 1
    assert list(state.glob("calibration.json.rejected-*"))
