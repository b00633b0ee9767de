"""`facear bench`: benchmarks, one sub-command each (`facear bench render`, ...).

A benchmark registers itself in BENCHES with a function that adds its flags to its own
sub-parser and a function that runs it; another part of the device adds one by naming its
module in BENCH_MODULES (e.g. `facear bench track`).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib import import_module
from typing import Any

from device.config import ConfigError
from device.core.errors import InputError
from device.outputs.sinks.settings import parse_size
from headless_render.rig import RigError, load_rig

# in the order `facear bench --help` lists them
BENCH_MODULES: tuple[str, ...] = (
    "device.cli.cmd_bench",
    "device.cli.bench_landmarks",
    "device.cli.bench_track",
    "device.cli.bench_web",
    "device.cli.bench_real",
    "device.cli.bench_stills",
)


@dataclass(frozen=True)
class Bench:
    name: str
    help: str
    add_args: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


BENCHES: dict[str, Bench] = {}


def print_report(report: Any, as_json: bool, table: Callable[[Any], str]) -> int:
    """A bench's result: JSON with --json, else its table."""
    print(json.dumps(report, indent=2) if as_json else table(report), flush=True)
    return 0


def register_bench(bench: Bench) -> Bench:
    if bench.name in BENCHES and BENCHES[bench.name] is not bench:
        raise ValueError(f"bench {bench.name!r} registered twice")
    BENCHES[bench.name] = bench
    return bench


def register(sub: argparse._SubParsersAction) -> None:
    for mod in BENCH_MODULES:
        import_module(mod)
    p = sub.add_parser(
        "bench",
        help="benchmarks: " + ", ".join(BENCHES),
        description="Benchmarks of this machine; each prints a table, or JSON with --json.",
    )
    bsub = p.add_subparsers(dest="bench", metavar="BENCH", required=True)
    for b in BENCHES.values():
        bp = bsub.add_parser(b.name, help=b.help, description=b.help)
        bp.add_argument("--json", action="store_true", help="machine-readable output")
        b.add_args(bp)
        bp.set_defaults(func=b.run)


# -- bench render -----------------------------------------------------------------------------

RENDER_SIZES = ("320x320", "640x480")


def _render_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--rig",
        action="append",
        metavar="PATH",
        help="a rig to bench besides the built-in face (repeatable)",
    )
    p.add_argument("--no-builtin", action="store_true", help="skip the built-in face")
    p.add_argument(
        "--size",
        action="append",
        metavar="WxH",
        help=f"frame sizes (default {' and '.join(RENDER_SIZES)})",
    )
    p.add_argument(
        "--backend", action="append", choices=("egl", "osmesa"), help="backends (default both)"
    )
    p.add_argument(
        "--seconds", type=float, default=2.0, metavar="S", help="time per measurement (default 2)"
    )
    p.add_argument("--samples", type=int, default=4, metavar="N", help="MSAA samples (4)")
    p.add_argument(
        "--antialias",
        action="append",
        choices=("auto", "msaa", "fxaa", "none"),
        help="edge smoothing to bench (repeatable; default auto, the service's "
        "default: MSAA on a GPU, FXAA on llvmpipe)",
    )


def _pose(i: int) -> tuple[dict[str, float], tuple[float, float, float]]:
    t = i * 0.1
    w = {
        "jawOpen": 0.5 + 0.5 * math.sin(t),
        "mouthSmileLeft": 0.5 + 0.5 * math.sin(t * 0.7),
        "mouthSmileRight": 0.5 + 0.5 * math.sin(t * 0.9),
        "eyeBlinkLeft": float(i % 20 < 2),
        "eyeBlinkRight": float(i % 20 < 2),
        "browOuterUpLeft": 0.5 + 0.5 * math.cos(t),
        "browOuterUpRight": 0.5 + 0.5 * math.cos(t),
    }
    return w, (5 * math.sin(t), 15 * math.sin(t * 0.5), 3 * math.sin(t * 0.3))


def bench_render(
    rigs: list[tuple[str, Any]],
    sizes: list[tuple[int, int]],
    backends: list[str],
    seconds: float = 2.0,
    samples: int = 4,
    antialias: tuple[str, ...] = ("auto",),
) -> list[dict[str, Any]]:
    """Frames per second of render + read-back for every rig x backend x size."""
    # moderngl (OpenGL): loaded only by what renders, not at every command's start
    from headless_render.context import ContextError, create_context  # noqa: PLC0415

    results: list[dict[str, Any]] = []
    for backend in backends:
        try:
            gl = create_context(backend)
        except ContextError as e:
            for label, _ in rigs:
                for w, h in sizes:
                    results.append(
                        {
                            "rig": label,
                            "backend": backend,
                            "size": f"{w}x{h}",
                            "fps": None,
                            "error": str(e),
                        }
                    )
            continue
        try:
            for label, rig in rigs:
                for aa in antialias:
                    results += _bench_one(gl, label, rig, sizes, seconds, samples, aa, backend)
        finally:
            gl.release()
    return results


def _bench_one(
    gl: Any,
    label: str,
    rig: Any,
    sizes: list[tuple[int, int]],
    seconds: float,
    samples: int,
    aa: str,
    backend: str,
) -> list[dict[str, Any]]:
    # moderngl (OpenGL): loaded only by what renders, not at every command's start
    from headless_render.renderer import Renderer  # noqa: PLC0415

    results = []
    r = Renderer(rig, sizes[0], gl=gl, samples=samples, antialias=aa)
    try:
        for w, h in sizes:
            r.resize((w, h))
            for i in range(3):
                r.render(*_pose(i))
            n, start = 0, time.perf_counter()
            while True:
                r.render(*_pose(n))
                n += 1
                elapsed = time.perf_counter() - start
                if elapsed >= seconds and n >= 5:
                    break
            results.append(
                {
                    "rig": label,
                    "backend": backend,
                    "size": f"{w}x{h}",
                    "fps": round(n / elapsed, 2),
                    "ms_per_frame": round(1000 * elapsed / n, 2),
                    "frames": n,
                    "antialias": r.antialias,
                    "samples": r.samples if r.antialias == "msaa" else 0,
                    "vertices": rig.vertex_count,
                    "triangles": int(len(rig.faces)),
                    "targets": len(rig.shape_names),
                    "renderer": gl.renderer,
                }
            )
    finally:
        r.release()
    return results


def _run_render(args: argparse.Namespace) -> int:
    rigs: list[tuple[str, Any]] = []
    if not args.no_builtin:
        rigs.append(("builtin", load_rig("builtin")))
    for spec in args.rig or []:
        try:
            rigs.append((spec, load_rig(spec)))
        except RigError as e:
            raise InputError(f"--rig: {e}") from None
    if not rigs:
        raise ConfigError("--no-builtin", True, "with at least one --rig")
    sizes = [parse_size(s) for s in (args.size or RENDER_SIZES)]
    backends = args.backend or ["egl", "osmesa"]
    aas = tuple(args.antialias or ["auto"])
    results = bench_render(rigs, sizes, backends, args.seconds, args.samples, aas)
    if args.json:
        print(
            json.dumps(
                {
                    "bench": "render",
                    "machine": platform.machine(),
                    "processor": platform.processor() or None,
                    "results": results,
                },
                indent=2,
            )
        )
        return 0
    head = f"{'rig':<14} {'backend':<7} {'size':<9} {'aa':<7} {'fps':>7} {'ms/frame':>9}  renderer"
    print(head)
    print("-" * len(head))
    for r in results:
        lead = f"{r['rig']:<14} {r['backend']:<7} {r['size']:<9}"
        if r["fps"] is None:
            print(f"{lead} {'-':<7} {'-':>7} {'-':>9}  unavailable: {r['error']}")
            continue
        aa = f"msaa{r['samples']}" if r["antialias"] == "msaa" else r["antialias"]
        print(
            f"{lead} {aa:<7} {r['fps']:>7.1f} {r['ms_per_frame']:>9.1f}  {r['renderer']}, "
            f"{r['vertices']} vertices"
        )
    return 0


register_bench(
    Bench(
        "render",
        "frames per second of the offscreen renderer per rig, size "
        "and backend (render + read-back)",
        _render_args,
        _run_render,
    )
)
