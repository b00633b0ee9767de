"""`facear render`: one frame of a rig to a PNG/JPEG file, a rig's target names, or the
render loop live into its sinks (framebuffer, MJPEG stream, V4L2 output, files)."""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from device.cli.args import add_config_arg
from device.config import ConfigError
from device.core.arkit import ARKIT_NAMES
from device.core.errors import FaceARError, InputError
from device.outputs.sinks import build_render_loop, build_sinks
from device.outputs.sinks.files import IMAGE_SUFFIXES, encode_image
from device.outputs.sinks.settings import parse_size
from device.service import config
from device.web.http_server import from_config
from headless_render.names import parse_table, parse_weights
from headless_render.rig import RigError, load_rig

log = logging.getLogger("facear.render")

EXIT_CODES = """exit status:
  0   rendered (or listed, or ran for --seconds)
  1   unexpected error
  2   rig, --play file, --out path or sink device missing or unusable
  5   no OpenGL context (neither EGL nor OSMesa works: see `facear check`)
  78  bad config key or flag value (the message names it and what is accepted)
  130 interrupted"""


class NoOpenGL(FaceARError):
    exit_code = 5


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "render",
        help="render a rig offscreen: one frame to a file, its names, or live to sinks",
        description="Render the face rig offscreen (EGL or OSMesa). With --out: one frame "
        "with the given weights and head rotation. With --names: the rig's target names and "
        "the ARKit names they map to. With --live: the render loop into its sinks "
        "(render.sinks or --sink), driven by a `facear track` JSON Lines file (--play) or a "
        "built-in expression cycle.",
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_config_arg(p)
    p.add_argument(
        "--rig",
        metavar="PATH",
        help="'builtin', a folder of OBJ files or a .gltf/.glb (render.rig)",
    )
    p.add_argument(
        "--map",
        metavar="NAME=ARKIT",
        action="append",
        default=None,
        help="map a rig's target name to an ARKit name (repeatable; render.name_map)",
    )
    p.add_argument(
        "--weights",
        metavar="NAME=W,...",
        default="",
        help="blendshape weights by ARKit (or seed) name, e.g. jawOpen=1,eyeBlinkLeft=0.5",
    )
    p.add_argument(
        "--rotation",
        metavar="PITCH,YAW,ROLL",
        default="0,0,0",
        help="head rotation in degrees (pitch>0 nose up, yaw>0 nose to the image's "
        "right, roll>0 clockwise)",
    )
    p.add_argument("--size", metavar="WxH", help="frame size (render.size, default 640x480)")
    p.add_argument("--backend", choices=("auto", "egl", "osmesa"), help="render.backend")
    p.add_argument("--samples", type=int, metavar="N", help="MSAA samples (render.samples)")
    p.add_argument(
        "--antialias",
        choices=("auto", "msaa", "fxaa", "none"),
        help="render.antialias (auto: MSAA for --out, else MSAA on a GPU and FXAA on llvmpipe)",
    )
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--out", "-o", metavar="FILE.png", help="write one frame (.png/.jpg)")
    mode.add_argument(
        "--names", action="store_true", help="list the rig's targets and their ARKit names"
    )
    mode.add_argument("--live", action="store_true", help="run the render loop into its sinks")
    live = p.add_argument_group("--live")
    live.add_argument(
        "--sink",
        action="append",
        metavar="NAME",
        default=None,
        help="file, video, framebuffer, mjpeg or v4l2 (repeatable; render.sinks)",
    )
    live.add_argument(
        "--play",
        metavar="FILE.jsonl",
        help="weights and rotation from `facear track` output (- = stdin), "
        "paced by their timestamps",
    )
    live.add_argument("--loop", action="store_true", help="repeat --play")
    live.add_argument("--seconds", type=float, metavar="S", help="stop after S seconds")
    live.add_argument("--fps", type=float, help="render.fps")
    live.add_argument("--port", type=int, help="HTTP port for the mjpeg sink (http.port)")
    live.add_argument("--host", help="HTTP bind address (http.host, default 127.0.0.1)")
    live.add_argument("--framebuffer", metavar="/dev/fbN", help="render.framebuffer")
    live.add_argument("--v4l2-device", metavar="/dev/videoN", help="render.v4l2_device")
    live.add_argument("--file", metavar="PATH", help="render.file")
    live.add_argument("--video", metavar="PATH", help="render.video")
    p.set_defaults(func=run)


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    return {
        "render.rig": args.rig,
        "render.name_map": args.map,
        "render.size": args.size,
        "render.backend": args.backend,
        "render.samples": args.samples,
        "render.antialias": args.antialias,
        "render.sinks": args.sink,
        "render.fps": args.fps,
        "render.framebuffer": args.framebuffer,
        "render.v4l2_device": args.v4l2_device,
        "render.file": args.file,
        "render.video": args.video,
        "http.port": args.port,
        "http.host": args.host,
    }


def parse_rotation(text: str) -> tuple[float, float, float]:
    parts = [p.strip() for p in text.split(",")]
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise ConfigError("--rotation", text, "PITCH,YAW,ROLL in degrees, e.g. 0,20,0")
    return vals


def load_configured_rig(cfg: config.Config) -> Any:
    try:
        table = parse_table(cfg.render.name_map)
    except ValueError as e:
        raise ConfigError("render.name_map", cfg.render.name_map, str(e)) from None
    try:
        return load_rig(cfg.render.rig, table)
    except RigError as e:
        raise InputError(f"rig: {e}") from None


def run(args: argparse.Namespace) -> int:
    cfg = config.load(args.config, _overrides(args))
    if args.names:
        return _names(load_configured_rig(cfg))
    if args.live:
        return _live(cfg, args)
    return _one(cfg, args)


def _names(rig: Any) -> int:
    print(
        f"rig {rig.name}: {rig.vertex_count} vertices, {len(rig.faces)} triangles, "
        f"{len(rig.shape_names)} targets"
    )
    width = max((len(s) for s in rig.source_names), default=4)
    for src, name in zip(rig.source_names, rig.shape_names, strict=True):
        mark = (
            "  (unknown: not an ARKit name; map it with --map)" if src in rig.unknown_names else ""
        )
        print(f"  {src:<{width}}  -> {name}{mark}")
    for note in rig.notes:
        print(f"note: {note}")
    return 0


def _one(cfg: config.Config, args: argparse.Namespace) -> int:
    # moderngl (OpenGL): loaded only by what renders, not at every command's start
    from headless_render.context import ContextError  # noqa: PLC0415
    from headless_render.renderer import Renderer  # noqa: PLC0415

    out = Path(args.out)
    if out.suffix.lower() not in IMAGE_SUFFIXES:
        raise ConfigError("--out", args.out, "a .png, .jpg or .jpeg file")
    try:
        weights = parse_weights(args.weights)
    except ValueError as e:
        raise ConfigError("--weights", args.weights, f"NAME=VALUE,... ({e})") from None
    rotation = parse_rotation(args.rotation)
    size = parse_size(cfg.render.size, "--size")
    rig = load_configured_rig(cfg)
    known = set(rig.shape_names)
    bad = [n for n in weights if n not in known and n not in ARKIT_NAMES]
    if bad:
        raise ConfigError(
            "--weights",
            ",".join(bad),
            "ARKit names, seed names or the rig's own target names (see --names)",
        )
    for n in weights:
        if n not in known:
            log.warning("rig %s has no target %s: ignored", rig.name, n)
    try:
        aa = cfg.render.antialias
        renderer = Renderer(
            rig,
            size,
            cfg.render.backend,
            cfg.render.samples,
            antialias="msaa" if aa == "auto" else aa,
        )  # a still: the best
    except ContextError as e:
        raise NoOpenGL(str(e)) from None
    try:
        frame = renderer.render(weights, rotation)
        backend = renderer.gl.describe()
    finally:
        renderer.release()
    data = encode_image(frame, out.suffix, cfg.render.jpeg_quality)
    try:
        out.write_bytes(data)
    except OSError as e:
        raise InputError(f"--out {out}: cannot write ({e.strerror})") from None
    log.info("%s: %dx%d, rig %s, %s", out, size[0], size[1], rig.name, backend)
    return 0


# -- live -----------------------------------------------------------------------------------


def demo_pose(t: float) -> tuple[dict[str, float], tuple[float, float, float]]:
    """A looping expression cycle (12 s) with blinks and a slow head sway."""

    def bump(t0: float, t1: float) -> float:
        if not t0 <= c <= t1:
            return 0.0
        return math.sin(math.pi * (c - t0) / (t1 - t0)) ** 2

    c = t % 12.0
    blink = 1.0 if (t % 3.7) < 0.15 else 0.0
    w = {
        "jawOpen": 0.8 * bump(0.5, 2.5),
        "mouthSmileLeft": bump(3.0, 5.5),
        "mouthSmileRight": bump(3.0, 5.5),
        "browOuterUpLeft": bump(6.0, 7.5),
        "browOuterUpRight": bump(6.0, 7.5),
        "browInnerUp": 0.6 * bump(6.0, 7.5),
        "mouthPucker": bump(8.0, 9.5),
        "eyeBlinkLeft": max(blink, bump(10.0, 11.5)),
        "eyeBlinkRight": blink,
    }
    rot = (4.0 * math.sin(t * 0.7), 14.0 * math.sin(t * 0.45), 3.0 * math.sin(t * 0.3))
    return w, rot


def _play(
    path: str, loop: bool
) -> Iterator[tuple[float, dict[str, float], tuple[float, float, float] | None]]:
    while True:
        try:
            f = sys.stdin if path == "-" else open(path)  # noqa: SIM115
        except OSError as e:
            raise InputError(f"--play {path}: {e.strerror}") from None
        with f:
            for lineno, line in enumerate(f, 1):
                if not line.strip():
                    continue
                try:
                    doc = json.loads(line)
                    t = float(doc.get("t", 0.0))
                    weights = {str(k): float(v) for k, v in (doc.get("weights") or {}).items()}
                    r = doc.get("rotation") or {}
                    rot = None
                    if r.get("pitch") is not None:
                        rot = (float(r["pitch"]), float(r["yaw"]), float(r["roll"]))
                except (ValueError, TypeError, AttributeError) as e:
                    raise InputError(f"--play {path}:{lineno}: not a track record ({e})") from None
                yield t, weights, rot
        if not loop or path == "-":
            return


def _live(cfg: config.Config, args: argparse.Namespace) -> int:
    # moderngl (OpenGL): loaded only by what renders, not at every command's start
    from headless_render.context import ContextError  # noqa: PLC0415

    names = cfg.render.sinks
    if not names:
        raise ConfigError("render.sinks", names, "at least one sink (--sink mjpeg, ...)")
    server = None
    if "mjpeg" in names:
        server = from_config(cfg.http)
    sinks = build_sinks(cfg.render, server)
    loop = build_render_loop(cfg.render, sinks)
    try:
        loop.start()
    except RuntimeError as e:
        loop.stop()
        if isinstance(loop.exception, ContextError):
            raise NoOpenGL(str(e)) from None
        raise InputError(str(e)) from None
    if server is not None:
        try:
            server.start()
        except OSError as e:
            loop.stop()
            raise InputError(f"http {cfg.http.host}:{cfg.http.port}: {e}") from None
        print(
            f"render: stream at {server.url(cfg.render.stream_path)}",
            file=sys.stderr,
            flush=True,
        )
    print(
        f"render: {loop.gl_description}; sinks: {', '.join(r.name for r in loop.runners)}",
        file=sys.stderr,
        flush=True,
    )
    started = time.monotonic()
    deadline = started + args.seconds if args.seconds else None
    try:
        if args.play:
            first: float | None = None
            last_t = base = 0.0
            for t, weights, rot in _play(args.play, args.loop):
                if first is None or t < last_t:  # the start, or --loop came round
                    first, base = t, time.monotonic()
                last_t = t
                delay = base + (t - first) - time.monotonic()
                if deadline is not None:
                    delay = min(delay, deadline - time.monotonic())
                if delay > 0:
                    time.sleep(delay)
                if deadline is not None and time.monotonic() >= deadline:
                    break
                loop.submit(weights, rot)
                if loop.error:
                    break
        else:
            while deadline is None or time.monotonic() < deadline:
                w, rot = demo_pose(time.monotonic() - started)
                loop.submit(w, rot)
                time.sleep(1.0 / max(cfg.render.fps, 1.0))
                if loop.error:
                    break
        if deadline is not None and not loop.error:
            time.sleep(max(0.0, deadline - time.monotonic()))
    except KeyboardInterrupt:
        pass
    finally:
        stats = loop.stats()
        loop.stop()
        if server is not None:
            server.stop()
    print(json.dumps(stats), file=sys.stderr, flush=True)
    if stats.get("error"):
        raise FaceARError(stats["error"])
    return 0
