"""The `facear` command. Each subcommand lives in its own module with a `register` function."""

import argparse
import contextlib
import importlib
import logging
import multiprocessing
import os
import sys
import threading
import time
from typing import NoReturn

from device import __version__
from device.config import ConfigError
from device.core.errors import FaceARError

# Subcommand modules, in the order `facear --help` lists them.
COMMANDS = (
    "device.cli.cmd_run",
    "device.cli.cmd_calibrate",
    "device.cli.cmd_web_token",
    "device.cli.cmd_track",
    "device.cli.cmd_demo",
    "device.cli.cmd_synth",
    "device.cli.cmd_cache",
    "device.cli.cmd_accuracy",
    "device.cli.cmd_compare",
    "device.cli.cmd_cameras",
    "device.cli.cmd_render",
    "device.cli.cmd_check",
    "device.cli.cmd_bench",
    "device.cli.cmd_config",
    "device.cli.cmd_install_service",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="facear",
        description="FaceAR device: a 2-D camera in, ARKit blendshape weights and head rotation "
        "out to servos, OSC and an offscreen renderer.",
    )
    parser.add_argument("--version", action="version", version=f"facear {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    try:
        return int(args.func(args) or 0)
    except (FaceARError, ConfigError) as e:
        print(f"facear {args.command}: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        return 130


# How long the exit waits for threads that are still running (a frame still in dlib or cv2,
# an output still closing) before it leaves without the interpreter's finalisation.
EXIT_GRACE_S = 5.0


def entry() -> NoReturn:
    """The `facear` program: main(), then an exit that never finalises the interpreter under
    a thread in native code. Python ends such a thread with pthread_exit when it comes back
    for the GIL, and the C++ catch-all of OpenCV's bindings then aborts the process
    ("FATAL: exception not rethrown", exit 134) after a stop that went well."""
    code = main()
    left = settle_threads(EXIT_GRACE_S)
    if not left:
        sys.exit(code)
    logging.getLogger("facear").warning(
        "exiting with threads still running (%s): skipping the interpreter's clean-up",
        ", ".join(left),
    )
    for child in multiprocessing.active_children():  # what that clean-up would have done
        child.terminate()
        child.join(1.0)
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):  # a closed or broken pipe
            stream.flush()
    os._exit(code)


def settle_threads(timeout: float) -> list[str]:
    """Wait up to `timeout` s in all for the other threads to end; the names of those left."""
    deadline = time.monotonic() + timeout
    me = threading.current_thread()
    for t in threading.enumerate():
        if t is not me:
            t.join(max(0.0, deadline - time.monotonic()))
    return [t.name for t in threading.enumerate() if t is not me and t.is_alive()]


if __name__ == "__main__":
    entry()
