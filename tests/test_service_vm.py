"""The service's evdev button on a real kernel input device: a uinput device pressed from
inside the qemu VM (hw_sim/vm/checks/service.py), in the shared checks boot."""

import pytest

pytestmark = pytest.mark.vm


def test_uinput_button_presses_reach_the_evdev_reader(vm):
    r = vm.result("service_evdev_button")
    assert r.ok, r.describe()
    v = r.value
    assert v["opened"] and v["device_name"] == "FaceAR button"
    assert v["event_path"].startswith("/dev/input/event")
    # three presses of KEY_F12, then KEY_ENTER: three presses seen, each once
    assert v["presses_after_three_and_enter"] == 3
    assert all(lat is not None for lat in v["latencies_s"]), v["latencies_s"]  # each one seen
    # the device destroyed (an unplug): the reader waits for it, and re-opens it
    assert v["waiting_after_unplug"]
    if v["event_path_after_replug"] == v["event_path"]:
        assert v["reopened"] and v["pressed_after_replug"] and v["presses"] == 4
