"""The harness's own check: what the guest looks like to a check (kernel, mounts, writable
places). Runs first (modules sort by name) and costs no imports beyond the standard library."""

from ..registry import guest_check


@guest_check("harness_basics", timeout_s=60)
def basics(ctx) -> dict:
    """Kernel, uptime, which paths are writable, the results share."""
    import os
    import platform
    import sys
    import tempfile

    def writable(path: str) -> bool:
        try:
            with tempfile.NamedTemporaryFile(dir=path):
                return True
        except OSError:
            return False

    with open("/proc/uptime") as f:
        uptime = float(f.read().split()[0])
    with open("/proc/mounts") as f:
        mounts = [line.split()[:4] for line in f]
    root = next((m for m in mounts if m[1] == "/"), None)
    probe = ctx.results / "written-by-guest.txt"
    probe.write_text("hello from the guest\n")
    ctx.log(f"kernel {platform.release()}, uptime {uptime:.1f} s, root {root}")
    return {
        "kernel": platform.release(),
        "uptime_s": uptime,
        "pid": os.getpid(),
        "python": sys.version.split()[0],
        "root_mount": root,
        "root_writable": writable(ctx.plan["repo"]),
        "run_writable": writable("/run"),
        "tmpdir": tempfile.gettempdir(),
        "results_file": str(probe),
    }
