"""The qemu VM harness: boot the Debian kernel once with the host root over 9p, run the
registered guest checks in that boot, return their results (docs/vm-harness.md).

    from hw_sim.vm import discover, run_checks
    run = run_checks(list(discover().values()), Path("/tmp/results"))
    run.result("v4l2_formats").value
"""

from .boot import CheckResult, VMFailed, VMRun, VMUnavailable, run_checks, unavailable_reason
from .registry import CHECKS, KERNEL_MODULES, GuestCheck, discover, guest_check

__all__ = [
    "CHECKS",
    "KERNEL_MODULES",
    "CheckResult",
    "GuestCheck",
    "VMFailed",
    "VMRun",
    "VMUnavailable",
    "discover",
    "guest_check",
    "run_checks",
    "unavailable_reason",
]
