"""The service end to end: the real `facear run` process on the synthetic face video (played
as a live camera), a pty serial pair with the simulated servo controller, a python-osc
server as the engine, and a NOTIFY_SOCKET listener playing systemd. It is calibrated by
SIGUSR1 and by `facear calibrate` over the control socket, loses the serial port and the
camera and recovers, and ends on SIGTERM with the servos at neutral. The timeline is printed
(and written to $FACEAR_E2E_OUT/service-timeline.json when set)."""

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from helpers import GUARD_S, JAW_YAW_CHANNELS, wait_until
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_server import BlockingOSCUDPServer

from device.core.calibration import Calibration
from device.service.notify import NotifyListener
from hw_sim.serial_sim import ServoControllerSim, VirtualSerialPort

ROOT = Path(__file__).resolve().parent.parent
NEUTRAL = {0: 1000.0, 1: 1500.0}
CONFIG = (
    """
[calibration]
samples = 60
[serial]
failsafe_hold_s = 0.3
failsafe_ease_s = 0.5
reconnect_min_s = 0.1
reconnect_max_s = 0.4
"""
    + JAW_YAW_CHANNELS
    + """[osc]
host = "127.0.0.1"
port = {osc_port}
protocol = "plain"
[service]
calibrate_at_start = "never"
state_dir = "{state}"
control_socket = "{socket}"
camera_reopen_min_s = 0.25
camera_reopen_max_s = 2.0
status_interval_s = 0.5
"""
)


class OscPeer:
    """A python-osc UDP server counting /facear/... messages as they arrive."""

    def __init__(self) -> None:
        self.times: list[float] = []
        d = Dispatcher()
        d.set_default_handler(lambda addr, *a: self.times.append(time.monotonic()))
        self.server = BlockingOSCUDPServer(("127.0.0.1", 0), d)
        self.port = self.server.server_address[1]
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def between(self, a: float, b: float) -> int:
        return sum(a <= t < b for t in self.times)

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


def records(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(x) for x in path.read_text().splitlines() if x.endswith("}")]


def statuses(listener: NotifyListener, after: float = 0.0) -> list[tuple[float, str]]:
    return [(m.t, m.fields["STATUS"]) for m in listener.with_key("STATUS") if m.t >= after]


@pytest.mark.slow
def test_service_end_to_end(calib_test_video, tmp_path):
    video = tmp_path / "camera.mkv"  # our own copy: renaming it away unplugs the camera
    shutil.copy(calib_test_video, video)
    state, sock = tmp_path / "state", tmp_path / "control.sock"
    cal_file = state / "calibration.json"
    port = VirtualSerialPort(tmp_path, "ttyFACEAR0")
    sim = ServoControllerSim(port, "facear").start()
    peer = OscPeer()
    listener = NotifyListener(str(tmp_path / "notify.sock"))
    (tmp_path / "run.toml").write_text(CONFIG.format(osc_port=peer.port, state=state, socket=sock))
    rec, stats, log = tmp_path / "record.jsonl", tmp_path / "stats.json", tmp_path / "run.log"
    env = {**os.environ, "NOTIFY_SOCKET": listener.path, "WATCHDOG_USEC": "1000000"}
    cmd = [
        sys.executable,
        "-m",
        "device",
        "run",
        "--camera",
        str(video),
        "--loop",
        "--config",
        str(tmp_path / "run.toml"),
        "--serial",
        port.path,
        "--record",
        str(rec),
        "--stats",
        str(stats),
    ]
    t: dict[str, float] = {}
    with open(log, "w") as out:
        t["start"] = time.monotonic()
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT)
    try:
        # READY=1 once initialised; WATCHDOG=1 every 0.5 s (half of WATCHDOG_USEC)
        ready = listener.wait_for("READY", "1", timeout=GUARD_S)
        assert ready is not None, log.read_text()
        assert ready.pid == proc.pid
        t["ready"] = ready.t
        assert wait_until(lambda: any(r["face"] for r in records(rec)))
        assert wait_until(lambda: sim.last_targets().get(0, 1000.0) > 1050.0)

        # calibration 1: SIGUSR1
        t["sigusr1"] = time.monotonic()
        proc.send_signal(signal.SIGUSR1)
        assert wait_until(cal_file.exists), log.read_text()[-3000:]
        t["calibration1_saved"] = time.monotonic()
        first = os.stat(cal_file)
        progress = [s for _, s in statuses(listener, t["sigusr1"]) if "calibrating" in s]
        assert any("calibrating 0/60" not in s for s in progress), progress  # n/60 went up
        assert Calibration.load(cal_file).samples == 60

        # calibration 2: `facear calibrate --wait` over the control socket
        t["calibrate_cmd"] = time.monotonic()
        cli = subprocess.run(
            [
                sys.executable,
                "-m",
                "device",
                "calibrate",
                "--socket",
                str(sock),
                "--wait",
                "--timeout",
                "60",
            ],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=90,
        )
        t["calibration2_done"] = time.monotonic()
        assert cli.returncode == 0, cli.stdout + cli.stderr
        assert "calibration take started: 60 samples" in cli.stdout
        assert "calibration complete in" in cli.stdout and str(cal_file) in cli.stdout
        second = os.stat(cal_file)
        assert second.st_ino != first.st_ino  # replaced by rename, not rewritten in place
        status = json.loads(
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "device",
                    "calibrate",
                    "--socket",
                    str(sock),
                    "--status",
                    "--json",
                ],
                cwd=ROOT,
                capture_output=True,
                text=True,
                timeout=30,
            ).stdout
        )
        assert status["calibration"]["takes"] == 2
        assert status["calibration"]["state"] == "calibrated"
        assert oct(os.stat(sock).st_mode & 0o777) == "0o660"

        # the serial port is pulled for 1 s: reconnect; OSC goes on meanwhile
        t["serial_pulled"] = time.monotonic()
        port.unplug()
        t["serial_unplugged"] = time.monotonic()  # unplug() returns once the pty is closed
        time.sleep(1.0)  # at least 1 s; and until the engine got frames meanwhile
        assert wait_until(lambda: peer.between(t["serial_pulled"] + 0.1, time.monotonic()) > 10)
        t["serial_back"] = time.monotonic()
        port.replug()
        assert wait_until(lambda: any(r.t > t["serial_back"] for r in sim.received))
        t["serial_frames_again"] = next(r.t for r in sim.received if r.t > t["serial_back"])
        osc_during = peer.between(t["serial_pulled"] + 0.1, t["serial_back"])
        assert osc_during > 10  # the engine kept getting frames while the servos had none
        assert not any(t["serial_unplugged"] < r.t < t["serial_back"] for r in sim.received)

        # the camera is pulled for 2 s (its file vanishes): failsafe, backoff, tracking again
        assert wait_until(lambda: sim.last_targets().get(0, 1000.0) > 1050.0)
        t["camera_pulled"] = time.monotonic()
        video.rename(video.with_suffix(".unplugged"))
        assert wait_until(lambda: sim.last_targets() == NEUTRAL)
        t["servos_neutral_after_camera_loss"] = time.monotonic()
        lost = [s for _, s in statuses(listener, t["camera_pulled"]) if "camera lost" in s]
        assert lost, statuses(listener, t["camera_pulled"])
        time.sleep(max(0.0, t["camera_pulled"] + 2.0 - time.monotonic()))

        def outage_pings() -> int:  # WATCHDOG=1 while the camera is away: a known wait
            return sum(m.t > t["camera_pulled"] for m in listener.with_key("WATCHDOG", "1"))

        assert wait_until(lambda: outage_pings() >= 3)  # counted, not timed: load spaces them
        t["camera_back"] = time.monotonic()
        video.with_suffix(".unplugged").rename(video)

        def tracking_again():
            return [r for r in records(rec) if r["out"] > t["camera_back"] and r["face"]]

        assert wait_until(tracking_again), log.read_text()[-3000:]
        t["camera_tracking_again"] = tracking_again()[0]["out"]
        assert wait_until(
            lambda: any(
                r.t > t["camera_tracking_again"] and r.targets != NEUTRAL for r in sim.received
            )
        )
        dogs = [m.t for m in listener.with_key("WATCHDOG", "1")]
        in_outage = [d for d in dogs if t["camera_pulled"] < d < t["camera_back"]]
        assert len(in_outage) >= 3  # a camera in its re-open backoff is a known wait

        # SIGTERM: neutral pose, STOPPING=1, exit (its time is printed: see the end)
        time.sleep(0.5)
        t["sigterm"] = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        proc.wait(GUARD_S)
        t["exited"] = time.monotonic()
    finally:
        if proc.poll() is None:
            proc.kill()
        sim.stop()
        peer.close()
        listener.close()
        port.close()
    output = log.read_text()
    assert proc.returncode == 0, output
    assert listener.wait_for("STOPPING", "1", timeout=GUARD_S, after=t["sigterm"]) is not None
    assert sim.last_targets() == NEUTRAL
    first_neutral = next(r.t for r in sim.received if r.t > t["sigterm"] and r.targets == NEUTRAL)
    report = json.loads(stats.read_text())
    assert report["reason"] == "SIGTERM"
    assert report["run"]["camera_lost"] == 1 and report["run"]["camera_reopens"] == 1
    serial = next(v for k, v in report["outputs"].items() if k.startswith("serial"))
    assert serial["reconnects"] == 1
    assert report["service"]["calibration"]["takes"] == 2
    assert "re-open failed" in output and "next try in 0.5 s" in output  # the backoff doubles
    dogs = [m.t for m in listener.with_key("WATCHDOG", "1") if m.t > t["ready"]]
    gaps = [b - a for a, b in zip(dogs, dogs[1:], strict=False)]

    timeline = {
        "ready_s": t["ready"] - t["start"],
        "watchdog": {
            "pings": len(dogs),
            "interval_s_median": sorted(gaps)[len(gaps) // 2],
            "interval_s_max": max(gaps),
        },
        "calibration_sigusr1_s": t["calibration1_saved"] - t["sigusr1"],
        "calibration_control_s": t["calibration2_done"] - t["calibrate_cmd"],
        "serial_outage_s": t["serial_back"] - t["serial_pulled"],
        "serial_recovery_s": t["serial_frames_again"] - t["serial_back"],
        "osc_messages_during_serial_outage": osc_during,
        "camera_outage_s": t["camera_back"] - t["camera_pulled"],
        "servos_neutral_after_camera_loss_s": t["servos_neutral_after_camera_loss"]
        - t["camera_pulled"],
        "camera_recovery_s": t["camera_tracking_again"] - t["camera_back"],
        "sigterm_to_neutral_s": first_neutral - t["sigterm"],
        "sigterm_to_exit_s": t["exited"] - t["sigterm"],
        "watchdog_pings_during_camera_outage": len(in_outage),
    }
    timeline = json.loads(json.dumps(timeline), parse_float=lambda x: round(float(x), 3))
    print("\nSERVICE E2E " + json.dumps(timeline))
    if os.environ.get("FACEAR_E2E_OUT"):
        out = Path(os.environ["FACEAR_E2E_OUT"])
        out.mkdir(parents=True, exist_ok=True)
        (out / "service-timeline.json").write_text(json.dumps(timeline, indent=2))
    # the service's stop bounds (neutral within 1 s, exit within 2 s) are printed above, not
    # asserted: a loaded machine stretches any wall time. What decides: neutral was reached
    # on the way out (above), by a ramp of the planned frames (tests/test_serial_output.py's
    # test_shutdown_reaches_neutral_within_the_bound), and the exit was clean (rc 0).
