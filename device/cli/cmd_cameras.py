"""`facear cameras`: the V4L2 devices of this machine, their formats, sizes and rates."""

import argparse
import json
import sys

from device.core.errors import InputError
from device.v4l2.listing import format_device, list_devices

EXIT_CODES = """exit status:
  0   listed (also when there is no V4L2 device: the list is then empty)
  2   a DEVICE named on the command line cannot be queried"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "cameras",
        help="list the V4L2 cameras with their formats, sizes and frame rates",
        description="List the V4L2 device nodes (/dev/video*): what each is, and for each "
        "capture node every pixel format with its frame sizes and rates. Formats FaceAR can "
        "read are marked with '*'.",
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("devices", nargs="*", metavar="DEVICE", help="nodes to list (default: all)")
    p.add_argument("--controls", action="store_true", help="also list each node's controls")
    p.add_argument("--json", action="store_true", help="one JSON document instead of text")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    infos = list_devices(args.devices or None, with_controls=args.controls)
    if args.json:
        json.dump([i.to_json() for i in infos], sys.stdout, indent=2)
        print()
    else:
        if not infos:
            print("no V4L2 devices (no /dev/video* node)")
        for info in infos:
            if not (info.error and args.devices):  # a named node's error goes to stderr
                print(format_device(info, args.controls))
    failed = [i for i in infos if i.error and args.devices]
    if failed:
        raise InputError("; ".join(f"{i.path}: {i.error}" for i in failed))
    return 0
