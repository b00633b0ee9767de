"""The `facear` program never aborts at exit under a thread still in native code: Python
ends such a thread with pthread_exit when it comes back for the GIL during finalisation, and
OpenCV's C++ catch-all then aborts the process (exit 134, "FATAL: exception not rethrown" or
"terminate called without an active exception"), after a stop that went well."""

import subprocess
import sys
import textwrap
from pathlib import Path

from helpers import require

ROOT = Path(__file__).resolve().parent.parent

# a daemon thread in cv2 (GIL released) while the program exits
SCRIPT = """
import threading, time
import cv2, numpy as np
from device.cli import main as cli
img = np.zeros((3000, 3000), np.uint8)
started = threading.Event()
def work():
    while True:
        started.set()
        cv2.GaussianBlur(img, (31, 31), 0)
threading.Thread(target=work, name="busy-cv2", daemon=True).start()
started.wait()
cli.EXIT_GRACE_S = 0.5
cli.main = lambda: 3
{exit}
"""


def run(exit_line: str) -> subprocess.CompletedProcess:
    code = textwrap.dedent(SCRIPT).format(exit=exit_line)
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120
    )


def test_entry_exits_with_mains_status_under_a_thread_in_cv2():
    for _ in range(3):
        r = run("cli.entry()")
        assert r.returncode == 3, r.stderr  # main's status, not 134
        assert "threads still running (busy-cv2)" in r.stderr


def test_a_plain_interpreter_exit_there_aborts():
    """What entry() prevents (the test can fail: this is the abort it guards against)."""
    require(sys.version_info < (3, 14), "Python before 3.14 (3.14 parks such a thread instead)")
    codes = {run("raise SystemExit(cli.main())").returncode for _ in range(3)}
    assert -6 in codes or 134 in codes, codes
