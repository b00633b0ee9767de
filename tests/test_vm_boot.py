"""The boot test: systemd as PID 1 in the qemu VM, on an overlay root that adds what
`facear install-service --root` installed to the host's read-only root (hw_sim/vm/
systemd_boot.py, hw_sim/vm/checks/service_boot.py). The unit starts at boot on vivid's
camera and reaches READY (a calibration made with the other profile in its state folder set
aside, not a crash loop); the evdev button starts a take; vivid's disconnect does not get
it restarted and it tracks again; SIGSTOP (a hung loop) gets it killed by the watchdog and
restarted. One boot per test session; the timeline is printed (and written to
$FACEAR_E2E_OUT/vm-boot-timeline.json when set)."""

import json
import os
import re
from pathlib import Path

import pytest

pytestmark = [pytest.mark.vm, pytest.mark.slow]


@pytest.fixture(scope="module")
def boot(vm_systemd):
    r = vm_systemd.result("service_boot")
    assert r.ok, r.describe() + "\n--- console tail ---\n" + vm_systemd.console[-6000:]
    return r.value


def test_the_installed_unit_starts_at_boot_and_gets_ready(boot):
    assert boot["enabled"] == "enabled"
    ready = boot["ready"]
    # no exit of its own before READY (restarts a slow boot's timeouts may add are no fault)
    assert ready["exits"] == [] and ready["StatusText"]  # STATUS= reached systemd
    assert ready["WatchdogUSec"] not in ("0", "infinity")
    proc, user = boot["user"]["process"], boot["user"]
    assert proc["Uid"][0] == str(user["uid"]) != "0"  # the dedicated user, not root
    assert set(user["groups"]) == {"video", "dialout", "input", "render", "gpio"}
    assert proc["NoNewPrivs"] == ["1"] and proc["Seccomp"] == ["2"]  # filter mode
    assert int(proc["CapEff"][0], 16) == 0
    assert boot["dev_facear"]["camera"].startswith("/dev/video")  # our udev rule's name
    assert boot["verify"]["rc"] == 0, boot["verify"]["output"]
    assert boot["status_tracking"]["camera"]["state"] == "streaming"


def test_a_mismatched_calibration_at_boot_is_set_aside_and_the_unit_stays_up(boot):
    """The state folder held a seed-profile calibration (systemd_boot.py): it used to crash
    the default-profile service on its first frame, at every restart."""
    m = boot["misfit"]
    assert m["exits"] == [], m["exits"]  # no crash (loop): the unit never exited by itself
    assert "calibration.json" not in m["files"]
    assert any(f.startswith("calibration.json.rejected-") for f in m["files"]), m["files"]
    assert m["calibration"]["state"] == "defaults"
    assert len(m["journal"]) == 1, m["journal"]  # reported once
    assert 'made with profile "seed"' in m["journal"][0] and "moved to" in m["journal"][0]
    assert boot["status_tracking"]["processed"] > 5  # and it tracks


def test_the_web_console_works_under_the_hardened_unit(boot):
    w = boot["web"]
    assert w["web_token_rc"] == 0, w["web_token_err"]
    assert w["file_mode"] == "0o600" and w["file_uid"] == boot["user"]["uid"]
    assert w["url"].endswith(":8080/?token=" + w["url"].rpartition("=")[2])
    assert w["status_without_token"] == 401
    assert w["status_with_token"] == 200 and w["state"] == "running"
    assert w["camera_jpeg"][0] == 200 and w["camera_jpeg"][2], w["camera_jpeg"][:2]


def test_the_evdev_button_starts_a_take(boot):
    b = boot["button"]
    assert b["udev_link"] and b["trigger_open"]
    assert b["calibration"]["state"] == "calibrating"
    assert b["calibration"]["needed"] == 200


def test_a_camera_disconnect_is_no_restart(boot):
    d = boot["disconnect"]
    assert d["lost_status"] is not None and d["back_status"]["state"] == "streaming"
    assert d["back_status"]["reopens"] >= 1
    assert d["processed_after"] > d["processed_before"]
    assert d["main_pid_after"] == d["main_pid_before"]  # the same process: no restart
    assert d["restarts_after"] == boot["ready"]["NRestarts"]
    assert d["camera_link"].startswith("/dev/video")  # udev made the link again


def test_a_hung_loop_is_killed_by_the_watchdog_and_restarted(boot):
    w, tl = boot["watchdog"], boot["timeline"]
    # restarted (at least once: a slow start may add one) and never exited by itself
    assert int(w["restarts"]) > int(boot["disconnect"]["restarts_after"]), w["journal"]
    assert w["new_pid"] != boot["ready"]["MainPID"] and w["exits"] == [], w["exits"]
    assert tl["watchdog_timeout"] is not None, w["journal"]
    assert tl["ready_after_restart"] > tl["watchdog_timeout"] > tl["sigstop"]


def test_boot_timeline(boot, vm_systemd):
    tl = boot["timeline"]
    up = re.search(r"FACEAR-GUEST-UP uptime=([\d.]+)", vm_systemd.console)
    rel = {
        "kernel_to_init_s": float(up.group(1)) if up else None,
        "systemd_started_s": tl["systemd_started"],
        "service_exec_s": tl["service_exec"],
        "service_ready_s": tl["service_ready"],
        "service_start_to_ready_s": tl["service_ready"] - tl["service_exec"],
        "multi_user_reached_s": tl["multi_user_reached"],
        "button_to_calibrating_s": tl["calibrating_seen"] - tl["button_pressed"],
        "disconnect_to_lost_s": tl["camera_lost_seen"] - tl["disconnect_pressed"],
        "disconnect_to_streaming_again_s": tl["camera_streaming_again"] - tl["disconnect_pressed"],
        "sigstop_to_watchdog_kill_s": tl["watchdog_timeout"] - tl["sigstop"],
        "sigstop_to_ready_again_s": tl["ready_after_restart"] - tl["sigstop"],
        "restart_exec_to_ready_s": tl["ready_after_restart"] - tl["exec_after_restart"],
        "vm_accel": vm_systemd.accel,
        "host_boot_s": vm_systemd.boot_s,
        "host_total_s": vm_systemd.total_s,
    }
    rel = {k: round(v, 2) if isinstance(v, float) else v for k, v in rel.items()}
    print("\nVM BOOT " + json.dumps(rel))
    if os.environ.get("FACEAR_E2E_OUT"):
        out = Path(os.environ["FACEAR_E2E_OUT"])
        out.mkdir(parents=True, exist_ok=True)
        (out / "vm-boot-timeline.json").write_text(
            json.dumps({"relative": rel, "raw": tl}, indent=2)
        )
    assert rel["service_ready_s"] > rel["service_exec_s"] > rel["systemd_started_s"]
