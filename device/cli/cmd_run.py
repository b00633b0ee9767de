"""`facear run`: the live service. Camera -> pipeline -> servos over serial and engines over
OSC/UDP (and the renderer's sinks), until --duration, SIGTERM/SIGINT or the end of a
(non-looping) video file. Under systemd (Type=notify) it reports READY/WATCHDOG/STATUS/
STOPPING; SIGHUP reloads the config, SIGUSR1 starts a calibration take (docs/service.md)."""

import argparse
import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from device.cli.args import add_tracking_args, tracking_overrides
from device.config import ConfigError
from device.core.atomicio import write_atomic
from device.core.calibration import load_calibration
from device.core.errors import InputError
from device.core.frame import Camera, Frame
from device.core.profiles import requirements
from device.outputs.osc_out import PROTOCOLS as OSC_PROTOCOLS
from device.outputs.sample import Sample
from device.outputs.wire import PROTOCOLS as SERIAL_PROTOCOLS
from device.service import config
from device.service.config import check_config
from device.service.notify import Notifier
from device.service.service import Service
from device.tracking.video_camera import VideoCamera
from device.v4l2 import open_v4l2_camera
from device.v4l2.settings import capture_settings

log = logging.getLogger("facear.run")

EXIT_CODES = """signals:
  SIGTERM, SIGINT  stop: servos ease to neutral, exit within 2 s
  SIGHUP           reload the config (a bad one is rejected, the running one kept)
  SIGUSR1          start a calibration take (triggers.signal)

exit status:
  0   stopped by --duration, SIGTERM or the end of the video (servos left at neutral)
  1   unexpected error (camera or pipeline failure)
  2   --camera missing or unreadable (a V4L2 node only with service.wait_for_camera = false)
  3   detector or landmark model missing, unreadable or not 68 points
  4   --calibration file corrupt, truncated, of another schema or profile
  78  bad config key or flag value (the message names it and what is accepted)
  130 interrupted (SIGINT)"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="run the service: camera to servos (serial) and engines (OSC/UDP)",
        description="Track the camera live and send the weights and head rotation to a servo "
        "controller over serial and to an engine over OSC/UDP (and the renderer's sinks). "
        "The calibration comes from --calibration, else the state folder's saved one; without "
        "either (service.calibrate_at_start = if_missing) the first calibration.samples "
        "smoothed samples are the calibration take. A video file plays as if it were a live "
        "camera (real-time paced); removing the file unplugs it. Under systemd it sends "
        "READY/WATCHDOG/STATUS/STOPPING (docs/service.md).",
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--camera",
        metavar="VIDEO|/dev/videoN",
        help="a V4L2 node (default: camera.device, opened with the [camera] settings) or a "
        "video file played in real time",
    )
    p.add_argument(
        "--duration",
        metavar="SECONDS",
        type=float,
        help="stop after this long (default: until SIGTERM/SIGINT)",
    )
    p.add_argument("--calibration", metavar="FILE", help="load a saved calibration")
    p.add_argument(
        "--serial", metavar="PORT", help="serial port path or pyserial URL (serial.port)"
    )
    p.add_argument("--serial-protocol", choices=SERIAL_PROTOCOLS, help="serial.protocol")
    p.add_argument(
        "--osc",
        metavar="HOST:PORT",
        help="OSC/UDP receiver (osc.host, osc.port; port defaults per protocol)",
    )
    p.add_argument("--osc-protocol", choices=OSC_PROTOCOLS, help="osc.protocol")
    p.add_argument(
        "--web",
        metavar="HOST:PORT",
        help="serve the web console (web.enabled, http.host, http.port; HOST alone keeps "
        "the port, 8080 by default). Anything but 127.0.0.1 needs the token of "
        "`facear web-token`",
    )
    p.add_argument("--loop", action="store_true", help="loop a video file")
    p.add_argument(
        "--video-speed",
        metavar="FACTOR",
        type=float,
        default=1.0,
        help="play a video file at FACTOR times real time (default 1)",
    )
    p.add_argument(
        "--state-dir",
        metavar="DIR",
        help="where the calibration is persisted (service.state_dir; default $STATE_DIRECTORY)",
    )
    p.add_argument(
        "--control-socket",
        metavar="PATH",
        help="unix socket for `facear calibrate` (service.control_socket; default "
        "$RUNTIME_DIRECTORY/control.sock)",
    )
    p.add_argument("--stats", metavar="FILE", help="write the run's counters as JSON on exit")
    p.add_argument(
        "--record",
        metavar="FILE",
        help="append one JSON line per processed frame: frame (the camera's "
        "sequence number), ts (its timestamp), out (monotonic time it went to the "
        "outputs), face, calibrating, weights, rotation",
    )
    add_tracking_args(p)
    p.set_defaults(func=run)


def parse_host_port(text: str, flag: str = "--osc") -> tuple[str, int | None]:
    """'host:port', 'host', '[::1]:port' -> (host, port or None)."""
    host, port = text, None
    if text.startswith("["):
        host, _, rest = text[1:].partition("]")
        port = rest[1:] if rest.startswith(":") else None
    elif text.count(":") == 1:
        host, port = text.split(":")
    if not host or (port is not None and not (port.isdigit() and 0 < int(port) < 65536)):
        raise ConfigError(flag, text, "HOST:PORT with a port in 1..65535 (or HOST alone)")
    return host, int(port) if port is not None else None


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    o = tracking_overrides(args)
    o.update(
        {
            "serial.port": args.serial,
            "serial.protocol": args.serial_protocol,
            "osc.protocol": args.osc_protocol,
            "service.state_dir": args.state_dir,
            "service.control_socket": args.control_socket,
        }
    )
    if args.osc:
        host, port = parse_host_port(args.osc)
        o.update({"osc.host": host, "osc.port": port})
    if args.web:
        host, port = parse_host_port(args.web, "--web")
        o.update({"web.enabled": True, "http.host": host, "http.port": port})
    return o


def camera_opener(
    source: str, cfg: Any, loop: bool = False, speed: float = 1.0
) -> Callable[[], Camera]:
    """A function opening the camera afresh (the run loop re-opens it after a loss)."""
    if source.startswith("/dev/"):
        settings = capture_settings(cfg.camera, cfg.tracking.wants_color)
        return lambda: open_v4l2_camera(source, settings)
    if not Path(source).is_file():
        raise InputError(f"--camera {source}: no such video file (or a /dev/videoN node)")

    def open_file() -> Camera:
        return VideoCamera(source, loop=loop, speed=speed)

    return open_file


def _open_record(path: str) -> IO[str]:
    try:
        return open(path, "a")  # noqa: SIM115 - closed by run()
    except OSError as e:
        raise InputError(f"--record {path}: cannot write ({e.strerror})") from None


def _recorder(out: IO[str]) -> Callable[[Frame, Any, Sample], None]:
    def hook(frame: Frame, _result: Any, sample: Sample) -> None:
        rot = sample.rotation
        line = {
            "frame": frame.seq,
            "t": round(sample.t, 6),
            "ts": frame.timestamp,
            "out": time.monotonic(),
            "face": sample.face,
            "calibrating": sample.calibrating,
            "weights": {k: round(v, 5) for k, v in sample.weights.items()},
            "rotation": [round(a, 3) for a in rot] if rot else None,
        }
        out.write(json.dumps(line) + "\n")

    return hook


def run(args: argparse.Namespace) -> int:
    overrides = _overrides(args)
    cfg = config.load(args.config, overrides)
    if args.duration is not None and args.duration <= 0:
        raise ConfigError("--duration", args.duration, "a number of seconds > 0")
    if args.video_speed <= 0:
        raise ConfigError("--video-speed", args.video_speed, "a factor > 0")
    check_config(cfg)  # across keys, before any device or file is opened
    fit = requirements(cfg.tracking.profile, cfg.tracking.landmarks)
    calibration = load_calibration(args.calibration, fit) if args.calibration else None

    def make_opener(c: config.Config) -> Callable[[], Camera]:
        return camera_opener(args.camera or c.camera.device, c, args.loop, args.video_speed)

    make_opener(cfg)  # a missing video file is an error now (exit 2), not a retry loop
    service = Service(
        cfg,
        make_opener,
        load_config=lambda: config.load(args.config, overrides),
        calibration=calibration,
        notifier=Notifier.from_env(),
        duration=args.duration,
    )
    record = _open_record(args.record) if args.record else None
    if record is not None:
        service.frame_hooks.append(_recorder(record))
    try:
        reason = service.run()
    finally:
        if record is not None:
            record.close()
    loop = service.loop
    if loop is None:  # stopped while starting
        print(f"run: {reason} while starting", flush=True)
        return 130 if reason == "SIGINT" else 0
    if args.stats:
        report = loop.report()
        snap = service.snapshot().to_json()
        report["service"] = {k: snap[k] for k in ("calibration", "config", "ready_after_s")}
        write_atomic(args.stats, (json.dumps(report, indent=2) + "\n").encode())
    print(f"run: {reason}: {loop.summary()}", flush=True)
    if loop.error is not None:
        return 1
    return 130 if reason == "SIGINT" else 0
