#!/usr/bin/env python3
"""Mutation check of the test suite (`make mutate`): each mutation below is a bug a change
could plausibly bring in; it is applied, one at a time, to a copy of the tree in a temporary
folder (the real files are never touched), the test files that cover it run there, and the
report says which tests failed. A mutation no test catches is a hole in the suite: the
script then exits 1.

The copy's code is what runs, in the tests and in the programs they start: pytest runs with
the copy as its working directory and PYTHONPATH (which come before the editable install's
finder), the copy's .venv is a link to this tree's, and a check before the first mutation
asserts that device, headless_render and hw_sim import from the copy.

    python scripts/mutate.py              # the table: mutation -> failing tests
    python scripts/mutate.py --json       # the same as JSON
    python scripts/mutate.py --only crc   # the mutations whose name contains "crc"
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
IGNORE = shutil.ignore_patterns(
    ".git",
    ".venv",
    "build",
    "__pycache__",
    ".pytest_cache",
    ".ruff_cache",
    ".mypy_cache",
    "*.egg-info",
)


@dataclass(frozen=True)
class Mutation:
    name: str
    file: str
    old: str  # must occur exactly once in the file
    new: str
    tests: tuple[str, ...]  # the test files that cover it


MUTATIONS = (
    Mutation(
        "seed pairs swapped (the two brows)",
        "device/core/seed.py",
        "(33, 19), (33, 24), (66, 62)",
        "(33, 24), (33, 19), (66, 62)",
        ("tests/test_seed_formulas.py",),
    ),
    Mutation(
        "CRC polynomial 0x1021 -> 0x8005",
        "device/outputs/wire.py",
        "((crc << 1) ^ 0x1021)",
        "((crc << 1) ^ 0x8005)",
        ("tests/test_serial_wire.py", "tests/test_serial_firmware.py"),
    ),
    Mutation(
        "left/right flipped in the seed -> ARKit name map",
        "device/core/arkit.py",
        """    "left_brow_raise": "browOuterUpRight",
    "right_brow_raise": "browOuterUpLeft",
    "jaw_open": "jawOpen",
    "left_smile": "mouthSmileRight",
    "right_smile": "mouthSmileLeft",
    "left_eye_closed": "eyeBlinkRight",
    "right_eye_closed": "eyeBlinkLeft",""",
        """    "left_brow_raise": "browOuterUpLeft",
    "right_brow_raise": "browOuterUpRight",
    "jaw_open": "jawOpen",
    "left_smile": "mouthSmileLeft",
    "right_smile": "mouthSmileRight",
    "left_eye_closed": "eyeBlinkLeft",
    "right_eye_closed": "eyeBlinkRight",""",
        ("tests/test_filters_calibration.py", "tests/test_render_rigs.py"),
    ),
    Mutation(
        "Maestro Set Target byte 0x84 -> 0x85",
        "device/outputs/wire.py",
        "MAESTRO_SET_TARGET = 0x84",
        "MAESTRO_SET_TARGET = 0x85",
        ("tests/test_serial_wire.py", "tests/test_serial_output.py"),
    ),
    Mutation(
        "renderer drops the last active blendshape",
        "headless_render/renderer.py",
        "for (int i = 0; i < n_active; ++i) {",
        "for (int i = 0; i < n_active - 1; ++i) {",
        ("tests/test_render_gpu.py",),
    ),
    Mutation(  # the numpy reference shares weight_vector: the golden images must see it
        "rig weights drop eyeBlinkLeft",
        "headless_render/rig.py",
        "            if i is not None:\n                w[i] = value",
        '            if i is not None and name != "eyeBlinkLeft":\n                w[i] = value',
        ("tests/test_render_gpu.py",),
    ),
    Mutation(
        "yaw sign flipped",
        "device/core/seed.py",
        "float(d[1] * YAW_DEG_PER_UNIT)",
        "float(-d[1] * YAW_DEG_PER_UNIT)",
        ("tests/test_seed_formulas.py",),
    ),
)


def make_copy(dest: Path) -> Path:
    """The tree (without .git and build outputs) under dest, its .venv a link to ours."""
    tree = dest / ROOT.name
    shutil.copytree(ROOT, tree, ignore=IGNORE, symlinks=True)
    if (ROOT / ".venv").exists():
        (tree / ".venv").symlink_to(ROOT / ".venv")
    return tree


def test_env(tree: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("FACEAR_")}  # no golden rewrite
    env["PYTHONPATH"] = os.pathsep.join([str(tree), *filter(None, [env.get("PYTHONPATH")])])
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def check_imports_from(tree: Path) -> None:
    """The packages import from the copy (as in the tests and in the `python -m device`
    and .venv/bin/facear processes they start: the same environment and sys.path)."""
    packages = ("device", "headless_render", "hw_sim")
    code = "import importlib; " + "; ".join(
        f"print(importlib.import_module({p!r}).__file__)" for p in packages
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tree,
        env=test_env(tree),
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    stray = [f for f in out if not Path(f).resolve().is_relative_to(tree.resolve())]
    if stray:
        raise SystemExit(f"mutate: the copy's code is not what imports: {stray}")


def run_tests(tree: Path, files: tuple[str, ...]) -> tuple[list[str], int, float]:
    """(the failing test ids, the number of tests run, seconds)."""
    report = tree / "mutate-junit.xml"
    t0 = time.monotonic()
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            f"--junitxml={report}",
            *files,
        ],
        cwd=tree,
        env=test_env(tree),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    seconds = time.monotonic() - t0
    if not report.exists():
        return ["(pytest did not run)"], 0, seconds
    failed, total = [], 0
    for case in ET.parse(report).getroot().iter("testcase"):
        total += 1
        if case.find("failure") is not None or case.find("error") is not None:
            path = case.get("classname", "").replace(".", "/")
            failed.append(f"{path}.py::{case.get('name')}")
    report.unlink()
    return failed, total, seconds


def apply(tree: Path, m: Mutation) -> str:
    """Mutate the copy's file; the original text, to put back."""
    path = tree / m.file
    text = path.read_text()
    if text.count(m.old) != 1:
        raise SystemExit(
            f"mutate: {m.file}: {m.old!r} occurs {text.count(m.old)} times, "
            "expected once (update scripts/mutate.py)"
        )
    path.write_text(text.replace(m.old, m.new))
    return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    ap.add_argument("--only", metavar="TEXT", help="only the mutations whose name has TEXT")
    ap.add_argument(
        "--no-baseline",
        action="store_true",
        help="skip the unmutated run (the test files pass as they are)",
    )
    args = ap.parse_args(argv)
    chosen = [m for m in MUTATIONS if not args.only or args.only.lower() in m.name.lower()]
    if not chosen:
        ap.error(
            f"--only {args.only!r}: no mutation matches; names: "
            + "; ".join(m.name for m in MUTATIONS)
        )
    results = []
    with tempfile.TemporaryDirectory(prefix="facear-mutate-") as tmp:
        tree = make_copy(Path(tmp))
        check_imports_from(tree)
        if not args.no_baseline:
            files = tuple(dict.fromkeys(f for m in chosen for f in m.tests))
            failed, total, secs = run_tests(tree, files)
            if failed or not total:
                print(f"mutate: the unmutated tests fail already: {failed}", file=sys.stderr)
                return 2
            if not args.json:
                print(f"baseline: {total} tests in {len(files)} files pass ({secs:.0f} s)")
        for m in chosen:
            original = apply(tree, m)
            try:
                failed, total, secs = run_tests(tree, m.tests)
            finally:
                (tree / m.file).write_text(original)
            results.append(
                {
                    "mutation": m.name,
                    "file": m.file,
                    "tests_run": total,
                    "caught": bool(failed),
                    "failed": failed,
                    "seconds": round(secs, 1),
                }
            )
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        print_table(results)
    return 0 if all(r["caught"] for r in results) else 1


def print_table(results: list[dict]) -> None:
    width = max(len(r["mutation"]) for r in results)
    print(f"{'mutation':<{width}}  caught  failing tests (of those run)")
    for r in results:
        mark = "yes" if r["caught"] else "NO"
        first, *rest = r["failed"] or ["(none)"]
        print(
            f"{r['mutation']:<{width}}  {mark:<6}  {first}   [{len(r['failed'])}/{r['tests_run']}]"
        )
        for t in rest:
            print(f"{'':<{width}}          {t}")
    survivors = [r["mutation"] for r in results if not r["caught"]]
    print(
        f"\n{len(results) - len(survivors)} of {len(results)} mutations caught"
        + (f"; NOT caught: {', '.join(survivors)}" if survivors else "")
    )


if __name__ == "__main__":
    sys.exit(main())
