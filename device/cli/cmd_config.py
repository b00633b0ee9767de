"""`facear config`: print the commented default config, or check a config file."""

import argparse

from device.service import config


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("config", help="print the default config or validate a config file")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--print-default", action="store_true", help="print the commented defaults")
    g.add_argument("--check", metavar="FILE", help="validate FILE (exit 78 naming a bad key)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.print_default:
        print(config.default_toml(), end="")
        return 0
    config.load(args.check)
    print(f"{args.check}: OK")
    return 0
