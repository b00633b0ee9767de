"""`facear cache`: the synthetic videos cached in $XDG_CACHE_HOME/facear (made by `facear
demo`, `facear accuracy` and `facear bench track`); `--clean` empties it."""

import argparse
import json
import sys

from hw_sim import synth


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "cache",
        help="show or empty the cache of synthetic videos (~/.cache/facear)",
        description="Lists the synthetic videos that `facear demo`, `facear accuracy` and "
        "`facear bench track` generate once and keep in $XDG_CACHE_HOME/facear (default "
        f"~/.cache/facear), with their sizes. The cache stays under "
        f"{synth.CACHE_LIMIT_BYTES // 1_000_000} MB (the least recently used videos go "
        "first); --clean removes everything in it.",
    )
    p.add_argument("--clean", action="store_true", help="remove the cached files")
    p.add_argument("--json", action="store_true", help="print {folder, files, bytes} as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    folder = synth.cache_dir()
    files = sorted(p for p in folder.glob("*") if p.is_file()) if folder.is_dir() else []
    size = sum(p.stat().st_size for p in files)
    if args.clean:
        for p in files:
            p.unlink(missing_ok=True)
    if args.json:
        doc = {
            "folder": str(folder),
            "files": [p.name for p in files],
            "bytes": size,
            "removed": bool(args.clean),
        }
        json.dump(doc, sys.stdout)
        print()
        return 0
    verb = "removed" if args.clean else "holds"
    print(f"{folder}: {verb} {len(files)} files, {size / 1e6:.1f} MB")
    if not args.clean:
        for p in files:
            print(f"  {p.name}  {p.stat().st_size / 1e6:.1f} MB")
    return 0
