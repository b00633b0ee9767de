"""`facear check`: is this machine ready? Each check reports ok, warn, fail or skip.

Checks are registered with @register_check and run in registration order. Another part of
the device adds its own (camera, serial ...) in its module and names the module in
CHECK_MODULES below; a check function takes the validated config and returns a
CheckResult (raising is a failure with the exception's message):

    @register_check("camera")
    def camera(cfg) -> CheckResult:
        ...
        return CheckResult("ok", "/dev/video0: UVC Camera, YUYV 640x480 @ 30")
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import socket
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import import_module
from pathlib import Path
from typing import Any

from device.cli.args import add_config_arg
from device.cli.cmd_render import load_configured_rig
from device.core.arkit import ARKIT_NAMES
from device.core.errors import FaceARError
from device.outputs.sinks.framebuffer import query
from device.service import config
from device.tracking.detect import find_lbp_cascade
from device.tracking.landmarks import find_dlib_model
from device.tracking.mesh import MODEL_FILES, find_model
from device.tracking.settings import TrackingSettings
from device.web.console import needs_token
from device.web.security import TOKEN_FILE, read_token

# Modules whose import registers checks (this one's are below).
CHECK_MODULES: tuple[str, ...] = ("device.cli.cmd_check",)

STATUSES = ("ok", "warn", "fail", "skip")

EXIT_CODES = """exit status:
  0   no check failed (warnings allowed)
  1   at least one check failed
  78  bad config file or flag value"""


@dataclass
class CheckResult:
    status: str  # ok, warn, fail, skip
    summary: str
    details: dict[str, Any] = field(default_factory=dict)


CheckFn = Callable[[config.Config], CheckResult]
CHECKS: dict[str, CheckFn] = {}


def register_check(name: str) -> Callable[[CheckFn], CheckFn]:
    def deco(fn: CheckFn) -> CheckFn:
        if name in CHECKS and CHECKS[name] is not fn:
            raise ValueError(f"check {name!r} registered twice")
        CHECKS[name] = fn
        return fn

    return deco


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "check",
        help="check this machine: OpenGL backend, rig, models, sinks, HTTP port ...",
        description="Run the readiness checks and print one line each (ok / warn / fail / "
        "skip); --json prints them as one JSON object.",
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_config_arg(p, f"TOML config file (default {config.DEFAULT_PATH} if it exists)")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument(
        "--only", metavar="NAME", action="append", help="run only this check (repeatable)"
    )
    p.set_defaults(func=run)


def run_checks(cfg: config.Config, only: list[str] | None = None) -> dict[str, CheckResult]:
    for mod in CHECK_MODULES:
        import_module(mod)
    results: dict[str, CheckResult] = {}
    for name, fn in CHECKS.items():
        if only and name not in only:
            continue
        try:
            res = fn(cfg)
        except Exception as e:
            res = CheckResult("fail", f"{type(e).__name__}: {e}")
        if res.status not in STATUSES:
            res = CheckResult("fail", f"check returned status {res.status!r}")
        results[name] = res
    return results


def run(args: argparse.Namespace) -> int:
    path = args.config
    if path is None and config.DEFAULT_PATH.is_file():
        path = str(config.DEFAULT_PATH)
    cfg = config.load(path)
    for mod in CHECK_MODULES:
        import_module(mod)
    if args.only:
        unknown = [n for n in args.only if n not in CHECKS]
        if unknown:
            raise config.ConfigError("--only", ",".join(unknown), "one of " + ", ".join(CHECKS))
    results = run_checks(cfg, args.only)
    if args.json:
        print(
            json.dumps(
                {
                    "config": cfg.source,
                    "checks": {
                        n: {
                            "status": r.status,
                            "summary": r.summary,
                            **({"details": r.details} if r.details else {}),
                        }
                        for n, r in results.items()
                    },
                },
                indent=2,
            )
        )
    else:
        print(f"config: {cfg.source}")
        width = max((len(n) for n in results), default=4)
        for n, r in results.items():
            print(f"{r.status:<4}  {n:<{width}}  {r.summary}")
    return 1 if any(r.status == "fail" for r in results.values()) else 0


# -- the checks of the renderer and what it needs ---------------------------------------------


@register_check("opengl")
def check_opengl(cfg: config.Config) -> CheckResult:
    """Both offscreen backends; which one render.backend gets."""
    # moderngl (OpenGL): loaded only by what renders, not at every command's start
    from headless_render.context import BACKENDS, probe  # noqa: PLC0415

    probes = {b: probe(b) for b in BACKENDS}
    wanted = cfg.render.backend
    order = BACKENDS if wanted == "auto" else (wanted,)
    chosen = next((b for b in order if probes[b]["ok"]), None)
    parts = []
    for b in BACKENDS:
        pr = probes[b]
        parts.append(f"{b} {pr['renderer']} ({pr['version']})" if pr["ok"] else f"{b} unavailable")
    if chosen is None:
        return CheckResult(
            "fail",
            f"no OpenGL for render.backend={wanted}: "
            + "; ".join(p.get("error", "") for p in probes.values()),
            {"backends": probes},
        )
    status = "ok" if all(p["ok"] for p in probes.values()) else "warn"
    return CheckResult(
        status,
        f"using {chosen}: {probes[chosen]['renderer']}; " + "; ".join(parts),
        {"backend": chosen, "backends": probes},
    )


@register_check("rig")
def check_rig(cfg: config.Config) -> CheckResult:
    rig = load_configured_rig(cfg)
    arkit = [n for n in rig.shape_names if n in ARKIT_NAMES]
    details = {
        "rig": cfg.render.rig,
        "vertices": rig.vertex_count,
        "targets": len(rig.shape_names),
        "arkit_targets": len(arkit),
        "unknown_names": rig.unknown_names,
        "notes": rig.notes,
    }
    summary = (
        f"{cfg.render.rig}: {rig.vertex_count} vertices, {len(rig.shape_names)} "
        f"targets ({len(arkit)} ARKit)"
    )
    if rig.unknown_names:
        return CheckResult(
            "warn",
            summary + f"; unknown names: {', '.join(rig.unknown_names)}"
            " (map them with render.name_map)",
            details,
        )
    if not arkit:
        return CheckResult("warn", summary + "; no target maps to an ARKit name", details)
    return CheckResult("ok", summary, details)


@register_check("models")
def check_models(cfg: config.Config) -> CheckResult:
    """The face detector's cascade and the landmark model the config points at."""
    t = cfg.tracking
    found: dict[str, str] = {}
    problems: list[str] = []
    try:
        found["lbp_cascade"] = str(find_lbp_cascade(t.lbp_cascade))
    except (FaceARError, OSError) as e:
        problems.append(str(e))
    if t.landmarks == "lbf":
        p = t.lbf_model
        if p and Path(p).is_file():
            found["lbf_model"] = p
        else:
            problems.append(f"tracking.lbf_model {p!r}: not found")
    elif t.landmarks == "dlib":
        try:
            found["dlib_model"] = str(find_dlib_model(t.dlib_model))
        except (FaceARError, OSError) as e:
            problems.append(str(e))
    notes = _check_mesh_models(t, found, problems)
    if problems:
        return CheckResult("fail", "; ".join(problems + notes), found)
    return CheckResult("ok", ", ".join([f"{k} {v}" for k, v in found.items()] + notes), found)


def _check_mesh_models(
    t: TrackingSettings, found: dict[str, str], problems: list[str]
) -> list[str]:
    """The mesh backend's and BlazeFace's models and LiteRT's interpreter: a failure where the
    config uses them, a note where it does not."""
    kinds = ["mesh", "iris"] if t.landmarks == "mesh" else []
    if t.detector == "blazeface":
        kinds.append(f"blazeface_{t.blazeface_range}")
    missing: list[str] = []
    for kind in MODEL_FILES:
        try:
            found[f"{kind}_model"] = str(find_model(kind, t.mesh_models))
        except (FaceARError, OSError) as e:
            (problems if kind in kinds else missing).append(str(e))
    if importlib.util.find_spec("ai_edge_litert") is None:
        absent = "LiteRT's interpreter is not installed (pip install ai-edge-litert)"
        (problems if kinds else missing).append(absent)
    if missing and not kinds:
        return [
            "mesh models unavailable (needed only for --landmarks mesh or --detector "
            "blazeface): " + missing[0]
        ]
    return []


@register_check("render_sinks")
def check_sinks(cfg: config.Config) -> CheckResult:
    """The configured sinks' devices and paths, without writing to them."""
    r = cfg.render
    if not r.sinks:
        return CheckResult("skip", "render.sinks = [] (the renderer is off)")
    notes, status = [], "ok"
    for name in r.sinks:
        if name == "framebuffer":
            dev = r.framebuffer
            try:
                fd = os.open(dev, os.O_RDONLY)
                try:
                    notes.append(f"framebuffer {dev}: {query(fd).describe()}")
                finally:
                    os.close(fd)
            except OSError as e:
                status = "fail"
                notes.append(f"framebuffer {dev}: {e.strerror or e}")
        elif name == "v4l2":
            dev = r.v4l2_device
            if not os.path.exists(dev):
                status = "fail"
                notes.append(f"v4l2 {dev}: missing (modprobe v4l2loopback video_nr=10 ...)")
            else:
                notes.append(f"v4l2 {dev}: present")
        elif name in ("file", "video"):
            folder = Path(getattr(r, name).replace("{", "").replace("}", "")).parent
            if not folder.is_dir() or not os.access(folder, os.W_OK):
                status = "fail"
                notes.append(f"{name} {getattr(r, name)}: folder {folder} not writable")
            else:
                notes.append(f"{name} {getattr(r, name)}")
        elif name == "mjpeg":
            notes.append(f"mjpeg on http://{cfg.http.host}:{cfg.http.port}{r.stream_path}")
    return CheckResult(status, "; ".join(notes))


@register_check("http")
def check_http(cfg: config.Config) -> CheckResult:
    host, port = cfg.http.host, cfg.http.port
    fam = socket.AF_INET6 if ":" in host else socket.AF_INET
    s = socket.socket(fam, socket.SOCK_STREAM)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((host, port))
    except OSError as e:
        return CheckResult(
            "warn", f"{host}:{port} cannot be bound ({e.strerror}); in use by a running service?"
        )
    finally:
        s.close()
    where = "this machine only" if host.startswith("127.") or host == "::1" else "the network"
    return CheckResult("ok", f"{host}:{port} free ({where})")


@register_check("web")
def check_web(cfg: config.Config) -> CheckResult:
    if not cfg.web.enabled:
        return CheckResult("skip", "web console off (web.enabled, or `facear run --web`)")
    where = f"http://{cfg.http.host}:{cfg.http.port}/"
    if not needs_token(cfg.web, cfg.http):
        return CheckResult("ok", f"console on {where} (loopback: no token)")
    folder = config.resolve_state_dir(cfg.service, os.environ)
    if folder is None:
        return CheckResult(
            "warn",
            f"console on {where}: no state_dir, so the token changes at "
            "every start (set service.state_dir)",
        )
    try:
        token = read_token(folder)
    except (OSError, ValueError) as e:
        return CheckResult("warn", f"console on {where}: {folder / TOKEN_FILE}: {e}")
    made = "present" if token else "made at the first start"
    return CheckResult("ok", f"console on {where}, token {made} ({folder / TOKEN_FILE})")
