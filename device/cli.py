"""The `facear` command. Each subcommand lives in its own module with a `register` function."""

import argparse
import importlib
import logging
import sys

from . import __version__
from .errors import FaceARError

# Subcommand modules, in the order `facear --help` lists them.
COMMANDS = (
    "device.cmd_run",
    "device.cmd_calibrate",
    "device.cmd_web_token",
    "device.cmd_track",
    "device.cmd_demo",
    "device.cmd_synth",
    "device.cmd_cache",
    "device.cmd_accuracy",
    "device.cmd_cameras",
    "device.cmd_render",
    "device.cmd_check",
    "device.cmd_bench",
    "device.cmd_config",
    "device.cmd_install_service",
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
    except FaceARError as e:
        print(f"facear {args.command}: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
