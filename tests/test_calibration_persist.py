"""Calibration persistence in the state folder: atomic saves that survive `kill -9` at any
moment (a real process, killed in a loop while it saves), and files that are corrupt,
truncated or of another version reported and ignored."""

import json
import os
import random
import select
import signal

import pytest

from device.core.calibration import Calibration, Requirements, stale_temp_files
from device.service.store import CalibrationStore

# what the test files fit: the default profile's requirements over their own shape names
FITS = Requirements("default", tuple(f"shape{i}" for i in range(60)), True, "dlib")


def calibration(n: int, shapes: int = 60) -> Calibration:
    names = [f"shape{i}" for i in range(shapes)]
    return Calibration(
        profile="default",
        landmarks="dlib",
        lo={k: -1.0 - n for k in names},
        hi={k: 1.0 + n for k in names},
        neutral={k: 0.5 for k in names},
        rotation_reference={"pitch": 1.0, "yaw": 2.0, "roll": 3.0},
        samples=n,
    )


def _saver(path: str, first: int, ready_w: int) -> None:
    """The child: save versions first, first+1, ... until killed."""
    n = first
    calibration(n).save(path)
    os.write(ready_w, b"x")
    while True:
        n += 1
        calibration(n).save(path)


def test_kill_9_during_saves_leaves_the_old_or_the_new_file(tmp_path):
    path = tmp_path / "calibration.json"
    calibration(0).save(path)
    rng = random.Random(6)
    versions, leftovers, seen = [], 0, set()
    for round_ in range(40):
        ready_r, ready_w = os.pipe()
        first = (round_ + 1) * 100_000
        pid = os.fork()
        if pid == 0:  # the child: a real process that is only ever killed
            try:
                os.close(ready_r)
                _saver(str(path), first, ready_w)
            finally:
                os._exit(1)
        os.close(ready_w)
        select.select([ready_r], [], [], 10)
        os.close(ready_r)
        # somewhere inside a save: temp file written, fsync'ed, renamed, folder fsync'ed
        select.select([], [], [], rng.uniform(0.0, 0.02))
        os.kill(pid, signal.SIGKILL)
        _, status = os.waitpid(pid, 0)
        assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL
        loaded = Calibration.load(path)  # whole and valid, every time
        assert first <= loaded.samples  # the newest complete save of this round (or later)
        assert loaded.lo["shape0"] == -1.0 - loaded.samples  # not a mix of two versions
        versions.append(loaded.samples - first)
        left = set(stale_temp_files(path)) - seen  # this kill interrupted a write
        leftovers += len(left)
        seen |= left
    print(
        f"\nkill -9 x40: saves completed before the kill {min(versions)}..{max(versions)}, "
        f"killed mid-write (temp file left) {leftovers}x"
    )
    assert max(versions) > 0  # it was killed at different points, not always at the start
    # the next start cleans up what killed saves left behind, and loads the file
    store = CalibrationStore(tmp_path)
    assert store.load(FITS).samples == Calibration.load(path).samples
    assert stale_temp_files(path) == []


@pytest.mark.parametrize(
    "content, why",
    [
        ("{not json", "corrupt"),
        (json.dumps(calibration(3).to_json())[:200], "truncated"),
        (json.dumps({**calibration(3).to_json(), "schema": 99}), "schema 99"),
        (json.dumps({"kind": "something else"}), "not a FaceAR calibration"),
        ("", "corrupt"),
    ],
)
def test_a_bad_saved_file_is_reported_and_ignored(tmp_path, caplog, content, why):
    (tmp_path / "calibration.json").write_text(content)
    store = CalibrationStore(tmp_path)
    assert store.load(FITS) is None  # never an exception
    assert why in store.error
    assert "ignoring the saved calibration" in caplog.text
    assert store.rejected is not None and store.rejected.read_text() == content  # kept aside


def test_store_saves_atomically_and_reports_an_unwritable_folder(tmp_path, caplog):
    store = CalibrationStore(tmp_path / "state")
    assert store.load(FITS) is None and store.error is None  # nothing saved yet
    assert store.save(calibration(7))
    assert Calibration.load(tmp_path / "state" / "calibration.json").samples == 7
    assert oct(os.stat(tmp_path / "state" / "calibration.json").st_mode & 0o777) == "0o644"
    blocked = tmp_path / "file"
    blocked.write_text("x")
    bad = CalibrationStore(blocked / "state")  # a folder that cannot be made
    assert bad.save(calibration(1)) is False and "not saved" in caplog.text
    assert CalibrationStore(None).save(calibration(1)) is False  # not persisted, no error
    # another profile's calibration does not fit (tests/test_calibration_fit.py): set aside
    assert store.load(Requirements("seed", FITS.shapes, False, "dlib")) is None
    assert 'made with profile "default", tracking uses profile "seed"' in store.error
