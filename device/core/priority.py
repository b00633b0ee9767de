"""Thread priorities: the tracking loop comes first on a small board."""

import logging
import os
import threading

log = logging.getLogger("device.priority")  # the name its log lines have always had


def lower_this_thread(niceness: int) -> None:
    """Add `niceness` to the calling thread's nice value (Linux schedules threads one by
    one); threads it starts afterwards, native ones included (Mesa's llvmpipe workers, the
    HTTP server's request threads), inherit it. Raising it needs no privilege."""
    if niceness <= 0:
        return
    tid = threading.get_native_id()
    try:
        os.setpriority(
            os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + niceness)
        )
    except (OSError, AttributeError) as e:  # not Linux, or a sandbox that forbids it
        log.debug("thread priority unchanged: %s", e)
