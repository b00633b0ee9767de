"""`facear calibrate`: start a calibration take in the running service, over its control
socket (device/control.py); --wait follows it to the end, --status shows the service."""

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from device.cli.args import add_config_arg
from device.config import ConfigError
from device.core.errors import FaceARError
from device.service import config
from device.service.control import request

DEFAULT_SOCKET = Path("/run/facear/control.sock")

EXIT_CODES = """exit status:
  0   the take started (with --wait: completed and saved); --status: the service answered
  1   --wait: the take did not complete (timed out, or ended by a reload)
  2   no service answers on the socket (not running, wrong path, or no permission:
      the socket is 0660 for the service's group, usually `facear`)
  78  bad flag or config value"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate",
        help="start a calibration take in the running service (control socket)",
        description="Ask the running `facear run` service to start a calibration take: the "
        "person looks at the camera and pulls faces until calibration.samples samples are in; "
        "the result is saved in the service's state folder.",
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--socket",
        metavar="PATH",
        help="the service's control socket (default: service.control_socket of --config, "
        f"else $RUNTIME_DIRECTORY/control.sock, else {DEFAULT_SOCKET})",
    )
    add_config_arg(p, "the service's config (for its socket)")
    p.add_argument("--wait", action="store_true", help="follow the take until it completes")
    p.add_argument(
        "--timeout",
        metavar="SECONDS",
        type=float,
        default=300.0,
        help="--wait: give up after this long (default 300)",
    )
    p.add_argument("--status", action="store_true", help="show the service's status instead")
    p.add_argument("--json", action="store_true", help="print the service's replies as JSON")
    p.set_defaults(func=run)


def socket_path(args: argparse.Namespace) -> Path:
    if args.socket:
        return Path(args.socket)
    if args.config:
        configured = config.load(args.config).service.control_socket
        if configured:
            return Path(configured)
    runtime = os.environ.get("RUNTIME_DIRECTORY", "").split(":")[0]
    return Path(runtime) / "control.sock" if runtime else DEFAULT_SOCKET


def run(args: argparse.Namespace) -> int:
    if args.timeout <= 0:
        raise ConfigError("--timeout", args.timeout, "a number of seconds > 0")
    path = socket_path(args)
    if args.status:
        reply = _ask(path, "status")
        print(json.dumps(reply["status"], indent=2) if args.json else _describe(reply["status"]))
        return 0
    before = _ask(path, "status")["status"]["calibration"]
    reply = _ask(path, "calibrate")
    cal = reply["calibration"]
    if args.json:
        print(json.dumps(reply))
    elif reply.get("accepted"):
        print(
            f"calibration take started: {cal['needed']} samples; look at the camera and pull "
            "faces (jaw, smile, brows, blink), then hold still",
            flush=True,
        )
    else:
        print(
            f"a calibration take is already running ({cal['collected']}/{cal['needed']})",
            flush=True,
        )
    if not args.wait:
        return 0
    return _follow(path, before["takes"], args)


def _ask(path: Path, cmd: str) -> dict[str, Any]:
    reply = request(path, {"cmd": cmd})
    if not reply.get("ok"):
        raise FaceARError(f"{path}: the service refused {cmd!r}: {reply.get('error')}")
    return reply


def _follow(path: Path, takes_before: int, args: argparse.Namespace) -> int:
    deadline = time.monotonic() + args.timeout
    last = None
    while time.monotonic() < deadline:
        cal = _ask(path, "status")["status"]["calibration"]
        if cal["takes"] > takes_before:
            saved = f", saved to {cal['file']}" if cal.get("file") and not cal["error"] else ""
            took = f" in {cal['last_take_s']:.1f} s" if cal.get("last_take_s") else ""
            print(f"calibration complete{took}{saved}", flush=True)
            if cal.get("error"):
                print(f"facear calibrate: warning: {cal['error']}", file=sys.stderr)
            return 0
        if cal["state"] != "calibrating":
            print("facear calibrate: the take ended without a result", file=sys.stderr)
            return 1
        progress = (cal["collected"], cal["needed"])
        if progress != last:
            print(f"  {progress[0]}/{progress[1]} samples", flush=True)
            last = progress
        time.sleep(0.5)
    print(f"facear calibrate: not complete after {args.timeout:g} s", file=sys.stderr)
    return 1


def _describe(st: dict[str, Any]) -> str:
    cam, cal = st["camera"], st["calibration"]
    lines = [
        f"state: {st['state']} (pid {st['pid']}, up {st['uptime_s']:.0f} s), health {st['health']}",
        f"tracking: {st['fps']:.1f} fps, face {'yes' if st['face'] else 'no'}",
        f"camera: {cam.get('name')} {cam['state']} (lost {cam.get('lost', 0)}x, "
        f"re-opened {cam.get('reopens', 0)}x)",
        f"calibration: {cal['state']}"
        + (f" {cal['collected']}/{cal['needed']}" if cal["state"] == "calibrating" else "")
        + (f", file {cal['file']}" if cal.get("file") else ", not persisted"),
    ]
    for name, o in st["outputs"].items():
        lines.append(
            f"output {name}: sent {o['sent']}, dropped {o['dropped']}, reconnects {o['reconnects']}"
        )
    for t in st["triggers"]:
        lines.append(f"trigger {t['name']}: {t['state']}, {t['presses']} presses")
    return "\n".join(lines)
