"""Faults the service recovers from, each with real parts: the synthetic face video as a live
camera, the real pipeline, a pty serial pair with the simulated servo controller, real UDP
sockets, a NOTIFY_SOCKET listener, and for SIGHUP the real `facear run` process.

Camera and serial loss, SIGUSR1, the control socket and SIGTERM run end to end in
tests/test_service_e2e.py; here: a hung loop vs. a camera in backoff (watchdog), face lost,
OSC unreachable, SIGHUP reload, a bad saved calibration, a camera missing at start, rendering,
and config errors."""

import functools
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from helpers import GUARD_S, wait_until

from device.cli import main as cli
from device.cli.cmd_run import camera_opener
from device.outputs.wire import FLAG_FACE, FLAG_FAILSAFE
from device.service import config
from device.service.notify import Notifier, NotifyListener
from device.service.service import Service
from device.service.status import status_line
from device.tracking.sources import VideoFile
from device.tracking.video_camera import VideoCamera
from hw_sim.serial_sim import ServoControllerSim, VirtualSerialPort

ROOT = Path(__file__).resolve().parent.parent
CHANNELS = """
[[serial.channels]]
channel = 0
source = "jawOpen"
min_us = 1000
max_us = 2000
[[serial.channels]]
channel = 1
source = "yaw"
min_us = 1200
max_us = 1800
"""


class Running:
    """A Service on a background thread (signals stay with pytest)."""

    def __init__(self, service: Service) -> None:
        self.service = service
        self.reason: str | None = None
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        try:
            self.reason = self.service.run(handle_signals=False)
        except BaseException as e:  # noqa: BLE001 - reported by the test
            self.error = e

    def ready(self, timeout: float = GUARD_S) -> None:
        assert wait_until(lambda: self.service.state == "running" or self.error, timeout)
        assert self.error is None, self.error

    def stop(self) -> str:
        self.service.request_stop("test")
        self.thread.join(GUARD_S)
        assert not self.thread.is_alive()
        if self.error:
            raise self.error
        return self.reason or ""


def make_service(cfg_text: str, opener, listener=None, watchdog_usec=None, **kw) -> Service:
    cfg = config.validate(__import__("tomllib").loads(cfg_text), "test config")
    env = {}
    if listener is not None:
        env = {"NOTIFY_SOCKET": listener.path}
        if watchdog_usec:
            env["WATCHDOG_USEC"] = str(watchdog_usec)
    return Service(cfg, lambda c: opener, notifier=Notifier.from_env(env), environ={}, **kw)


GAP_AT = 32  # calib-test's frame 31 opens the jaw fully


@pytest.fixture(scope="module")
def face_gap_video(calib_test_video, tmp_path_factory) -> Path:
    """1 s of the synthetic face, ending with its jaw wide open, 6 s of an empty grey frame,
    then 5 s of the face again (the tracker keeps following the last face for a while after
    it is gone). The pose the servos hold and ease from is the open jaw: the head itself
    rests where the calibration puts its rotation channel's centre."""
    path = tmp_path_factory.mktemp("gap") / "face-gap-face.mkv"
    src = VideoFile(calib_test_video)
    frames = [f.gray for _, f in zip(range(180), src.frames(), strict=False)]
    src.close()
    h, w = frames[0].shape
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 30.0, (w, h))
    blank = np.full((h, w), 128, np.uint8)
    for g in frames[:GAP_AT] + [blank] * 180 + frames[GAP_AT:]:
        out.write(cv2.cvtColor(g, cv2.COLOR_GRAY2BGR))
    out.release()
    return path


# ---------------------------------------------------------------- watchdog


def test_watchdog_goes_on_through_camera_backoff_and_stops_for_a_hung_loop(
    calib_test_video, tmp_path
):
    """WATCHDOG=1 goes on while the camera is lost (a known wait) well past stall_s, stops
    once the processing thread hangs (after its STATUS= says STALLED), and resumes when it is
    back. Decided by what arrived and in which order (the pings and the STATUS= come from one
    thread, one socket), not by how far apart they came: load only spaces them out."""
    listener = NotifyListener(str(tmp_path / "notify.sock"))
    unplugged = threading.Event()

    def opener():
        if unplugged.is_set():
            raise OSError("camera unplugged (simulated)")
        return VideoCamera(calib_test_video, loop=True)

    hang, hung = threading.Event(), threading.Event()

    def maybe_hang(frame, result, sample):
        if hang.is_set():
            hung.set()
            while hang.is_set():
                time.sleep(0.05)  # the processing thread is stuck in here

    cfg = """
[camera]
timeout_s = 0.5
[service]
stall_s = 1.5
camera_reopen_min_s = 0.2
camera_reopen_max_s = 0.4
status_interval_s = 0.3
"""
    service = make_service(cfg, opener, listener, watchdog_usec=600_000)
    service.frame_hooks.append(maybe_hang)
    run = Running(service)
    try:
        run.ready()
        ready = listener.wait_for("READY", "1", timeout=GUARD_S)
        assert ready
        # starting (models load, holding the GIL) ran under a longer watchdog, then back
        # (the restore is sent just after READY=1: it may still be on its way)
        assert wait_until(lambda: len(list(listener.with_key("WATCHDOG_USEC"))) >= 2)
        overrides = list(listener.with_key("WATCHDOG_USEC"))
        assert overrides[0].fields["WATCHDOG_USEC"] == "180000000" and overrides[0].t < ready.t
        assert overrides[1].fields["WATCHDOG_USEC"] == "600000" and overrides[1].t >= ready.t

        # the camera goes away: a known wait, WATCHDOG=1 goes on past twice stall_s (the
        # ping interval itself: tests/test_notify.py)
        unplugged.set()
        service.loop.replace_camera(opener)
        t0 = time.monotonic()
        assert wait_until(lambda: service.loop.camera_state == "lost")
        assert wait_until(lambda: sum(m.t > t0 + 3.0 for m in listener.with_key("WATCHDOG")) >= 3)
        assert service.loop.camera_state == "lost"
        unplugged.clear()
        assert wait_until(lambda: service.loop.camera_state == "streaming")

        # the processing thread hangs: after stall_s, no more WATCHDOG=1 (systemd kills us)
        hang.set()
        assert hung.wait(GUARD_S)
        t_hang = time.monotonic()

        def stalled_at() -> int | None:  # the index of the first STATUS= saying STALLED
            return next(
                (
                    i
                    for i, m in enumerate(listener.messages)
                    if m.t > t_hang and "STALLED" in m.fields.get("STATUS", "")
                ),
                None,
            )

        assert wait_until(lambda: stalled_at() is not None)
        stalled = stalled_at()
        time.sleep(1.5)  # several ping intervals (0.3 s): a lower bound, load only adds
        assert service.snapshot().health.startswith("process thread stalled")
        assert [m for m in listener.messages[stalled:] if "WATCHDOG" in m.fields] == []
        # and not before stall_s: pings went on for a while after the hang began
        assert any(m.t > t_hang for m in listener.messages[:stalled] if "WATCHDOG" in m.fields)
        hang.clear()  # it comes back: pings resume
        t_back = time.monotonic()
        assert listener.wait_for("WATCHDOG", "1", timeout=GUARD_S, after=t_back) is not None
    finally:
        hang.clear()
        run.stop()
        listener.close()
    assert listener.with_key("STOPPING", "1")


# ---------------------------------------------------------------- face lost


def test_face_lost_holds_then_eases_to_neutral_then_tracks_again(face_gap_video, tmp_path):
    """The face goes for 6 s: the servos hold the last pose (no flag), then ease to neutral
    (FAILSAFE flag, a ramp), stay there, and follow the face again when it is back. Read
    from the frames the controller got, in their order and by their flags, so load (which
    only thins the frames out) cannot fail it; the hold's length is checked as a lower
    bound on the controller's arrival times (the easing began no sooner than hold_s). No
    calibration take: on a slow machine it could outlast the face's first second."""
    port = VirtualSerialPort(tmp_path, "ttyS")
    sim = ServoControllerSim(port, "facear").start()
    hold_s = 0.5
    cfg = f"""
[serial]
port = "{port.path}"
failsafe_hold_s = {hold_s}
failsafe_ease_s = 1.0
{CHANNELS}
[service]
calibrate_at_start = "never"
"""
    service = make_service(cfg, lambda: VideoCamera(face_gap_video))
    run = Running(service)
    try:
        run.ready()
        assert wait_until(lambda: run.thread.is_alive() is False)  # the video ends
    finally:
        run.stop()
        sim.stop()
        port.close()
    assert run.reason == "camera ended"
    frames = sim.received
    neutral = {0: 1000.0, 1: 1500.0}
    # the grey stretch: the longest time between two frames that say FACE
    with_face = [i for i, r in enumerate(frames) if r.info["flags"] & FLAG_FACE]
    gap = int(np.argmax(np.diff([frames[i].t for i in with_face])))
    last_face, back = with_face[gap], with_face[gap + 1]
    lost = frames[last_face + 1 : back]
    assert any(r.targets[0] > 1050 for r in frames[:last_face]), "the jaw moved with a face"
    eased = [r.info["flags"] & FLAG_FAILSAFE != 0 for r in lost]
    assert True in eased, "it eased to neutral"
    first_eased = eased.index(True)
    held, easing = lost[:first_eased], lost[first_eased:]
    assert all(eased[first_eased:]), "and stayed in failsafe until the face came back"
    # hold: the last pose, unchanged, for at least hold_s from the frame that first sent it
    pose = frames[last_face].targets
    assert held and all(r.targets == pose for r in held)
    pose_from = last_face
    while pose_from > 0 and frames[pose_from - 1].targets == pose:
        pose_from -= 1
    assert easing[0].t - frames[pose_from].t >= hold_s - 0.2  # 0.2: the reader may be late
    # then a ramp (monotonic, through intermediate values) that ends and stays at neutral
    jaw, yaw = [r.targets[0] for r in easing], [r.targets[1] for r in easing]
    assert len(set(jaw)) > 3 or len(set(yaw)) > 3, "a ramp, not a jump"
    for values in (jaw, yaw):
        assert values == sorted(values) or values == sorted(values, reverse=True)
    assert easing[-1].targets == neutral
    assert any(r.targets != neutral for r in frames[back:]), "it follows the face again"


# ---------------------------------------------------------------- OSC unreachable


def keeps_going_with_osc_failing(name: str, cfg: str, video: Path, sim: ServoControllerSim) -> None:
    """Run the service for 8 windows of 10 processed frames (about 3 s of the 30 fps video):
    in each, the servos got frames and the OSC output kept trying."""
    service = make_service(cfg, lambda: VideoCamera(video, loop=True))
    run = Running(service)
    try:
        run.ready()
        loop = service.loop
        assert loop is not None
        osc = next(o for o in loop.outputs if o.name.startswith("vmc"))

        def tries() -> int:  # datagrams the OSC output sent or failed to send
            st = osc.stats()
            return int(st["sent"] + st["write_errors"])

        def processed_past(count: int) -> bool:
            return loop.stats.processed > count

        for window in range(8):
            processed, serial, osc_tries = loop.stats.processed, len(sim.received), tries()
            assert wait_until(functools.partial(processed_past, processed + 9)), name
            assert len(sim.received) > serial, (name, window)  # the servos were fed
            assert tries() > osc_tries, (name, window)  # and OSC kept trying meanwhile
        assert tries() > 100, name  # every frame: ~60 blendshapes, one datagram each
    finally:
        run.stop()


def test_osc_to_nobody_does_not_stall_the_pipeline_or_the_servos(calib_test_video, tmp_path):
    """OSC to a closed port (every datagram draws an error) or to a peer that never reads:
    while the OSC output keeps failing, the pipeline keeps processing and the serial writer
    keeps writing. Checked as counts in windows of the pipeline's own progress (in each,
    the serial frames grew too), not as gaps in wall time, which load stretches."""
    closed = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    closed.bind(("127.0.0.1", 0))
    dead_port = closed.getsockname()[1]
    closed.close()  # nothing listens there: every datagram draws an ICMP port unreachable
    deaf = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    deaf.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    deaf.bind(("127.0.0.1", 0))  # and a peer that never reads: its queue is full at once
    port = VirtualSerialPort(tmp_path, "ttyS")
    sim = ServoControllerSim(port, "facear").start()
    for name, osc_port in (("closed port", dead_port), ("deaf peer", deaf.getsockname()[1])):
        cfg = f"""
[serial]
port = "{port.path}"
{CHANNELS}
[osc]
host = "127.0.0.1"
port = {osc_port}
protocol = "vmc"
bundle = false
"""
        keeps_going_with_osc_failing(name, cfg, calib_test_video, sim)
    deaf.close()
    sim.stop()
    port.close()


# ---------------------------------------------------------------- SIGHUP


def reload_config(osc_port: int, serial: str, extra: str = "") -> str:
    return f"""
[serial]
port = "{serial}"
{CHANNELS}
[osc]
host = "127.0.0.1"
port = {osc_port}
protocol = "plain"
{extra}
"""


class Peer:
    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.times: list[float] = []
        self._stop = threading.Event()
        threading.Thread(target=self._run, daemon=True).start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.sock.recv(65536)
            except (TimeoutError, OSError):
                continue
            self.times.append(time.monotonic())

    def after(self, t: float) -> int:
        return sum(x > t for x in self.times)

    def close(self) -> None:
        self._stop.set()
        self.sock.close()


@pytest.mark.slow
def test_sighup_reloads_and_a_bad_config_is_rejected(calib_test_video, tmp_path):
    a, b = Peer(), Peer()
    port = VirtualSerialPort(tmp_path, "ttyS")
    sim = ServoControllerSim(port, "facear").start()
    listener = NotifyListener(str(tmp_path / "notify.sock"))
    conf = tmp_path / "config.toml"
    conf.write_text(reload_config(a.port, port.path))
    log = tmp_path / "run.log"
    env = {**os.environ, "NOTIFY_SOCKET": listener.path}
    with open(log, "w") as out:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "device",
                "run",
                "--camera",
                str(calib_test_video),
                "--loop",
                "--config",
                str(conf),
            ],
            cwd=ROOT,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    try:
        assert listener.wait_for("READY", "1", timeout=GUARD_S), log.read_text()
        assert wait_until(lambda: a.after(0) > 20)
        # a good new config: the engine moved to another port
        conf.write_text(reload_config(b.port, port.path))
        t1 = time.monotonic()
        proc.send_signal(signal.SIGHUP)
        assert listener.wait_for("RELOADING", "1", timeout=GUARD_S, after=t1)
        assert listener.wait_for("READY", "1", timeout=GUARD_S, after=t1)
        assert wait_until(lambda: b.after(t1) > 20)
        time.sleep(0.3)
        quiet_from = time.monotonic()
        time.sleep(0.5)
        assert a.after(quiet_from) == 0  # the old target gets nothing any more
        # [serial] did not change: its output was kept (the log names only osc, below) and
        # the servo stream goes on (counted, not timed)
        frames = len(sim.received)
        assert wait_until(lambda: len(sim.received) > frames + 10)
        # a bad config: rejected, naming the key; the running one (port b) is kept
        conf.write_text(reload_config(a.port, port.path, "[service]\nstall_s = -1\n"))
        t2 = time.monotonic()
        proc.send_signal(signal.SIGHUP)
        assert listener.wait_for("READY", "1", timeout=GUARD_S, after=t2)
        assert wait_until(lambda: "reload rejected" in log.read_text())
        status = [m.fields["STATUS"] for m in listener.with_key("STATUS") if m.t > t2]
        assert any("reload rejected" in s for s in status), status
        time.sleep(1.0)
        assert b.after(t2 + 0.5) > 5 and a.after(t2) == 0
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        proc.wait(GUARD_S)
    finally:
        if proc.poll() is None:
            proc.kill()
        for x in (a, b, listener):
            x.close()
        sim.stop()
        port.close()
    text = log.read_text()
    assert proc.returncode == 0, text
    reloaded = next(line for line in text.splitlines() if "config reloaded from" in line)
    assert reloaded.endswith("changed osc"), reloaded  # not serial: its output was kept
    assert "service.stall_s = -1.0 is not accepted" in text
    assert "keeping the running config" in text


# ---------------------------------------------------------------- start-up


def test_a_corrupt_saved_calibration_is_reported_and_the_service_runs(calib_test_video, tmp_path):
    (tmp_path / "calibration.json").write_text('{"kind": "facear-calibration", "schema": 1, "sh')
    cfg = f'[service]\nstate_dir = "{tmp_path}"\ncalibrate_at_start = "never"\n'
    service = make_service(cfg, lambda: VideoCamera(calib_test_video, loop=True))
    run = Running(service)
    try:
        run.ready()
        assert wait_until(lambda: service.loop.stats.faces > 5)
        snap = service.snapshot()
    finally:
        run.stop()
    cal = snap.to_json()["calibration"]
    assert cal["state"] == "defaults" and "corrupt or truncated" in cal["error"]
    assert "bad saved file" in status_line(snap)


def test_a_missing_v4l2_camera_is_waited_for_or_an_error(tmp_path, capsys):
    cfg = config.validate({"camera": {"device": "/dev/video-none"}}, "test")
    opener = camera_opener("/dev/video-none", cfg)
    service = Service(cfg, lambda c: opener, environ={})
    run = Running(service)
    try:
        run.ready()  # READY with the re-open loop running
        assert wait_until(
            lambda: service.loop.stats.camera_lost == 0 and service.loop.camera_state == "lost"
        )
        assert "no such device" in service.snapshot().camera.error
    finally:
        run.stop()
    (tmp_path / "c.toml").write_text("[service]\nwait_for_camera = false\n")
    rc = cli.main(["run", "--camera", "/dev/video-none", "--config", str(tmp_path / "c.toml")])
    assert rc == 2 and "/dev/video-none: no such device" in capsys.readouterr().err


def test_config_errors_exit_78_naming_the_key(tmp_path, capsys):
    for text, key in (
        ('[service]\ncalibrate_at_start = "sometimes"\n', "service.calibrate_at_start"),
        ('[triggers]\nevdev_key = "KEY_NOPE"\n', "triggers.evdev_key"),
        ('[triggers]\ngpio_chip = "gpiochip0"\n', "triggers.gpio_line"),
        ('[service]\ncalibration_file = "../x.json"\n', "service.calibration_file"),
    ):
        (tmp_path / "c.toml").write_text(text)
        rc = cli.main(["run", "--camera", str(tmp_path), "--config", str(tmp_path / "c.toml")])
        err = capsys.readouterr().err
        assert rc == 78 and key in err and "expected" in err, err


class RenderRecorder:
    """Wraps the render loop's renderer (in the service's process, whether it draws there or
    in its child process) to keep every (weights, frame) it renders."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        from headless_render.loop import RenderLoop

        self.frames: list[tuple[dict[str, float], np.ndarray]] = []
        make = RenderLoop._make_renderer

        def recording(loop: RenderLoop):
            renderer = make(loop)
            render = renderer.render

            def record(weights, rotation=(0.0, 0.0, 0.0)):
                img = render(weights, rotation)
                self.frames.append((dict(weights), img))
                return img

            renderer.render = record
            return renderer

        monkeypatch.setattr(RenderLoop, "_make_renderer", recording)

    def where(self, pred) -> list[np.ndarray]:
        return [img for w, img in list(self.frames) if pred(w)]


def _neutral(w: dict[str, float]) -> bool:
    return max(w.values(), default=0.0) < 0.1


def _jaw_open(w: dict[str, float]) -> bool:
    return w.get("jawOpen", 0.0) > 0.6


def test_the_service_renders_into_its_sinks(calib_test_video, tmp_path, monkeypatch):
    """The file sink gets the rendered face (not a blank frame), and the face follows the
    tracker: a jawOpen frame differs from a neutral one in the mouth."""
    out = tmp_path / "face.png"
    cfg = f"""
[render]
sinks = ["file"]
file = "{out}"
size = "160x120"
fps = 10.0
"""
    rec = RenderRecorder(monkeypatch)
    service = make_service(cfg, lambda: VideoCamera(calib_test_video, loop=True))
    run = Running(service)
    try:
        run.ready()
        assert wait_until(out.exists), service.parts.render_error
        assert wait_until(lambda: service.parts.render.stats()["rendered"] > 3)
        # the video's calibration take opens the jaw about 2 s in
        assert wait_until(lambda: rec.where(_jaw_open)), rec.frames[-1][0]
    finally:
        run.stop()
    png = cv2.imread(str(out))[:, :, ::-1]
    assert png.shape == (120, 160, 3)
    assert any(np.array_equal(png, img) for _, img in rec.frames), "the sink's frame is rendered"
    # the face: its middle differs from the background at the frame's edge on the same rows
    img = png.astype(int)
    background = img[:, :8].mean(axis=1, keepdims=True)
    face = np.abs(img[20:100, 60:100] - background[20:100]).mean()
    edge = np.abs(img[:, -8:] - background).mean()
    print(f"\nface vs background {face:.1f}, far edge vs background {edge:.1f}")
    assert face > 40 and edge < 5, (face, edge)
    # the mouth opens with jawOpen: rows 62..95, columns 62..98 hold the mouth and chin at
    # 160x120 (the head pitches a little between the two, so no pixel-exact comparison);
    # the open mouth is dark inside, the closed one is skin and lips
    neutral = rec.where(_neutral)[-1].astype(int)
    jaw = rec.where(_jaw_open)[-1].astype(int)
    mouth = np.abs(jaw - neutral)[62:95, 62:98].mean()
    dark = [int((f[62:95, 62:98].max(axis=2) < 90).sum()) for f in (neutral, jaw)]
    print(f"jawOpen vs neutral in the mouth: mean |diff| {mouth:.1f}, dark pixels {dark}")
    assert mouth > 15 and dark[0] <= 5 and dark[1] >= 50, (mouth, dark)


def test_default_config_lists_the_service_sections():
    text = config.default_toml()
    assert "[service]" in text and "[triggers]" in text
    assert config.validate(__import__("tomllib").loads(text), "default").service.stall_s == 10
    assert config.load(ROOT / "systemd" / "config.toml").service.calibrate_at_start == "never"
