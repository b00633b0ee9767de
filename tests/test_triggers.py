"""Calibration triggers on the host: the evdev reader on a FIFO carrying real input_event
records (the real-kernel uinput path runs in the VM: tests/test_service_vm.py), the GPIO
button and LED against a stand-in for the gpiod package at its API boundary (hw_sim.button.
FakeGpiod: the kernels here have no gpio-sim; the real package is checked for the same API),
and the control socket."""

import inspect
import json
import os
import re
import socket
import stat
import threading
import time
from pathlib import Path

import helpers
import pytest

from device.config import ConfigError
from device.core.errors import InputError
from device.service import config
from device.service.control import ControlError, ControlServer, request
from device.triggers import build_triggers
from device.triggers.evdev import (
    EV_KEY,
    EVENT,
    KEYS,
    EvdevKey,
    encode_event,
    key_code,
    parse_events,
)
from device.triggers.gpio import Debouncer, GpioButton, StatusLed
from hw_sim.button import FakeGpiod, FifoButton, GpioButtonSim

HEADER = Path("/usr/include/linux/input-event-codes.h")


def wait_until(pred, timeout=helpers.GUARD_S):
    return helpers.wait_until(pred, timeout, 0.01)


# ---------------------------------------------------------------- evdev


def test_key_names_match_the_kernel_header():
    helpers.need_file(HEADER, "linux-libc-dev")
    pattern = r"#define\s+((?:KEY|BTN)_\w+)\s+(0x[0-9a-fA-F]+|\d+|(?:KEY|BTN)_\w+)"
    defined = dict(re.findall(pattern, HEADER.read_text()))

    def value(name: str) -> int:
        v = defined[name]
        return value(v) if v.startswith(("KEY_", "BTN_")) else int(v, 0)  # BTN_A = BTN_SOUTH

    for name, code in KEYS.items():
        assert value(name) == code, name


def test_key_codes_from_names_and_numbers():
    assert key_code("KEY_F12") == 88 and key_code("f12") == 88 and key_code("enter") == 28
    assert key_code("BTN_0") == 0x100 and key_code(28) == 28 and key_code("0x100") == 256
    for bad in ("KEY_NOPE", 0, 5000, True):
        with pytest.raises(ValueError):
            key_code(bad)
    with pytest.raises(ConfigError, match="triggers.evdev_key"):
        config.validate({"triggers": {"evdev_key": "KEY_NOPE"}}, "test")


def test_input_event_records_parse_whole_and_keep_the_rest():
    assert EVENT.size == (24 if struct_long() == 8 else 16)
    data = encode_event(EV_KEY, 88, 1, 12.5) + encode_event(0, 0, 0)
    buf = bytearray(data + data[:5])  # a partial record stays in the buffer
    assert parse_events(buf) == [(EV_KEY, 88, 1), (0, 0, 0)]
    assert len(buf) == 5


def struct_long():
    import struct

    return struct.calcsize("l")


def test_evdev_key_press_on_a_fifo_device_and_replug(tmp_path, caplog):
    caplog.set_level("INFO")
    path = tmp_path / "event7"
    presses = []
    key = EvdevKey(
        str(path),
        "KEY_F12",
        lambda: presses.append(time.monotonic()),
        reopen_min_s=0.05,
        reopen_max_s=0.1,
    )
    key.start()
    try:
        assert wait_until(lambda: key.state == "waiting")  # not there yet: retried
        button = FifoButton(path)
        button.press()
        assert wait_until(lambda: len(presses) == 1)
        button.press(repeats=5)  # held: auto-repeat events are no new presses
        button.press("KEY_ENTER")  # another key
        button.press()
        assert wait_until(lambda: len(presses) == 3)
        time.sleep(0.1)
        assert len(presses) == 3 and key.presses == 3
        button.unplug()  # end of file, as ENODEV when a USB button is pulled
        assert wait_until(lambda: key.opens == 2)  # after a backoff, opened again
        button.press()  # plugged in again
        assert wait_until(lambda: len(presses) == 4)
        assert key.opens == 2
        assert any("input device gone" in r.message for r in caplog.records)
    finally:
        key.close()
        button.close()
    assert key.state == "stopped"


# ---------------------------------------------------------------- gpiod


def test_the_real_gpiod_package_has_the_api_the_fake_mirrors():
    gpiod = helpers.need_module("gpiod", "gpiod")
    params = inspect.signature(gpiod.request_lines).parameters
    assert {"path", "config", "consumer"} <= set(params)
    for name in ("wait_edge_events", "read_edge_events", "set_value", "release"):
        assert callable(getattr(gpiod.LineRequest, name))
    settings = gpiod.LineSettings(
        direction=gpiod.line.Direction.INPUT,
        edge_detection=gpiod.line.Edge.BOTH,
        bias=gpiod.line.Bias.PULL_UP,
        active_low=True,
    )
    assert settings.active_low and settings.bias == gpiod.line.Bias.PULL_UP
    # a missing chip, through the real library: the error GpioButton retries on
    with pytest.raises(FileNotFoundError):
        gpiod.request_lines("/dev/gpiochip-none", config={17: settings})


def test_debouncer_takes_the_first_edge_of_a_burst():
    d = Debouncer(5_000_000)  # 5 ms
    ms = 1_000_000
    edges = [
        (True, 0),
        (False, 1 * ms),
        (True, 2 * ms),
        (False, 100 * ms),
        (True, 101 * ms),
        (False, 102 * ms),
        (True, 200 * ms),
    ]
    assert [d.edge(r, t) for r, t in edges] == [True, False, False, False, False, False, True]


def test_gpio_button_press_with_bounce(caplog):
    """The gpiod boundary is simulated (hw_sim.button.FakeGpiod): no gpio-sim here."""
    fake = FakeGpiod()
    presses = []
    btn = GpioButton(
        "gpiochip0", 17, lambda: presses.append(1), debounce_ms=20, gpiod_module=fake
    ).start()
    sim = GpioButtonSim(fake, "/dev/gpiochip0", 17)
    try:
        assert wait_until(lambda: btn.state == "open")
        settings = fake.chips["/dev/gpiochip0"][17].settings
        assert settings.active_low and settings.bias == fake.line.Bias.PULL_UP
        assert settings.edge_detection == fake.line.Edge.BOTH
        assert settings.debounce_period.total_seconds() == 0.02  # the kernel debounces
        sim.press(bounces=4)
        time.sleep(0.1)  # a person's second press
        sim.press(bounces=4)
        assert wait_until(lambda: len(presses) == 2)
        time.sleep(0.1)
        assert len(presses) == 2
        assert fake.requests[0].consumer == "facear-button"
    finally:
        btn.close()
    assert fake.requests[0].released


def test_gpio_button_debounces_itself_where_the_kernel_cannot(caplog):
    fake = FakeGpiod(debounce=False)  # a request with debounce_period fails (EINVAL)
    presses = []
    btn = GpioButton(
        "/dev/gpiochip0", "GPIO17", lambda: presses.append(1), debounce_ms=20, gpiod_module=fake
    ).start()
    try:
        assert wait_until(lambda: btn.state == "open")
        assert not btn.kernel_debounce
        GpioButtonSim(fake).press(bounces=5)
        assert wait_until(lambda: btn.edges >= 20)  # every bounce reached us ...
        time.sleep(0.05)
        assert presses == [1]  # ... and made one press
    finally:
        btn.close()


def test_gpio_button_waits_for_a_missing_chip(caplog):
    fake = FakeGpiod(chips={})
    btn = GpioButton("gpiochip3", 4, lambda: None, gpiod_module=fake, retry_s=0.05).start()
    try:
        assert wait_until(lambda: btn.state == "waiting")
        assert "cannot request the line" in caplog.text
        fake.chips["/dev/gpiochip3"] = FakeGpiod(chips={"x": {4: "B"}}).chips["x"]
        assert wait_until(lambda: btn.state == "open")
    finally:
        btn.close()


def test_status_led_blinks_while_calibrating_and_ends_off():
    fake = FakeGpiod()
    led = StatusLed("gpiochip0", 27, gpiod_module=fake).start()
    line = fake.chips["/dev/gpiochip0"][27]
    try:
        assert line.settings.direction == fake.line.Direction.OUTPUT
        led.set("on")
        assert wait_until(lambda: line.values and line.values[-1][1] == fake.line.Value.ACTIVE)
        t_blink = time.monotonic()
        led.set("blink")

        def flips() -> list:
            return [v for t, v in line.values if t > t_blink]

        # toggling, waited for; about every 0.125 s: never more often (an upper bound on the
        # count by the time it took, which load cannot break)
        assert wait_until(lambda: len(flips()) >= 4 and len(set(flips())) == 2)
        elapsed = time.monotonic() - t_blink
        assert len(flips()) <= elapsed / 0.1 + 2, (flips(), elapsed)
    finally:
        led.close()
    assert line.values[-1][1] == fake.line.Value.INACTIVE and line.request is None


def test_trigger_config_needs_chip_and_line_together():
    cfg = config.validate({"triggers": {"gpio_chip": "gpiochip0"}}, "test")
    with pytest.raises(ConfigError, match="triggers.gpio_line"):
        build_triggers(cfg.triggers, lambda s: None)
    cfg = config.validate(
        {"triggers": {"gpio_chip": "gpiochip0", "gpio_line": "GPIO17", "evdev_device": "/x"}},
        "test",
    )
    names = [t.name for t in build_triggers(cfg.triggers, lambda s: None, FakeGpiod())]
    assert names == ["gpio /dev/gpiochip0 line GPIO17", "evdev /x KEY_F12"]
    with pytest.raises(ConfigError, match="triggers.gpio_line"):
        config.validate({"triggers": {"gpio_line": -1}}, "test")


# ---------------------------------------------------------------- the control socket


def test_control_socket_is_0660_and_answers_json(tmp_path):
    path = tmp_path / "run" / "control.sock"
    seen = []

    def handler(doc):
        seen.append(doc)
        return {"ok": True, "echo": doc["cmd"]}

    server = ControlServer(path, handler).start()
    try:
        assert stat.S_ISSOCK(os.stat(path).st_mode)
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o660
        assert request(path, {"cmd": "status"}) == {"ok": True, "echo": "status"}
        # a malformed request gets an error reply, the server goes on
        s = socket.socket(socket.AF_UNIX)
        s.connect(str(path))
        s.sendall(b"not json\n")
        assert json.loads(s.recv(4096))["ok"] is False
        s.close()
        # a client that connects and says nothing does not block the next one for long
        idle = socket.socket(socket.AF_UNIX)
        idle.connect(str(path))
        t = threading.Thread(target=lambda: seen.append(request(path, {"cmd": "x"})))
        t.start()
        t.join(5)
        idle.close()
        assert not t.is_alive() and seen[-1] == {"ok": True, "echo": "x"}
        with pytest.raises(InputError, match="another facear service"):
            ControlServer(path, handler).start()
    finally:
        server.close()
    assert not path.exists()
    with pytest.raises(ControlError, match="no control socket"):
        request(path, {"cmd": "status"})


def test_a_stale_socket_file_is_replaced(tmp_path):
    path = tmp_path / "control.sock"
    s = socket.socket(socket.AF_UNIX)
    s.bind(str(path))  # left by a killed service: bound, nobody listening
    s.close()
    with pytest.raises(ControlError, match="nothing listens"):
        request(path, {"cmd": "status"})
    server = ControlServer(path, lambda d: {"ok": True}).start()
    try:
        assert request(path, {"cmd": "status"}) == {"ok": True}
    finally:
        server.close()
    path.write_text("not a socket")
    with pytest.raises(InputError, match="not a socket"):
        ControlServer(path, lambda d: {"ok": True}).start()
