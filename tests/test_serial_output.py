"""SerialOutput against the simulated servo controller on a real pty (a pty is a real serial
port to pyserial): every protocol, non-blocking delivery, unplug/replug, backoff, failsafe,
shutdown to neutral."""

import dataclasses
import socket
import threading
import time

import helpers
import pytest

from device.outputs.channels import ChannelSpec
from device.outputs.sample import Sample
from device.outputs.serial_out import SerialOutput
from device.outputs.settings import SerialSettings
from device.outputs.wire import FLAG_FACE, FLAG_FAILSAFE
from device.outputs.worker import Mailbox
from hw_sim.serial_sim import FacearDecoder, ServoControllerSim, VirtualSerialPort

SPECS = [
    ChannelSpec(0, "jawOpen", 1000, 2000, slew_us_per_s=0, deadband_us=0),
    ChannelSpec(1, "yaw", 1000, 2000, slew_us_per_s=0, deadband_us=0),
    ChannelSpec(2, "eyeBlinkLeft", 1200, 1800, invert=True, slew_us_per_s=0, deadband_us=0),
]


def wait_until(pred, timeout=helpers.GUARD_S, step=0.01):
    return helpers.wait_until(pred, timeout, step)


def sample(jaw=0.5, yaw=0.0, blink=0.0, seq=0):
    return Sample(seq, 0.0, True, {"jawOpen": jaw, "eyeBlinkLeft": blink}, (0.0, yaw, 0.0))


@pytest.fixture
def pty():
    port = VirtualSerialPort()
    yield port
    port.close()


def serial_output(port_path, specs=SPECS, **settings):
    """A SerialOutput on `port_path` driving `specs`, the other [serial] keys as given."""
    tables = [{k: v for k, v in dataclasses.asdict(s).items() if v is not None} for s in specs]
    return SerialOutput(SerialSettings(port=port_path, channels=tables, **settings))


def make_output(port_path, protocol="facear", **kw):
    kw.setdefault("rate_hz", 100.0)
    kw.setdefault("reconnect_min_s", 0.02)
    kw.setdefault("reconnect_max_s", 0.2)
    return serial_output(port_path, protocol=protocol, **kw)


@pytest.mark.parametrize(
    "protocol, model",
    [("facear", "mini"), ("maestro", "mini"), ("maestro", "micro"), ("ssc32", "mini")],
)
def test_each_protocol_reaches_the_controller(pty, protocol, model):
    with ServoControllerSim(pty, protocol) as sim:
        out = make_output(pty.path, protocol, maestro_model=model)
        out.start()
        out.send(sample(jaw=0.25, yaw=15.0, blink=1.0))
        want = {0: 1250.0, 1: 1750.0, 2: 1200.0}
        assert wait_until(lambda: sim.last_targets() == want), sim.last_targets()
        out.send(sample(jaw=1.0, yaw=-30.0, blink=0.0))
        assert wait_until(lambda: sim.last_targets() == {0: 2000.0, 1: 1000.0, 2: 1800.0})
        out.close()
        # neutral on the way out: waited for, the ramp's sleeps stretch on a loaded machine
        neutral = {0: 1000.0, 1: 1500.0, 2: 1800.0}
        assert wait_until(lambda: sim.last_targets() == neutral), sim.last_targets()
    s = sim.stats
    assert s.crc_errors == s.truncated == s.bad_commands == s.skipped_bytes == 0
    st = out.stats()
    assert st["sent"] > 0 and st["write_errors"] == 0 and st["reconnects"] == 0


def test_facear_flags_say_face_then_failsafe(pty):
    with ServoControllerSim(pty) as sim:
        out = make_output(pty.path, failsafe_hold_s=0.1, failsafe_ease_s=0.1)
        out.start()
        out.send(sample(jaw=1.0))
        assert wait_until(lambda: any(r.info["flags"] & FLAG_FACE for r in sim.received))
        # no more samples: after the hold time the controller is told failsafe and eases home
        assert wait_until(
            lambda: (
                sim.received[-1].info["flags"] & FLAG_FAILSAFE and sim.last_targets()[0] == 1000.0
            )
        )
        out.close()
    seqs = [r.info["seq"] for r in sim.received]
    assert all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:], strict=False))


def test_send_never_waits_for_a_stuck_port(pty):
    # nobody reads the pty: its buffer (20 KiB here) fills, writes time out; send() keeps
    # returning at once
    wide = [ChannelSpec(i, "jawOpen") for i in range(32)]  # 72-byte frames
    out = serial_output(pty.path, wide, rate_hz=500.0, write_timeout_s=0.01)
    out.start()
    assert wait_until(lambda: out.stats()["timeouts"] > 0)
    before = out.stats()["dropped"]
    for i in range(2000):
        out.send(sample(jaw=(i % 10) / 10, seq=i))
    assert out.stats()["dropped"] - before >= 1900  # latest wins: the rest were replaced
    out.close()


def test_mailbox_keeps_only_the_newest():
    box: Mailbox[int] = Mailbox()
    for i in range(5):
        box.put(i)
    assert box.take(0) == 4 and box.replaced == 4
    assert box.take(0.01) is None
    threading.Timer(0.05, box.put, args=(7,)).start()
    assert box.take(2.0) == 7  # a waiting reader wakes on put


def test_unplug_and_replug_is_survived(pty):
    with ServoControllerSim(pty) as sim:
        out = make_output(pty.path)
        out.start()
        out.send(sample(jaw=0.3))
        assert wait_until(lambda: sim.last_targets().get(0) == 1300.0)
        pty.unplug()
        assert wait_until(lambda: out.stats()["write_errors"] >= 1)
        assert wait_until(lambda: out.stats()["open_failures"] >= 1)  # the path is gone
        frames_before = sim.stats.frames
        out.send(sample(jaw=0.8))
        pty.replug()
        assert wait_until(lambda: out.stats()["reconnects"] == 1)
        assert wait_until(lambda: sim.last_targets().get(0) == 1800.0)
        assert sim.stats.frames > frames_before
        out.close()
    st = out.stats()
    assert st["dropped"] > 0 and st["reconnects"] == 1 and pty.plugs == 2


def most_tries(seconds: float, first: float = 0.05, last: float = 0.4) -> int:
    """How many opens a backoff of first, 2 x first, ... (at most last) fits in `seconds`."""
    tries, delay, t = 1, first, 0.0
    while t + delay <= seconds:
        tries, t, delay = tries + 1, t + delay, min(2 * delay, last)
    return tries


def test_a_port_missing_at_start_is_retried_with_backoff(tmp_path):
    """It retries (waited for), and no more often than the backoff allows in the time it
    took: an upper bound load cannot break (a slow machine only tries less), far below
    the 200 ticks a second of a retry on every tick."""
    path = tmp_path / "ttyLATER"
    out = serial_output(str(path), rate_hz=200.0, reconnect_min_s=0.05, reconnect_max_s=0.4)
    t0 = time.monotonic()
    out.start()
    out.send(sample(jaw=0.6))
    assert wait_until(lambda: out.stats()["open_failures"] >= 3)
    time.sleep(1.0)
    failures = out.stats()["open_failures"]
    elapsed = time.monotonic() - t0
    assert failures <= most_tries(elapsed) + 1, (failures, elapsed)
    port = VirtualSerialPort(tmp_path, "ttyLATER")
    try:
        with ServoControllerSim(port) as sim:
            out.send(sample(jaw=0.6))  # the first one has long been eased away (failsafe)
            assert wait_until(lambda: sim.last_targets().get(0) == 1600.0)
            out.close()
    finally:
        port.close()
    assert out.stats()["reconnects"] == 0  # the first successful open is not a reconnect


def test_shutdown_reaches_neutral_within_the_bound(pty):
    """close() ramps every servo to neutral: a ramp of shutdown_s / period even steps (the
    spec's bound, neutral within 1 s of the stop, is that plan: 25 x 20 ms here), never a
    jump, and never faster than planned. Counted in frames, so load (which only stretches the
    writer's sleeps) cannot fail it; the wall time is checked as a lower bound only."""
    shutdown_s, rate_hz = 0.5, 50.0
    with ServoControllerSim(pty) as sim:
        out = make_output(pty.path, shutdown_s=shutdown_s, rate_hz=rate_hz)
        out.start()
        out.send(sample(jaw=1.0, yaw=30.0))
        assert wait_until(lambda: sim.last_targets().get(0) == 2000.0)
        before, t_close = len(sim.received), time.monotonic()
        out.close(timeout=helpers.GUARD_S)
        # the ramp's last step and neutral once more: both read by the controller
        assert wait_until(lambda: [r.targets[0] for r in sim.received[before:]].count(1000.0) >= 2)
    ramp = [r for r in sim.received[before:] if r.targets[0] < 2000.0]
    jaw = [r.targets[0] for r in ramp]
    steps = round(shutdown_s * rate_hz)
    assert steps / rate_hz <= 1.0  # the plan keeps the spec's bound
    # the ramp's steps, then neutral once more: even steps of 1000 us / 25, nothing skipped
    planned = [2000.0 - 1000.0 * k / steps for k in range(1, steps + 1)] + [1000.0]
    assert jaw == pytest.approx(planned, abs=1.0), jaw
    assert all(r.targets[1] == 1500.0 for r in ramp[-2:])  # every channel at neutral
    # a sleep lasts at least its period: neutral came no sooner than planned after the stop
    assert ramp[-1].t - t_close >= steps / rate_hz


def test_a_port_can_be_a_pyserial_url():
    # socket://host:port: the same output over TCP to a listener on this machine
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    out = serial_output(f"socket://127.0.0.1:{srv.getsockname()[1]}", rate_hz=100.0)
    out.start()
    out.send(sample(jaw=0.1))
    conn, _ = srv.accept()
    conn.settimeout(2.0)
    dec = FacearDecoder()
    frames = []
    while not frames:
        frames = dec.feed(conn.recv(4096))
    assert frames[-1].targets[0] == 1100.0
    out.close()
    conn.close()
    srv.close()


def test_a_blocked_port_never_plays_old_poses_when_it_drains(pty):
    """The controller stops reading: the pty's queue (about 20 KiB) fills with one pose and
    writes time out. From then on what is queued is discarded before each write, so when the
    controller reads again it gets at most what its own side of the pty had taken in (4 KiB,
    as a controller's receive FIFO) before the newest pose, not the whole queue of old ones."""
    out = make_output(pty.path, rate_hz=200.0, write_timeout_s=0.01)
    out.start()
    out.send(sample(jaw=0.3))  # the old pose: 1300 us
    assert wait_until(lambda: out.stats()["timeouts"] > 0)
    out.send(sample(jaw=0.8))  # the live pose: 1800 us
    sent = out.stats()["sent"]
    assert wait_until(lambda: out.stats()["sent"] > sent + 5)  # written, behind what is queued
    sim = ServoControllerSim(pty)
    with sim:
        assert wait_until(lambda: sim.last_targets().get(0) == 1800.0)
    out.close()
    first_live = next(i for i, r in enumerate(sim.received) if r.targets.get(0) == 1800.0)
    frame = 6 + 2 * 3 + 2
    stale = first_live * frame
    st = out.stats()
    print(
        f"\nqueued before the live pose: {stale} bytes ({first_live} old frames); "
        f"discards {st['discards']}, timeouts {st['timeouts']}"
    )
    assert stale <= 4096 + 2 * frame  # not the ~20 KiB the queue held
    assert st["discards"] > 0
