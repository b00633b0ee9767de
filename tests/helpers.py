"""Small helpers shared by the tests (imported as `helpers`: pytest puts tests/ on sys.path)."""

import importlib
import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import NoReturn

import pytest

ROOT = Path(__file__).resolve().parent.parent

# ---- the one rule for "a part is missing" ------------------------------------------------
# A test that needs an installed part (a tool, a package, a device, OpenGL, the shared data)
# asks for it through `require` or the `need_*` helpers below, and nowhere else (the suite's
# own test, tests/test_suite_rules.py, greps for pytest.skip, skipif and importorskip):
# - in CI (CI set, as .ci/run does) a missing part FAILS: the set-up (scripts/setup.sh,
#   scripts/apt-packages.txt, pyproject.toml) installs every part, so a missing one is a
#   broken set-up that a skip would hide;
# - elsewhere (a developer's machine without qemu, say) the test skips;
# both with the same message, which names what to install.
# The shared data (../shared beside the clone: the dev videos and reference texts) follows
# the same rule: CI checks the repository out beside it, so there its absence fails too;
# a user's clone without it skips. `need_shared` finds it.


def in_ci() -> bool:
    """True where the suite runs as CI (.ci/run exports CI=true)."""
    return os.environ.get("CI", "").lower() not in ("", "0", "false", "no")


def missing(message: str) -> NoReturn:
    """A needed part is missing: fail in CI, skip elsewhere, with `message` (what is
    missing and what to install). Call it in a test or fixture, not at import time (a
    failed collection would stop the whole run): a module-wide need is an autouse fixture."""
    if in_ci():
        pytest.fail(f"{message} [CI: a missing part fails instead of skipping]", pytrace=False)
    pytest.skip(message)


def require(condition: object, message: str) -> None:
    """`missing(message)` unless `condition` holds."""
    if not condition:
        missing(message)


def need_tool(name: str, apt: str) -> str:
    """The path of the program `name`; missing (apt-get install `apt`) where it is not."""
    path = shutil.which(name)
    require(path, f"{name} not installed (apt-get install {apt}: scripts/apt-packages.txt)")
    assert path is not None
    return path


def need_file(path: str | Path, apt: str) -> Path:
    """A file a Debian package installs (a header, a data file)."""
    p = Path(path)
    require(p.exists(), f"{p} missing (apt-get install {apt}: scripts/apt-packages.txt)")
    return p


def need_module(name: str, pip: str) -> ModuleType:
    """The imported Python module `name`; missing (pip install `pip`) where it is not."""
    try:
        return importlib.import_module(name)
    except ImportError as e:
        error = str(e)
    missing(f"Python module {name} missing ({error}; pip install {pip}: pyproject.toml)")


def need_shared(*parts: str) -> Path:
    """A path in the shared data beside the clone (../shared/PARTS, or $FACEAR_SHARED/PARTS
    where a developer keeps it elsewhere): CI has it, a user's clone may not."""
    path = Path(os.environ.get("FACEAR_SHARED") or ROOT.parent / "shared").joinpath(*parts)
    require(path.exists(), f"{path} missing: the shared data belongs beside the clone (../shared)")
    return path


# How long a test waits for an event before it calls it a hang: a guard, not a deadline. A
# test waits for what it expects, so on a loaded machine it takes longer, and does not fail.
GUARD_S = 120.0


def wait_until(pred: Callable[[], object], timeout: float = GUARD_S, step: float = 0.02) -> bool:
    """Poll `pred` until it is true or `timeout` seconds pass; its last answer as a bool."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return bool(pred())


# The servo map the end-to-end tests drive: jaw on channel 0 (slew-limited), yaw on 1.
JAW_YAW_CHANNELS = """\
[[serial.channels]]
channel = 0
source = "jawOpen"
min_us = 1000
max_us = 2000
slew_us_per_s = 8000
[[serial.channels]]
channel = 1
source = "yaw"
min_us = 1200
max_us = 1800
"""


class WebService:
    """`facear run --web` as a real process on a video played as a live camera, with its
    web console on a free port; `url(path)`, `token` (None on loopback), `log()`."""

    def __init__(self, folder, video, host: str = "127.0.0.1", config: str = "") -> None:
        import socket
        import subprocess
        import sys

        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = s.getsockname()[1]
        self.folder = Path(folder)
        self.state = self.folder / "state"
        self.config = self.folder / "config.toml"
        self.config.write_text(
            f'[service]\nstate_dir = "{self.state}"\ncalibrate_at_start = "never"\n'
            f'control_socket = "{self.folder / "control.sock"}"\n'
            "[calibration]\nsamples = 60\n"
            f'[http]\nhost = "{host}"\nport = {self.port}\n' + config
        )
        self.log_path = self.folder / "service.log"
        root = ROOT
        cmd = [
            sys.executable,
            "-m",
            "device",
            "run",
            "--config",
            str(self.config),
            "--camera",
            str(video),
            "--loop",
            "--web",
            f"{host}:{self.port}",
        ]
        with open(self.log_path, "w") as out:
            self.proc = subprocess.Popen(cmd, cwd=root, stdout=out, stderr=subprocess.STDOUT)
        self.token: str | None = None
        token_file = self.state / "web-token"
        if host != "127.0.0.1" or "always" in config:
            assert wait_until(token_file.exists), self.log()
            self.token = token_file.read_text().strip()
        assert wait_until(lambda: "web console at" in self.log()), self.log()
        assert wait_until(lambda: "ready in" in self.log()), self.log()

    def url(self, path: str = "/") -> str:
        return f"http://127.0.0.1:{self.port}{path}"

    def log(self) -> str:
        return self.log_path.read_text()

    def stop(self) -> int:
        import signal

        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(GUARD_S)
