"""Import rules between the code's layers (docs/layout.md):
- device.core imports only core (and numpy, OpenCV, the standard library);
- device.config imports nothing else of device;
- nothing imports device.cli (but the cli itself and `python -m device`);
- the run path (everything in device but the simulation commands) never imports hw_sim,
  which ships for the simulation commands and the tests only;
- no import circles, counting imports inside functions.
"""

import ast
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("device", "hw_sim", "headless_render")
# the commands that simulate: they generate synthetic videos or measure on them
SIMULATION_COMMANDS = {
    "device.cli.cmd_demo",
    "device.cli.cmd_synth",
    "device.cli.cmd_accuracy",
    "device.cli.cmd_cache",
    "device.cli.bench_landmarks",
    "device.cli.bench_stills",
    "device.cli.bench_track",
    "device.cli.bench_web",
    "device.cli.bench_real",
}
OUTSIDE = {"numpy", "cv2"}  # what core may import beside itself and the standard library
STDLIB = sys.stdlib_module_names


def module_files() -> dict[str, Path]:
    """Module name -> file, for every module of the three packages."""
    files = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            files[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return files


MODULES = module_files()


def imports_of(name: str) -> Iterator[str]:
    """The absolute names `name` imports, at its top or inside a function; a "from X import
    y" counts as X.y when that is a module."""
    path = MODULES[name]
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            for alias in node.names:
                full = f"{base}.{alias.name}"
                yield full if full in MODULES else base


def our_module(imported: str) -> str | None:
    """The module of ours that an imported name belongs to (None: a third-party one)."""
    while imported and imported not in MODULES:
        imported = imported.rpartition(".")[0]
    return imported or None


def graph() -> dict[str, set[str]]:
    return {
        name: {m for i in imports_of(name) if (m := our_module(i)) and m != name}
        for name in MODULES
    }


def in_layer(name: str, layer: str) -> bool:
    return name == layer or name.startswith(layer + ".")


def test_core_imports_only_core_numpy_and_opencv():
    offenders = []
    for name in MODULES:
        if not in_layer(name, "device.core"):
            continue
        for imported in imports_of(name):
            top = imported.split(".")[0]
            ours = our_module(imported)
            if ours is None:
                allowed = top in STDLIB or top in OUTSIDE
            else:
                allowed = in_layer(ours, "device.core") or ours == "device"
            if not allowed:
                offenders.append(f"{name} -> {imported}")
    assert offenders == []


def test_config_imports_nothing_else_of_the_device():
    offenders = [
        f"{name} -> {target}"
        for name, targets in graph().items()
        if in_layer(name, "device.config")
        for target in targets
        if not in_layer(target, "device.config") and target != "device"
    ]
    assert offenders == []


def test_nothing_imports_the_cli():
    offenders = [
        f"{name} -> {target}"
        for name, targets in graph().items()
        if not in_layer(name, "device.cli") and name != "device.__main__"
        for target in targets
        if in_layer(target, "device.cli")
    ]
    assert offenders == []


def test_only_the_simulation_commands_import_the_simulator():
    offenders = [
        f"{name} -> {target}"
        for name, targets in graph().items()
        if in_layer(name, "device") and name not in SIMULATION_COMMANDS
        for target in targets
        if in_layer(target, "hw_sim")
    ]
    assert offenders == []


def strongly_connected(edges: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components of more than one module: the import circles."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    circles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while (w := stack.pop()) != v:
                component.append(w)
            if component:
                circles.append(sorted([v, *component]))

    for name in edges:
        if name not in index:
            visit(name)
    return circles


def test_no_import_circles():
    assert strongly_connected(graph()) == []


def test_the_run_path_loads_without_the_simulator():
    """What `facear run` runs (the service, the pipeline, the outputs, the web console and a
    video played as a camera), imported in a fresh interpreter, brings in no hw_sim module."""
    parts = [
        name
        for name in MODULES
        if in_layer(name, "device")
        and not in_layer(name, "device.cli")
        and name != "device.__main__"
    ] + ["device.cli.cmd_run"]
    code = (
        "import importlib, sys\n"
        f"for name in {parts!r}: importlib.import_module(name)\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'hw_sim'))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
