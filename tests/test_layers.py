"""Import rules between the code's parts: the product's run path does not depend on the
simulator (hw_sim ships for the simulation commands and the tests only)."""

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# the commands that simulate: they generate synthetic videos or measure on them
SIMULATION_MODULES = {"cmd_demo", "cmd_synth", "cmd_accuracy", "cmd_cache", "bench_landmarks",
                      "bench_track", "bench_web"}  # fmt: skip


def imported_modules(path: Path) -> set[str]:
    """Every module `path` imports, at its top or inside a function."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


def test_only_the_simulation_commands_import_the_simulator():
    offenders = [
        str(path.relative_to(ROOT))
        for path in sorted((ROOT / "device").rglob("*.py"))
        if path.stem not in SIMULATION_MODULES
        and any(name == "hw_sim" or name.startswith("hw_sim.") for name in imported_modules(path))
    ]
    assert offenders == []


def test_the_service_and_its_parts_load_without_the_simulator():
    """What `facear run` runs (the service, the pipeline, the outputs, the web console and a
    video played as a camera), imported in a fresh interpreter, brings in no hw_sim module."""
    parts = ["device.service", "device.cmd_run", "device.factory", "device.pipeline",
             "device.video_camera", "device.outputs.serial_out", "device.outputs.osc_out",
             "device.outputs.sinks", "device.http_server", "device.web.console",
             "device.v4l2.camera", "device.triggers.evdev"]  # fmt: skip
    code = (
        "import importlib, sys\n"
        f"for name in {parts!r}: importlib.import_module(name)\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'hw_sim'))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
