"""Small helpers shared by the tests (imported as `helpers`: pytest puts tests/ on sys.path)."""

import time
from collections.abc import Callable


def wait_until(pred: Callable[[], object], timeout: float = 10.0, step: float = 0.02) -> bool:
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
