"""`facear run` end to end: the synthetic face video played as a live camera, the pipeline,
the simulated servo controller on a pty and a python-osc VMC peer on 127.0.0.1; plus the
file camera, SIGTERM handling and camera loss."""

import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from helpers import GUARD_S, JAW_YAW_CHANNELS, wait_until
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_server import BlockingOSCUDPServer

from device.cli import main as cli
from device.core.frame import CameraLost
from device.service import config
from device.service.config import pipeline_for
from device.service.loop import RunLoop
from device.tracking.pipeline import track_frames
from device.tracking.sources import VideoFile
from device.tracking.video_camera import VideoCamera
from hw_sim.serial_sim import ServoControllerSim, VirtualSerialPort

ROOT = Path(__file__).resolve().parent.parent
JAW_CONFIG = "\n[serial]\nfailsafe_hold_s = 0.5\n" + JAW_YAW_CHANNELS


# ---------------------------------------------------------------- the file camera


@pytest.fixture(scope="module")
def tiny_video(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cam") / "tiny.mkv"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 20.0, (32, 24))
    for i in range(10):
        w.write(np.full((24, 32, 3), i * 20, np.uint8))
    w.release()
    return path


def test_video_camera_paces_in_real_time(tiny_video):
    cam = VideoCamera(tiny_video)
    got = []
    for f in cam.frames():
        got.append((f.seq, f.timestamp, time.monotonic(), int(f.gray[0, 0])))
    assert [g[0] for g in got] == list(range(10)) and got[3][3] == 60
    ts = np.array([g[1] for g in got])
    assert np.diff(ts) == pytest.approx(np.full(9, 0.05), abs=1e-6)  # the video's own rate
    assert all(arrived >= stamp for _, stamp, arrived, _ in got)  # never before its time
    # stamps are on the monotonic clock (time.time() is decades away); 60 s: a slow machine
    assert abs(ts[0] - got[0][2]) < 60.0


def test_video_camera_loops_as_fast_as_possible_with_continuing_stamps(tiny_video):
    cam = VideoCamera(tiny_video, realtime=False, loop=True)
    frames = list(itertools.islice(cam.frames(), 25))
    cam.close()
    assert [f.seq for f in frames] == list(range(25))
    assert np.diff([f.timestamp for f in frames]) == pytest.approx(np.full(24, 0.05))
    assert cam.loops == 2


def test_video_camera_fails_on_demand(tiny_video):
    cam = VideoCamera(tiny_video, fail_at=0.2)
    seen = []
    with pytest.raises(CameraLost, match="0.2 s"):
        for f in cam.frames():
            seen.append(f.seq)
    assert seen == [0, 1, 2, 3]
    cam = VideoCamera(tiny_video, loop=True)
    threading.Timer(0.2, cam.lose).start()
    with pytest.raises(CameraLost, match="unplug"):
        for _ in cam.frames():
            pass
    cam = VideoCamera(tiny_video, loop=True)
    threading.Timer(0.2, cam.close).start()
    assert len(list(cam.frames())) < 10  # close() ends the stream without an error


# ---------------------------------------------------------------- CLI errors


def test_run_flag_errors_name_the_flag(tmp_path, capsys):
    assert cli.main(["run", "--camera", str(tmp_path / "none.mkv")]) == 2
    assert "--camera" in capsys.readouterr().err
    assert cli.main(["run", "--camera", str(tmp_path), "--osc", "host:notaport"]) == 78
    assert "--osc" in capsys.readouterr().err
    (tmp_path / "c.toml").write_text("[serial]\nport = 5\n")
    assert cli.main(["run", "--camera", "x", "--config", str(tmp_path / "c.toml")]) == 78
    assert "serial.port" in capsys.readouterr().err


# ---------------------------------------------------------------- helpers for the live runs


class VmcPeer:
    def __init__(self) -> None:
        self.vals: list[tuple[float, str, float]] = []
        self.applies = 0
        self.heads = 0
        d = Dispatcher()
        d.map("/VMC/Ext/Blend/Val", self._val)
        d.map("/VMC/Ext/Blend/Apply", self._apply)
        d.map("/VMC/Ext/Bone/Pos", self._bone)
        self.server = BlockingOSCUDPServer(("127.0.0.1", 0), d)
        self.port = self.server.server_address[1]
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def _val(self, _addr, name, value):
        self.vals.append((time.monotonic(), name, value))

    def _apply(self, _addr):
        self.applies += 1

    def _bone(self, _addr, *args):
        self.heads += args[0] == "Head"

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


def facear_run(*args: str, log: Path) -> subprocess.Popen:
    """`facear run` in a child process, its output to `log` (a pipe could fill and stall it)."""
    cmd = [sys.executable, "-m", "device", "run", *args]
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, text=True)
    proc.log = log  # type: ignore[attr-defined]
    return proc


def finish(proc: subprocess.Popen, timeout: float) -> str:
    proc.wait(timeout)
    return proc.log.read_text()  # type: ignore[attr-defined]


def started(proc: subprocess.Popen, rec_path: Path, timeout: float = GUARD_S) -> None:
    """Wait for the first processed frame (model loading can be slow on a busy machine)."""
    wait_until(lambda: read_records(rec_path) or proc.poll() is not None, timeout=timeout)
    if proc.poll() is not None:
        pytest.fail(f"facear run exited with {proc.returncode}:\n{finish(proc, 1)}")
    assert read_records(rec_path), f"no frame processed within {timeout:g} s"


def read_records(path: Path) -> list[dict]:
    if not path.exists():
        return []
    lines = path.read_text().splitlines()
    return [json.loads(line) for line in lines if line.endswith("}")]


def follow_score(records, truth, traj, frames_range):
    """Pearson between the jaw servo's simulated position and the video's true jawOpen,
    after shifting the servo by the lag (0..1 s) that fits best. Truth is placed on the wall
    clock through the camera's own frame timestamps (the run's --record)."""
    jaw = np.array([f["amounts"].get("jawOpen", 0.0) for f in truth["frames"]])
    seq = np.array([r["frame"] for r in records], float)
    ts = np.array([r["ts"] for r in records])
    t, _, pos = traj
    a, b = frames_range
    grid = np.arange(np.interp(a, seq, ts), np.interp(b - 1, seq, ts), 0.01)
    true_at = jaw[np.clip(np.floor(np.interp(grid, ts, seq)).astype(int), 0, len(jaw) - 1)]
    best = (0.0, -1.0)
    for lag in np.arange(0.0, 1.0, 0.01):
        r = float(np.corrcoef(np.interp(grid + lag, t, pos), true_at)[0, 1])
        if r > best[1]:
            best = (float(lag), r)
    return best, grid


@pytest.fixture(scope="module")
def calibration_file(calib_test_video, calib_test_truth, tmp_path_factory) -> Path:
    """The video's calibration take, as `facear track --calibrate-frames N` would make it."""
    n = calib_test_truth["takes"]["calibration"][1]
    cfg = config.load(None)
    pipeline = pipeline_for(cfg)
    video = VideoFile(calib_test_video)
    for _ in track_frames(pipeline, itertools.islice(video.frames(), n), calibrate_frames=n):
        pass
    video.close()
    path = tmp_path_factory.mktemp("cal") / "calibration.json"
    pipeline.calibration.save(path)
    return path


# ---------------------------------------------------------------- the end-to-end run


@pytest.mark.slow
def test_run_drives_servos_and_vmc_from_the_synthetic_face(
    calib_test_video, calib_test_truth, calibration_file, tmp_path
):
    port = VirtualSerialPort(tmp_path, "ttyFACEAR0")
    sim = ServoControllerSim(port, "facear").start()
    peer = VmcPeer()
    (tmp_path / "run.toml").write_text(JAW_CONFIG)
    stats_path, rec_path = tmp_path / "stats.json", tmp_path / "record.jsonl"
    video_s = len(calib_test_truth["frames"]) / calib_test_truth["fps"]
    proc = facear_run(
        "--camera",
        str(calib_test_video),
        "--duration",
        f"{2 * video_s + 20:.0f}",
        "--calibration",
        str(calibration_file),
        "--config",
        str(tmp_path / "run.toml"),
        "--serial",
        port.path,
        "--serial-protocol",
        "facear",
        "--osc",
        f"127.0.0.1:{peer.port}",
        "--osc-protocol",
        "vmc",
        "--stats",
        str(stats_path),
        "--record",
        str(rec_path),
        log=tmp_path / "run.log",
    )
    try:
        # mid-run, during the calibration part of the video: the controller goes away for 1 s
        started(proc, rec_path)
        assert wait_until(lambda: read_records(rec_path)[-1]["frame"] >= 90)
        port.unplug()
        unplug_at = time.monotonic()  # unplug() returns once the pty is closed
        time.sleep(1.0)
        replug_at = time.monotonic()
        port.replug()
        output = finish(proc, timeout=2 * video_s + 60)
    finally:
        if proc.poll() is None:
            proc.kill()
        sim.stop()
        peer.close()
        port.close()
    assert proc.returncode == 0, output
    report = json.loads(stats_path.read_text())
    records = read_records(rec_path)
    serial_stats = next(v for k, v in report["outputs"].items() if k.startswith("serial"))
    vmc_stats = next(v for k, v in report["outputs"].items() if k.startswith("vmc"))

    # the whole video was played and tracked
    assert report["reason"] == "camera ended"
    # the closing line counts the frames the camera skipped as late among the dropped ones
    by_camera = report["camera"]["skipped"]
    dropped = by_camera + report["run"]["dropped"]
    summary = next(line for line in output.splitlines() if line.startswith("run: "))
    assert f"{dropped} dropped ({by_camera} by the camera, " in summary, summary
    assert (
        report["run"]["faces"] == report["run"]["processed"] > 0.5 * len(calib_test_truth["frames"])
    )
    # the port's close and reopen was survived
    assert serial_stats["write_errors"] >= 1 and serial_stats["reconnects"] == 1
    assert serial_stats["dropped"] > 0 and port.plugs == 2
    after = [r for r in sim.received if r.t > replug_at]
    assert len(after) > 100
    # nothing written while unplugged (the sim stamps bytes while it holds the pty, so bytes
    # read before the unplug are never stamped after it)
    assert not any(unplug_at < r.t < replug_at for r in sim.received)
    assert sim.stats.crc_errors == 0 and sim.stats.skipped_bytes == 0
    assert sim.last_targets()[0] == 1000.0  # neutral after the run

    # the jaw servo follows the video's true jaw-open amount (the test take, after the replug)
    traj = sim.trajectory(0)
    (lag, r), grid = follow_score(
        records, calib_test_truth, traj, calib_test_truth["takes"]["test"]
    )
    assert grid[0] > replug_at
    # VMC reached the peer: blendshapes, Apply and the head bone, jawOpen within [0, 1]
    jaw_vmc = [v for _, n, v in peer.vals if n == "jawOpen"]
    assert len(jaw_vmc) > 0.5 * len(records) and all(0.0 <= v <= 1.0 for v in jaw_vmc)
    assert peer.applies >= len(jaw_vmc) and peer.heads >= len(jaw_vmc) - 1

    whole = np.arange(records[0]["ts"], records[-1]["ts"], 0.01)
    truth_us = 1000 + 1000 * _truth_on(whole, records, calib_test_truth)
    plot = sim.plot(
        tmp_path / "servo.png",
        channels=[0, 1],
        labels={0: "jawOpen", 1: "yaw"},
        overlays={0: (whole, truth_us)},
        title="facear run on the synthetic face: jaw servo vs true jawOpen (x1000 us)",
    )
    # end-to-end latency: the service's own (capture stamp to bytes written) against the
    # servo simulator's receive time minus the same frames' capture stamps
    serial_name = next(k for k in report["outputs"] if k.startswith("serial"))
    service_lat = report["latency_ms"][serial_name]
    sim_lat = independent_latency(records, sim.received, outage=(unplug_at, replug_at))
    assert len(sim_lat) > 100 and service_lat["frames"] > 100
    assert service_lat["p50_ms"] <= service_lat["p95_ms"] <= service_lat["p99_ms"]
    sim_p = {f"p{q}_ms": round(float(np.percentile(sim_lat, q)), 2) for q in (50, 95, 99)}
    vmc_lat = report["latency_ms"][next(k for k in report["outputs"] if k.startswith("vmc"))]
    rows = [
        f"{k[:-3]:<6} {service_lat[k]:>8.1f} {sim_p[k]:>10.1f} {vmc_lat[k]:>10.1f}" for k in sim_p
    ]
    print("\nlatency ms   serial  servo-sim   vmc (OSC)\n" + "\n".join(rows))
    # the same frames, a pty apart: the simulator reads them within a few ms of the write.
    # The median both ways; the tail one way only (the service's figure is no worse than
    # what the reader saw): on a loaded machine the reader's own wake-ups stretch its tail
    tolerance = {q: 2 + 0.1 * service_lat[q] for q in ("p50_ms", "p95_ms")}
    assert abs(sim_p["p50_ms"] - service_lat["p50_ms"]) <= tolerance["p50_ms"], (sim_p, service_lat)
    assert service_lat["p95_ms"] <= sim_p["p95_ms"] + tolerance["p95_ms"], (sim_p, service_lat)
    figures = {
        "jaw_pearson": round(r, 3),
        "jaw_lag_s": lag,
        "latency_ms": {"service": service_lat, "servo_sim": sim_p},
        "pipeline_latency_s_mean": report["run"]["latency_s_mean"],
        "frames": {k: report["run"][k] for k in ("captured", "processed", "dropped", "faces")},
        "camera": report.get("camera"),
        "serial": serial_stats,
        "vmc": vmc_stats,
        "vmc_received": {"jawOpen_values": len(jaw_vmc), "apply": peer.applies, "head": peer.heads},
        "controller": sim.summary(),
        "frames_after_replug": len(after),
        "outage_s": round(replug_at - unplug_at, 2),
        "plot": str(plot),
    }
    print("\nE2E " + json.dumps(figures))
    (tmp_path / "figures.json").write_text(json.dumps(figures, indent=2))
    if os.environ.get("FACEAR_E2E_OUT"):  # keep the figures and plot for people to look at
        out = Path(os.environ["FACEAR_E2E_OUT"])
        out.mkdir(parents=True, exist_ok=True)
        (out / "figures.json").write_text(json.dumps(figures, indent=2))
        (out / "servo.png").write_bytes(plot.read_bytes())
    assert r >= 0.8, figures


def independent_latency(records, received, outage: tuple[float, float]) -> np.ndarray:
    """Per frame handed to the outputs (the run's --record: its capture stamp `ts`, when it
    went out `out`): the servo simulator's receive time of the first packet after `out`,
    minus `ts`, in ms. The writer wakes for each new sample, so that packet is the frame's,
    except where a newer frame replaced it in the writer's one-slot mailbox first: then
    consecutive frames lead to the same packet, which carries the last of them (the others
    were never written, and the service does not count them either). Frames that went out
    while the port was unplugged are left out."""
    times = np.array([r.t for r in received])
    by_packet: dict[int, dict] = {}
    for rec in records:
        if outage[0] <= rec["out"] <= outage[1]:
            continue
        i = int(np.searchsorted(times, rec["out"]))
        if i < len(times):
            by_packet[i] = rec  # a later frame leading to the same packet replaces it
    return np.array([1000 * (times[i] - rec["ts"]) for i, rec in by_packet.items()])


def _truth_on(grid, records, truth):
    jaw = np.array([f["amounts"].get("jawOpen", 0.0) for f in truth["frames"]])
    seq = np.array([r["frame"] for r in records], float)
    ts = np.array([r["ts"] for r in records])
    return jaw[np.clip(np.floor(np.interp(grid, ts, seq)).astype(int), 0, len(jaw) - 1)]


@pytest.mark.slow
def test_sigterm_drives_servos_to_neutral_and_exits(calib_test_video, tmp_path):
    """No calibration file: the first calibration.samples samples are the take; then SIGTERM."""
    port = VirtualSerialPort(tmp_path, "ttyS")
    sim = ServoControllerSim(port, "maestro").start()
    (tmp_path / "run.toml").write_text(JAW_CONFIG + "\n[calibration]\nsamples = 40\n")
    rec_path, stats_path = tmp_path / "record.jsonl", tmp_path / "stats.json"
    proc = facear_run(
        "--camera",
        str(calib_test_video),
        "--loop",
        "--config",
        str(tmp_path / "run.toml"),
        "--serial",
        port.path,
        "--serial-protocol",
        "maestro",
        "--record",
        str(rec_path),
        "--stats",
        str(stats_path),
        log=tmp_path / "run.log",
    )
    try:

        def calibrated_and_moving():
            recs = read_records(rec_path)
            return (
                any(r["calibrating"] for r in recs)
                and recs[-1]["weights"]
                and not recs[-1]["calibrating"]
                and sim.last_targets().get(0, 1000.0) > 1050.0
            )

        started(proc, rec_path)
        assert wait_until(calibrated_and_moving)
        t_term = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        output = finish(proc, timeout=GUARD_S)
        exit_s = time.monotonic() - t_term
    finally:
        if proc.poll() is None:
            proc.kill()
        sim.stop()
        port.close()
    assert proc.returncode == 0, output
    report = json.loads(stats_path.read_text())
    assert report["reason"] == "SIGTERM" and report["run"]["calibrated"]
    recs = read_records(rec_path)
    calibrating = [r["calibrating"] for r in recs]
    assert calibrating[0] and not calibrating[-1]
    assert calibrating == sorted(calibrating, reverse=True)  # one take, at the start
    neutral = {0: 1000.0, 1: 1500.0}
    assert sim.last_targets() == neutral
    first_neutral = next(r.t for r in sim.received if r.t > t_term and r.targets == neutral)
    print(
        f"\nSIGTERM: servos at neutral {first_neutral - t_term:.2f} s after the signal, "
        f"process exited after {exit_s:.2f} s"
    )
    # the service's stop bounds (docs/serial-protocol.md: neutral within 1 s, exit within
    # 2 s) are printed, not asserted: load stretches any wall time. What decides: neutral on
    # the way out (above) by the planned ramp (test_serial_output.py's
    # test_shutdown_reaches_neutral_within_the_bound) and a clean exit (rc 0)


@pytest.mark.slow
def test_a_lost_camera_is_reopened_and_the_run_goes_on(
    calib_test_video, calibration_file, tmp_path
):
    from device.core.calibration import Calibration

    cfg = config.load(None)
    pipeline = pipeline_for(cfg, Calibration.load(calibration_file))
    opened = []

    def open_camera():
        cam = VideoCamera(calib_test_video, loop=True, fail_at=1.0 if not opened else None)
        opened.append(cam)
        return cam

    seen: list[tuple[int, int]] = []
    loop = RunLoop(open_camera, pipeline, [], duration=4.0, reopen_min_s=0.2)
    loop.add_frame_hook(lambda frame, result, sample: seen.append((len(opened), frame.seq)))
    loop.add_frame_hook(lambda frame, result, sample: 1 / 0 if frame.seq == 5 else None)
    assert loop.run(handle_signals=False) == "duration"
    assert loop.stats.camera_lost == 1 and loop.stats.camera_reopens == 1
    assert len(opened) == 2
    assert any(n == 2 for n, _ in seen)  # frames kept coming from the re-opened camera
    assert loop.stats.hook_errors >= 1  # a failing hook is logged, not fatal
