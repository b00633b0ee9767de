"""The guest checks: functions that run inside the VM, one process each, in one boot.

A check is a function in a module of hw_sim/vm/checks/, registered with @guest_check. It runs
as root inside the guest (the host's root filesystem, read-only; /run is a tmpfs; the results
folder is the only writable host path) and returns a JSON-serialisable dict, which the host
test reads with `vm.result(name)`. An exception fails the check: the host test sees its
traceback. Keep module-level imports to the standard library: the host imports every check
module to list the checks, and the guest imports only the module of the check it runs.

Kernel modules a check needs are named in `modules=`; the guest loads each (once, with the
parameters in KERNEL_MODULES) before the check starts. A check that leaves a module in a
changed state (vivid after its disconnect control) must restore it (guestlib.reload_module).
"""

import importlib
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass

from . import checks

# Every kernel module a check may ask for, with the parameters all checks share (one boot).
KERNEL_MODULES: dict[str, str] = {
    # one vivid instance: /dev/video0 = capture (bit 0), /dev/video1 = video output (bit 8);
    # input 0 is the webcam-like input; error-injection controls (disconnect) stay enabled
    "vivid": "n_devs=1 node_types=0x101 vid_cap_nr=0 vid_out_nr=1 num_inputs=1 input_types=0",
    # qemu's standard VGA through DRM: /dev/fb0 and /dev/dri/card0
    "bochs": "",
    # /dev/uinput for synthetic input events
    "uinput": "",
    # the event interface: /dev/input/eventN for each input device (udev loads it elsewhere)
    "evdev": "",
}


@dataclass(frozen=True)
class GuestCheck:
    name: str
    module: str  # the Python module that defines it
    function: str
    modules: tuple[str, ...]  # kernel modules to load first
    timeout_s: float  # the guest kills the check after this long
    doc: str
    boot: str = "plain"  # which boot runs it: "plain" (guest_init.sh) or "systemd"

    @property
    def target(self) -> str:
        return f"{self.module}:{self.function}"


CHECKS: dict[str, GuestCheck] = {}


BOOTS = ("plain", "systemd")


def guest_check(
    name: str, *, modules: tuple[str, ...] = (), timeout_s: float = 120.0, boot: str = "plain"
):
    """Register `fn(ctx) -> dict` as the guest check `name` (see the module doc). `boot`:
    "plain" checks share the boot with guest_init.sh as PID 1; "systemd" checks run in the
    second boot, with systemd as PID 1 (hw_sim/vm/systemd_boot.py)."""
    if boot not in BOOTS:
        raise ValueError(f"check {name}: boot {boot!r}; expected one of {', '.join(BOOTS)}")

    def register(fn: Callable) -> Callable:
        unknown = [m for m in modules if m not in KERNEL_MODULES]
        if unknown:
            raise ValueError(
                f"check {name}: unknown kernel modules {unknown}; add them to "
                "hw_sim.vm.registry.KERNEL_MODULES"
            )
        if name in CHECKS and CHECKS[name].target != f"{fn.__module__}:{fn.__name__}":
            raise ValueError(f"guest check {name!r} registered twice")
        CHECKS[name] = GuestCheck(
            name,
            fn.__module__,
            fn.__name__,
            tuple(modules),
            float(timeout_s),
            (fn.__doc__ or "").strip(),
            boot,
        )
        return fn

    return register


def discover(boot: str | None = "plain") -> dict[str, GuestCheck]:
    """Import every module of hw_sim.vm.checks, so that all checks are registered; return
    those of the `boot` ("plain": the shared checks boot, "systemd", None: all)."""
    for info in sorted(pkgutil.iter_modules(checks.__path__), key=lambda m: m.name):
        importlib.import_module(f"{checks.__name__}.{info.name}")
    return {n: c for n, c in CHECKS.items() if boot is None or c.boot == boot}
