"""The code's layout at a glance: each package ("room") with its modules and lines, the import
circles (counting imports inside functions), the biggest room and the biggest modules.
The import graph is tests/test_layers.py's, the one the import rules are checked on.

    .venv/bin/python scripts/layout_report.py [--json]
"""

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from test_layers import MODULES, graph, strongly_connected  # noqa: E402


def room_of(name: str) -> str:
    return name if MODULES[name].name == "__init__.py" else name.rpartition(".")[0]


def report() -> dict:
    rooms: dict[str, list[str]] = defaultdict(list)
    for name in MODULES:
        rooms[room_of(name)].append(name)
    lines = {name: len(path.read_text().splitlines()) for name, path in MODULES.items()}
    circles = strongly_connected(graph())
    biggest = max(rooms, key=lambda r: len(rooms[r]))
    return {
        "rooms": {
            r: {"modules": len(ms), "lines": sum(lines[m] for m in ms)}
            for r, ms in sorted(rooms.items())
        },
        "circles": circles,
        "biggest_room": {"room": biggest, "modules": len(rooms[biggest])},
        "biggest_modules": sorted(lines.items(), key=lambda kv: -kv[1])[:8],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print JSON instead of tables")
    figures = report()
    if ap.parse_args().json:
        print(json.dumps(figures, indent=2))
        return
    print(f"{'room':28s} {'modules':>7s} {'lines':>7s}")
    for room, r in figures["rooms"].items():
        print(f"{room:28s} {r['modules']:7d} {r['lines']:7d}")
    b = figures["biggest_room"]
    print(f"\nbiggest room: {b['room']} ({b['modules']} modules)")
    print(f"import circles: {len(figures['circles'])}")
    for circle in figures["circles"]:
        print(f"  {len(circle)} modules: {' '.join(circle)}")
    print("biggest modules: " + ", ".join(f"{m} {n}" for m, n in figures["biggest_modules"]))


if __name__ == "__main__":
    main()
