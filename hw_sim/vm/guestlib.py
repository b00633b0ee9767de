"""Helpers for guest checks (they run inside the VM, as root). Standard library only."""

import contextlib
import os
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path


class GuestError(Exception):
    pass


@dataclass
class Context:
    """What a check gets: its name, the results folder (writable, shared with the host) and
    the plan (kernel module parameters among others)."""

    name: str
    results: Path
    plan: dict

    def log(self, message: str) -> None:
        """A line in the check's log (RESULTS/NAME.log) and on the serial console."""
        print(message, flush=True)
        console(f"[{self.name}] {message}")

    def reload_module(self, module: str) -> None:
        reload_module(module, self.plan["modules"].get(module, ""))


def console(message: str) -> None:
    try:
        with open("/dev/console", "w") as c:
            c.write(message + "\n")
    except OSError:
        pass


def _loaded(module: str) -> bool:
    return Path("/sys/module", module.replace("-", "_")).is_dir()


def load_module(module: str, params: str = "") -> None:
    """modprobe MODULE PARAMS unless loaded; waits for udev-less /dev nodes to settle."""
    if _loaded(module):
        return
    proc = subprocess.run(["modprobe", module, *params.split()], capture_output=True, text=True)
    if proc.returncode != 0:
        raise GuestError(f"modprobe {module} {params}: {proc.stderr.strip()}")
    time.sleep(0.2)  # devtmpfs creates the nodes as the driver registers them


def reload_module(module: str, params: str = "") -> None:
    """rmmod + modprobe: a fresh instance (vivid after its disconnect control, say)."""
    if _loaded(module):
        proc = subprocess.run(["rmmod", module], capture_output=True, text=True)
        if proc.returncode != 0:
            raise GuestError(f"rmmod {module}: {proc.stderr.strip()}")
    load_module(module, params)


def wait_for(path: str, timeout_s: float = 60.0) -> None:  # the timeout guards against a hang
    deadline = time.monotonic() + timeout_s
    while not os.path.exists(path):
        if time.monotonic() > deadline:
            raise GuestError(f"{path} did not appear within {timeout_s:g} s")
        time.sleep(0.05)


def open_fds() -> list[str]:
    """What this process's file descriptors point at."""
    out = []
    for fd in os.listdir("/proc/self/fd"):
        with contextlib.suppress(OSError):  # the descriptor listdir itself used
            out.append(os.readlink(f"/proc/self/fd/{fd}"))
    return sorted(out)


def mappings(substring: str) -> list[str]:
    """Lines of /proc/self/maps that mention `substring` (a device path, say)."""
    with open("/proc/self/maps") as f:
        return [line.strip() for line in f if substring in line]
