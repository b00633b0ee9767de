"""Guest check of the systemd boot (hw_sim/vm/systemd_boot.py): the unit that
`facear install-service` installed and enabled starts at boot on vivid's camera and reaches
READY, with another profile's calibration in its state folder set aside; the udev names
appear; the evdev button (a uinput device) starts a take; vivid's
Disconnect control does not get the service restarted and it tracks again after vivid
reconnects; a hung loop (SIGSTOP) is killed by the watchdog and restarted. Times are the
guest's CLOCK_MONOTONIC (seconds since boot), the clock systemd stamps units with.
tests/test_vm_boot.py asserts on what it returns."""

from ..registry import guest_check

UNIT = "facear.service"
SOCKET = "/run/facear/control.sock"
GUARD_S = 120.0  # a wait ends at its event; this only guards against a hang


def _show(unit: str | None, *props: str) -> dict:
    """`systemctl show` of a unit (None: the manager itself)."""
    import subprocess

    cmd = ["systemctl", "show", *([unit] if unit else []), "-p", ",".join(props)]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=30).stdout
    return dict(line.split("=", 1) for line in out.splitlines() if "=" in line)


def _mono(value: str) -> float | None:
    return int(value) / 1e6 if value and value != "0" else None


def _wait(pred, timeout: float, step: float = 0.25):
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = pred()
        if got:
            return got
        time.sleep(step)
    return pred()


def _status() -> dict | None:
    from device.service.control import ControlError, request

    try:
        return request(SOCKET, {"cmd": "status"}, timeout=10)["status"]
    except (ControlError, OSError, KeyError):
        return None


def _running(old_pid: str | None = None) -> dict | None:
    """The unit's properties once it is active (READY) with a main process other than
    `old_pid`."""
    p = _show(
        UNIT,
        "ActiveState",
        "SubState",
        "MainPID",
        "NRestarts",
        "Result",
        "ExecMainStartTimestampMonotonic",
        "ActiveEnterTimestampMonotonic",
        "StatusText",
        "WatchdogUSec",
    )
    ok = p.get("ActiveState") == "active" and p.get("SubState") == "running"
    return p if ok and p.get("MainPID") not in ("0", old_pid) else None


def _journal(since_usec: int = 0) -> list[dict]:
    import json
    import subprocess

    out = subprocess.run(
        [
            "journalctl",
            "-b",
            "-o",
            "json",
            "--no-pager",
            f"_SYSTEMD_UNIT={UNIT}",
            "+",
            f"UNIT={UNIT}",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    ).stdout
    lines = []
    for line in out.splitlines():
        try:
            doc = json.loads(line)
        except ValueError:
            continue
        t = int(doc.get("__MONOTONIC_TIMESTAMP", 0))
        if t >= since_usec:
            msg = doc.get("MESSAGE")
            lines.append({"t": round(t / 1e6, 3), "message": msg if isinstance(msg, str) else ""})
    return lines


def _exits(journal: list[dict]) -> list[str]:
    """The unit's exits of its own with a failure status (a crash, a bad config): what load
    cannot cause, unlike the kills of a watchdog or start timeout a slow boot can add."""
    return [x["message"] for x in journal if "Main process exited, code=exited" in x["message"]]


def _proc_status(pid: str) -> dict:
    out = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            key, _, value = line.partition(":")
            if key in ("Uid", "Gid", "Groups", "NoNewPrivs", "Seccomp", "CapEff"):
                out[key] = value.split()
    return out


def _web_console() -> dict:
    """The console under the unit's hardening, on 0.0.0.0:8080: the token the service wrote
    (read with `facear web-token`), refused without it, the API and camera view with it."""
    import json
    import os
    import subprocess
    import sys
    import urllib.error
    import urllib.request
    from pathlib import Path

    root = Path(__file__).resolve().parents[3]
    got = subprocess.run(
        [sys.executable, "-m", "device", "web-token", "--json"],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=120,
    )
    out: dict = {"web_token_rc": got.returncode, "web_token_err": got.stderr[-500:]}
    if got.returncode != 0:
        return out
    doc = json.loads(got.stdout)
    st = os.stat(doc["file"])
    out.update(url=doc["url"], file_mode=oct(st.st_mode & 0o777), file_uid=st.st_uid)

    def get(path: str, token: str | None) -> tuple[int, bytes]:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        req = urllib.request.Request(f"http://127.0.0.1:8080{path}", headers=headers)
        try:
            with urllib.request.urlopen(req, timeout=20) as r:
                return r.status, r.read()
        except urllib.error.HTTPError as e:
            return e.code, e.read()

    out["status_without_token"] = get("/api/status", None)[0]
    code, body = get("/api/status", doc["token"])
    out["status_with_token"] = code
    out["state"] = json.loads(body)["state"] if code == 200 else body[:200].decode()
    code, body = get("/camera.jpg", doc["token"])
    out["camera_jpeg"] = [code, len(body), body[:2] == b"\xff\xd8"]
    return out


@guest_check("service_boot", modules=(), timeout_s=1200, boot="systemd")
def service_boot(ctx) -> dict:
    """The installed unit under systemd: READY, button, camera disconnect, watchdog."""
    import grp
    import os
    import pwd
    import signal
    import subprocess
    import time

    out: dict = {"timeline": {}}
    tl = out["timeline"]
    manager = _show(None, "UserspaceTimestampMonotonic", "FinishTimestampMonotonic")
    tl["systemd_started"] = _mono(manager.get("UserspaceTimestampMonotonic", ""))
    tl["check_started"] = time.monotonic()
    out["enabled"] = subprocess.run(
        ["systemctl", "is-enabled", UNIT], capture_output=True, text=True
    ).stdout.strip()
    ctx.log(f"systemd up at {tl['systemd_started']} s; {UNIT} is {out['enabled']}")

    # 1. started at boot, READY=1
    p = _wait(_running, timeout=300)
    if not p:
        out["unit"] = _show(UNIT, "ActiveState", "SubState", "Result", "NRestarts", "StatusText")
        out["journal"] = _journal()[-80:]
        raise RuntimeError(f"{UNIT} did not become ready: {out['unit']}")
    tl["service_exec"] = _mono(p["ExecMainStartTimestampMonotonic"])
    tl["service_ready"] = _mono(p["ActiveEnterTimestampMonotonic"])
    tl["multi_user_reached"] = _mono(
        _show(None, "FinishTimestampMonotonic").get("FinishTimestampMonotonic", "")
    )
    pid = p["MainPID"]
    out["ready"] = {k: p[k] for k in ("MainPID", "NRestarts", "StatusText", "WatchdogUSec")}
    out["ready"]["exits"] = _exits(_journal())
    facear = pwd.getpwnam("facear")
    out["user"] = {
        "uid": facear.pw_uid,
        "groups": sorted(g.gr_name for g in grp.getgrall() if "facear" in g.gr_mem),
        "process": _proc_status(pid),
    }
    ctx.log(
        f"READY at {tl['service_ready']:.1f} s (exec at {tl['service_exec']:.1f} s), "
        f"pid {pid}: {p['StatusText']}"
    )
    out["dev_facear"] = {
        n: os.path.realpath(f"/dev/facear/{n}") for n in sorted(os.listdir("/dev/facear"))
    }
    verify = subprocess.run(
        ["systemd-analyze", "verify", f"/etc/systemd/system/{UNIT}"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    out["verify"] = {"rc": verify.returncode, "output": (verify.stdout + verify.stderr)[-2000:]}
    st = _wait(lambda: (s := _status()) and s["run"]["processed"] > 5 and s, timeout=GUARD_S)
    tl["tracking"] = time.monotonic()
    out["status_tracking"] = {
        "camera": st["camera"],
        "fps": st["fps"],
        "processed": st["run"]["processed"],
    }
    ctx.log(f"tracking: {st['fps']} fps, camera {st['camera']['state']}")
    # the seed calibration the layer left in the state folder (systemd_boot.py): set aside
    state = "/var/lib/facear"
    out["misfit"] = {
        "files": sorted(os.listdir(state)),
        "calibration": st["calibration"],
        "journal": [
            x["message"] for x in _journal() if "ignoring the saved calibration" in x["message"]
        ],
        "restarts": _show(UNIT, "NRestarts").get("NRestarts"),
        "exits": _exits(_journal()),
    }
    ctx.log(f"mismatched calibration: {out['misfit']}")
    out["web"] = _web_console()
    ctx.log(f"web console: {out['web']}")

    # 2. the evdev button: a uinput device, linked by our udev rule, starts a take
    from hw_sim.button import UinputButton

    button = UinputButton("FaceAR button", keys=("KEY_F12",))
    try:
        linked = _wait(lambda: os.path.exists("/dev/facear/button"), timeout=GUARD_S)
        out["button"] = {"event_path": button.event_path, "udev_link": bool(linked)}
        opened = _wait(
            lambda: (s := _status()) and any(t["state"] == "open" for t in s["triggers"]),
            timeout=GUARD_S,
        )
        out["button"]["trigger_open"] = bool(opened)
        tl["button_pressed"] = time.monotonic()
        button.press()
        st = _wait(
            lambda: (s := _status()) and s["calibration"]["state"] == "calibrating" and s,
            timeout=GUARD_S,
            step=0.05,
        )
        tl["calibrating_seen"] = time.monotonic()
        out["button"]["calibration"] = st["calibration"] if st else None
        out["button"]["triggers"] = st["triggers"] if st else None
        ctx.log(f"button: calibration {st['calibration'] if st else None}")
    finally:
        button.close()

    # 3. vivid's Disconnect control: CameraLost, re-open with backoff, no restart
    from device.v4l2 import VideoNode

    before = _status()
    if before is None:
        raise RuntimeError("no status from the service before the disconnect")
    tl["disconnect_pressed"] = time.monotonic()
    with VideoNode("/dev/video0") as node:
        cid = next(c.id for c in node.controls() if c.name.lower() == "disconnect")
        node.set_control(cid, 1)
    lost = _wait(
        lambda: (s := _status()) and s["camera"]["lost"] > before["camera"]["lost"] and s,
        timeout=GUARD_S,
        step=0.1,
    )
    tl["camera_lost_seen"] = time.monotonic()
    back = _wait(
        lambda: (
            (s := _status())
            and s["camera"]["reopens"] > before["camera"]["reopens"]
            and s["camera"]["state"] == "streaming"
            and s
        ),
        timeout=GUARD_S,
        step=0.1,
    )
    tl["camera_streaming_again"] = time.monotonic()
    mark = back["run"]["processed"] if back else 0
    again = _wait(
        lambda: (s := _status()) and s["run"]["processed"] > mark + 10 and s, timeout=GUARD_S
    )
    tl["tracking_again"] = time.monotonic()
    p2 = _running()
    out["disconnect"] = {
        "lost_status": lost["camera"] if lost else None,
        "back_status": back["camera"] if back else None,
        "processed_before": before["run"]["processed"],
        "processed_after": again["run"]["processed"] if again else None,
        "main_pid_before": pid,
        "main_pid_after": p2["MainPID"] if p2 else None,
        "restarts_after": p2["NRestarts"] if p2 else None,
        "camera_link": os.path.realpath("/dev/facear/camera"),
    }
    ctx.log(f"disconnect: {out['disconnect']}")

    # 4. a hung loop: SIGSTOP; the watchdog kills it, Restart=on-failure starts it again
    tl["sigstop"] = time.monotonic()
    os.kill(int(pid), signal.SIGSTOP)
    p3 = _wait(lambda: _running(old_pid=pid), timeout=300)
    tl["ready_after_restart"] = _mono(p3["ActiveEnterTimestampMonotonic"]) if p3 else None
    tl["exec_after_restart"] = _mono(p3["ExecMainStartTimestampMonotonic"]) if p3 else None
    journal = _journal()
    watchdog = [x for x in journal if "watchdog timeout" in x["message"].lower()]
    tl["watchdog_timeout"] = watchdog[0]["t"] if watchdog else None
    exited = [x for x in journal if "Main process exited" in x["message"]]
    tl["main_process_exited"] = exited[0]["t"] if exited else None
    out["watchdog"] = {
        "restarts": p3["NRestarts"] if p3 else None,
        "new_pid": p3["MainPID"] if p3 else None,
        "journal": [x for x in journal if x["t"] >= tl["sigstop"] - 1][:40],
        "exits": _exits([x for x in journal if x["t"] >= tl["sigstop"]]),
    }
    ctx.log(
        f"watchdog: {out['watchdog']['restarts']} restart(s), "
        f"timeout logged at {tl['watchdog_timeout']}, ready again at "
        f"{tl['ready_after_restart']}"
    )
    out["journal_tail"] = [f"{x['t']:.1f} {x['message']}" for x in journal[-60:]]
    return out
