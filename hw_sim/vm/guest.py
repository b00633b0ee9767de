"""Guest side of the VM harness: run the plan's checks, one process each.

    python -m hw_sim.vm.guest PLAN.json              # all checks (guest_init.sh runs this)
    python -m hw_sim.vm.guest --one NAME PLAN.json   # one check, in this process

Each check's output goes to RESULTS/NAME.log and its result to RESULTS/NAME.json:
{"name", "ok", "value" (the dict it returned), "error" (traceback), "seconds"}.
Standard library only (and device.core.atomicio, which is): this is imported before any
check's own imports.
"""

import importlib
import json
import subprocess
import sys
import time
import traceback
from pathlib import Path

from device.core.atomicio import write_atomic

from . import guestlib


def run_all(plan_path: Path) -> int:
    plan = json.loads(plan_path.read_text())
    results = Path(plan["results"])
    failed = 0
    for check in plan["checks"]:
        name = check["name"]
        started = time.monotonic()
        guestlib.console(f"FACEAR-CHECK {name} started (at most {check['timeout_s']:g} s)")
        try:
            for module in check["modules"]:
                guestlib.load_module(module, plan["modules"].get(module, ""))
        except guestlib.GuestError as e:
            _write(results / f"{name}.json", name, False, {}, f"kernel module: {e}", 0.0)
            guestlib.console(f"FACEAR-CHECK {name} failed: {e}")
            failed += 1
            continue
        with open(results / f"{name}.log", "w") as log:
            try:
                proc = subprocess.run(
                    [sys.executable, "-m", "hw_sim.vm.guest", "--one", name, str(plan_path)],
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    timeout=check["timeout_s"],
                )
                rc = proc.returncode
            except subprocess.TimeoutExpired:
                rc = -1
                _write(
                    results / f"{name}.json",
                    name,
                    False,
                    {},
                    f"timed out after {check['timeout_s']:g} s in the guest",
                    time.monotonic() - started,
                )
        seconds = time.monotonic() - started
        if not (results / f"{name}.json").exists():
            _write(
                results / f"{name}.json",
                name,
                False,
                {},
                f"the check process died (exit status {rc}) before writing a result",
                seconds,
            )
        ok = json.loads((results / f"{name}.json").read_text()).get("ok")
        failed += not ok
        guestlib.console(f"FACEAR-CHECK {name} {'ok' if ok else 'FAILED'} {seconds:.1f}s")
    return 1 if failed else 0


def run_one(name: str, plan_path: Path) -> int:
    plan = json.loads(plan_path.read_text())
    check = next(c for c in plan["checks"] if c["name"] == name)
    results = Path(plan["results"])
    module_name, function = check["target"].split(":")
    ctx = guestlib.Context(name, results, plan)
    started = time.monotonic()
    try:
        fn = getattr(importlib.import_module(module_name), function)
        value = fn(ctx)
        if not isinstance(value, dict):
            raise TypeError(f"a guest check returns a dict, {function} returned {type(value)}")
        json.dumps(value)  # fail here, with a traceback, if it does not serialise
        ok, error = True, None
    except BaseException:  # noqa: BLE001 - everything is reported to the host
        value, ok, error = {}, False, traceback.format_exc()
        print(error, file=sys.stderr)
    _write(results / f"{name}.json", name, ok, value, error, time.monotonic() - started)
    return 0 if ok else 1


def _write(path: Path, name: str, ok: bool, value: dict, error: str | None, seconds: float):
    doc = {"name": name, "ok": ok, "value": value, "error": error, "seconds": round(seconds, 3)}
    write_atomic(path, json.dumps(doc, indent=2).encode())


def main(argv: list[str]) -> int:
    if argv[:1] == ["--one"]:
        return run_one(argv[1], Path(argv[2]))
    return run_all(Path(argv[0]))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
