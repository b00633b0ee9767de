"""Guest check of the service's evdev calibration button on a real kernel input device: a
uinput device made and pressed from inside the VM (hw_sim.button.UinputButton), read by the
service's reader (device.triggers.evdev.EvdevKey). tests/test_service_vm.py asserts on it.
The whole service under systemd is the other boot (checks/service_boot.py)."""

from ..registry import guest_check


@guest_check("service_evdev_button", modules=("uinput", "evdev"), timeout_s=400)
def evdev_button(ctx) -> dict:
    """Presses of KEY_F12 on a uinput device reach EvdevKey once each (auto-repeat, release
    and other keys do not); the device destroyed and made again (an unplug) is re-opened."""
    import time

    from device.triggers.evdev import EvdevKey
    from hw_sim.button import UinputButton

    def wait(pred, timeout=60.0) -> bool:  # for the event; the timeout guards against a hang
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return True
            time.sleep(0.01)
        return pred()

    presses: list[float] = []
    out: dict = {}
    button = UinputButton("FaceAR button", keys=("KEY_F12", "KEY_ENTER"))
    key = EvdevKey(
        button.event_path,
        "KEY_F12",
        lambda: presses.append(time.monotonic()),
        reopen_min_s=0.1,
        reopen_max_s=0.2,
    )
    key.start()
    try:
        out["event_path"] = button.event_path
        out["opened"] = wait(lambda: key.state == "open")
        out["device_name"] = key.device_name
        latencies = []
        for i in range(3):
            t = time.monotonic()
            button.press("KEY_F12", hold_s=0.05)
            wait(lambda i=i: len(presses) > i)
            latencies.append(round(presses[i] - t, 4) if len(presses) > i else None)
        button.press("KEY_ENTER")  # another key: no press
        time.sleep(0.3)
        out["latencies_s"] = latencies
        out["presses_after_three_and_enter"] = len(presses)
        ctx.log(f"{button.event_path} ({key.device_name}): press latencies {latencies}")
        # unplug: the device goes away (ENODEV for the reader), then comes back
        button.close()
        out["waiting_after_unplug"] = wait(lambda: key.state == "waiting")
        button = UinputButton("FaceAR button", keys=("KEY_F12",))
        out["event_path_after_replug"] = button.event_path
        if button.event_path == key.path:  # the kernel reuses the free node number
            out["reopened"] = wait(lambda: key.opens == 2 and key.state == "open")
            button.press()
            out["pressed_after_replug"] = wait(lambda: len(presses) == 4)
        ctx.log(f"after unplug/replug: opens {key.opens}, presses {len(presses)}")
    finally:
        key.close()
        button.close()
    out["presses"] = len(presses)
    out["opens"] = key.opens
    return out
