"""`facear bench web`: what an open console page costs the tracking loop.

It runs the real service (`facear run --web`) on the synthetic face video played as a live
camera and reads its own counters over the control socket (not over HTTP, so measuring adds
no web traffic) in consecutive windows:

    no client      nothing connected
    camera view, rendered face, weights (SSE)
                   a plain HTTP client reading one of the page's streams
    page streams   all three at once: what the page reads (the cost to the device of a
                   phone showing the page)
    chromium       headless chromium showing the page on this machine (also pays for the
                   browser's own rendering: an upper bound)
    no client      again, to show the loop recovers

With --slow-clients N the windows are instead: no client; N sockets trickling a request
head a byte a second (reconnecting whenever the server drops them) while an authenticated
client polls /api/status; no client again. The console then needs the token (web.token =
"always"), so the poller is an authenticated client and the trickled requests are not.

Per window: the loop's frames per second, frames dropped, recent latency, and the service's
CPU use (per cent of one core, from /proc, its renderer process included); plus what the
streams delivered.
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from device.cli.cmd_bench import Bench, print_report, register_bench
from device.cli.web_load import Reader, SlowClients, StatusPoller, cpu_seconds
from device.service.control import request
from device.web.browser import headless_chromium, unavailable_reason
from hw_sim.synth import cached_video


class _Service:
    def __init__(
        self, folder: Path, video: Path, port: int, speed: float, token: bool = False
    ) -> None:
        self.socket = folder / "control.sock"
        self.state = folder / "state"
        cfg = folder / "config.toml"
        cfg.write_text(
            f'[service]\ncalibrate_at_start = "never"\ncontrol_socket = "{self.socket}"\n'
            f'state_dir = "{self.state}"\n' + ('[web]\ntoken = "always"\n' if token else "")
        )
        cmd = [
            sys.executable,
            "-m",
            "device",
            "run",
            "--config",
            str(cfg),
            "--camera",
            str(video),
            "--loop",
            "--video-speed",
            str(speed),
            "--web",
            f"127.0.0.1:{port}",
        ]
        self.log = open(folder / "service.log", "w")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT)

    def status(self) -> dict[str, Any]:
        return request(self.socket, {"cmd": "status"})["status"]

    def wait_ready(self, timeout: float = 120.0) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise RuntimeError(
                    f"the service exited ({self.proc.returncode}): see {self.log.name}"
                )
            try:
                if self.status()["state"] == "running":
                    return
            except Exception:  # noqa: BLE001 - not listening yet
                pass
            time.sleep(0.3)
        raise RuntimeError("the service did not become ready")

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(20)
        self.log.close()


def _window(svc: _Service, seconds: float) -> dict[str, Any]:
    a, cpu_a, t_a = svc.status(), cpu_seconds(svc.proc.pid), time.monotonic()
    time.sleep(seconds)
    b, cpu_b, t_b = svc.status(), cpu_seconds(svc.proc.pid), time.monotonic()
    dt = t_b - t_a
    ra, rb = a["run"], b["run"]
    lat = rb.get("latency_s_recent")
    return {
        "fps": (rb["processed"] - ra["processed"]) / dt,
        "dropped": rb["dropped"] - ra["dropped"],
        "latency_ms_recent": lat * 1000 if lat is not None else None,
        "cpu_percent": 100 * (cpu_b - cpu_a) / dt,
        "rendered": b["render"].get("rendered", 0) - a["render"].get("rendered", 0),
        "seconds": dt,
    }


# the plain-HTTP windows: what each of the page's streams costs, then all three together
STREAM_WINDOWS = (
    ("camera view", ("/camera.mjpg",)),
    ("rendered face", ("/stream.mjpg",)),
    ("weights (SSE)", ("/api/events",)),
    ("page streams", ("/camera.mjpg", "/stream.mjpg", "/api/events")),
)


def _with_readers(svc: _Service, port: int, paths: tuple[str, ...], seconds: float) -> dict:
    readers = [Reader(port, p) for p in paths]
    for r in readers:
        r.start()
    time.sleep(1.0)  # connected, the renderer woken
    window = _window(svc, seconds)
    for r in readers:
        r.stop.set()
    window["stream_kB_per_s"] = sum(r.bytes for r in readers) / 1000 / (seconds + 1)
    return window


def _with_chromium(svc: _Service, port: int, seconds: float) -> dict:
    reason = unavailable_reason()
    if reason is not None:
        return {"skipped": reason}
    driver = headless_chromium()
    try:
        driver.get(f"http://127.0.0.1:{port}/")
        time.sleep(2.0)
        return _window(svc, seconds)
    finally:
        driver.quit()


def _with_slow_clients(svc: _Service, port: int, count: int, seconds: float) -> dict:
    token = (svc.state / "web-token").read_text().strip()
    slow = SlowClients(port, count)
    slow.start()
    end = time.monotonic() + 30
    while slow.open < count and time.monotonic() < end:  # all connected and trickling
        time.sleep(0.2)
    poller = StatusPoller(port, token)
    poller.start()
    window = _window(svc, seconds)
    poller.stop.set()
    poller.join(70)
    window["http"] = svc.status()["web"].get("http")
    slow.stop.set()
    slow.join(10)
    window["slow_clients"] = {
        "count": count,
        "open": slow.open,
        "reconnects": slow.reconnects,
        "answered_408": slow.answers,
        "bytes_sent": slow.sent,
    }
    window["status_poll"] = poller.summary()
    return window


def run_slow_bench(seconds: float, speed: float, count: int, video: Path | None = None) -> dict:
    def slow(svc: _Service, port: int) -> dict[str, Any]:
        name = f"{count} slow clients"
        _progress(name)
        return {name: _with_slow_clients(svc, port, count, seconds)}

    return _bench(seconds, speed, video, slow, token=True)


def run_bench(seconds: float, speed: float, video: Path | None = None) -> dict[str, Any]:
    def streams(svc: _Service, port: int) -> dict[str, Any]:
        windows = {}
        for name, paths in STREAM_WINDOWS:
            _progress(name)
            windows[name] = _with_readers(svc, port, paths, seconds)
        _progress("chromium")
        windows["chromium"] = _with_chromium(svc, port, seconds)
        return windows

    return _bench(seconds, speed, video, streams)


def _bench(
    seconds: float,
    speed: float,
    video: Path | None,
    middle: Callable[[_Service, int], dict[str, Any]],
    token: bool = False,
) -> dict[str, Any]:
    """The service on `video` with no client, then `middle`'s windows, then no client again."""
    video = video or cached_video("calib-test")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    windows: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="facear-bench-web-") as tmp:
        svc = _Service(Path(tmp), video, port, speed, token=token)
        try:
            svc.wait_ready()
            time.sleep(2.0)  # past start-up
            _progress("no client")
            windows["no client"] = _window(svc, seconds)
            windows.update(middle(svc, port))
            time.sleep(2.0)
            _progress("no client (again)")
            windows["no client (again)"] = _window(svc, seconds)
        finally:
            svc.stop()
    return {
        "video": str(video),
        "video_speed": speed,
        "window_s": seconds,
        "cpus": os.cpu_count(),
        "windows": windows,
    }


def _progress(what: str) -> None:
    print(f"bench web: measuring '{what}'", file=sys.stderr, flush=True)


def format_table(report: dict[str, Any]) -> str:
    base = report["windows"]["no client"]["fps"]
    lines = [
        f"service on {Path(report['video']).name} at {report['video_speed']:g}x real time, "
        f"{report['window_s']:g} s windows, {report['cpus']} CPUs",
        f"{'window':<20} {'fps':>7} {'vs none':>8} {'dropped':>8} {'latency ms':>11} "
        f"{'CPU %':>7} {'rendered':>9}",
    ]
    for name, w in report["windows"].items():
        if "skipped" in w:
            lines.append(f"{name:<20} skipped: {w['skipped']}")
            continue
        lat = f"{w['latency_ms_recent']:.1f}" if w["latency_ms_recent"] is not None else "-"
        lines.append(
            f"{name:<20} {w['fps']:>7.1f} {w['fps'] / base:>8.2f} {w['dropped']:>8} "
            f"{lat:>11} {w['cpu_percent']:>7.0f} {w['rendered']:>9}"
        )
        if "status_poll" in w:
            p, sc = w["status_poll"], w["slow_clients"]
            worst = f"{p['worst_ms']:.0f}" if p["worst_ms"] is not None else "-"
            median = f"{p['median_ms']:.0f}" if p["median_ms"] is not None else "-"
            lines.append(
                f"  authenticated GET /api/status: {p['ok']}/{p['answers']} answered "
                f"200, worst {worst} ms, median {median} ms"
            )
            lines.append(
                f"  slow sockets: {sc['open']} open at the end, {sc['reconnects']} "
                f"closed by the server ({sc['answered_408']} with 408), "
                f"{sc['bytes_sent']} bytes trickled"
            )
    return "\n".join(lines)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=float, default=10.0, help="length of each window (10)")
    p.add_argument(
        "--video-speed",
        type=float,
        default=1.0,
        metavar="FACTOR",
        help="play the video at FACTOR x real time (1 = a 30 fps camera; higher "
        "saturates the loop, so fps shows the cost directly)",
    )
    p.add_argument(
        "--slow-clients",
        type=int,
        default=0,
        metavar="N",
        help="instead: N sockets trickling request heads a byte a second while an "
        "authenticated client polls /api/status (its answer times)",
    )
    p.add_argument("input", nargs="?", metavar="VIDEO", help="default: the synthetic face")


def run(args: argparse.Namespace) -> int:
    video = Path(args.input) if args.input else None
    if args.slow_clients > 0:
        report = run_slow_bench(args.seconds, args.video_speed, args.slow_clients, video)
    else:
        report = run_bench(args.seconds, args.video_speed, video)
    return print_report(report, args.json, format_table)


register_bench(
    Bench(
        "web",
        "the tracking loop's fps, latency and CPU with and without a web console page open",
        add_arguments,
        run,
    )
)
