"""The systemd notify protocol against a real AF_UNIX datagram socket (what systemd binds and
passes as $NOTIFY_SOCKET), in the file system and in the abstract namespace."""

import os
import socket

import pytest
from helpers import GUARD_S

from device.service.notify import Notifier, NotifyListener


@pytest.fixture
def listener(tmp_path):
    lst = NotifyListener(str(tmp_path / "notify.sock"))
    yield lst
    lst.close()


def test_ready_status_watchdog_stopping_arrive_as_datagrams_from_this_pid(listener):
    n = Notifier.from_env({"NOTIFY_SOCKET": listener.path})
    assert n.enabled and n.watchdog_interval is None  # no WATCHDOG_USEC: no watchdog
    assert n.ready("12.0 fps, face yes")
    assert n.watchdog()
    assert n.status("line one\nline two")  # a value is one line
    assert n.reloading()
    assert n.stopping("stopping (SIGTERM)")
    assert listener.wait_for("STOPPING", "1", timeout=GUARD_S)
    got = [m.fields for m in listener.messages]
    assert got[0] == {"READY": "1", "STATUS": "12.0 fps, face yes"}
    assert got[1] == {"WATCHDOG": "1"}
    assert got[2] == {"STATUS": "line one line two"}
    assert got[3]["RELOADING"] == "1" and int(got[3]["MONOTONIC_USEC"]) > 0
    assert got[4] == {"STOPPING": "1", "STATUS": "stopping (SIGTERM)"}
    # systemd's NotifyAccess=main checks the sender's pid from the socket credentials
    assert all(m.pid == os.getpid() for m in listener.messages)
    assert listener.messages[0].raw == b"READY=1\nSTATUS=12.0 fps, face yes"


def test_abstract_namespace_socket():
    name = f"@facear-test-notify-{os.getpid()}"
    lst = NotifyListener(name)
    try:
        assert Notifier.from_env({"NOTIFY_SOCKET": name}).ready()
        assert lst.wait_for("READY", "1", timeout=GUARD_S) is not None
    finally:
        lst.close()


def test_watchdog_interval_is_half_the_timeout_and_only_for_this_process(listener):
    env = {"NOTIFY_SOCKET": listener.path, "WATCHDOG_USEC": "3000000"}
    assert Notifier.from_env(env).watchdog_interval == 1.5
    env["WATCHDOG_PID"] = str(os.getpid())
    assert Notifier.from_env(env).watchdog_interval == 1.5
    env["WATCHDOG_PID"] = "1"  # meant for another process
    assert Notifier.from_env(env).watchdog_interval is None
    env = {"NOTIFY_SOCKET": listener.path, "WATCHDOG_USEC": "soon"}
    assert Notifier.from_env(env).watchdog_interval is None
    # a long known wait raises the timeout (WATCHDOG_USEC=), then it is set back
    n = Notifier.from_env({"NOTIFY_SOCKET": listener.path, "WATCHDOG_USEC": "3000000"})
    assert n.extend_watchdog(180) and n.restore_watchdog()
    assert listener.wait_for("WATCHDOG_USEC", "3000000", timeout=GUARD_S)
    assert [m.fields for m in listener.with_key("WATCHDOG_USEC")] == [
        {"WATCHDOG": "1", "WATCHDOG_USEC": "180000000"},
        {"WATCHDOG": "1", "WATCHDOG_USEC": "3000000"},
    ]
    assert Notifier.from_env({"NOTIFY_SOCKET": listener.path}).extend_watchdog(9) is False


def test_outside_systemd_everything_is_a_no_op():
    n = Notifier.from_env({})
    assert not n.enabled and n.watchdog_interval is None
    assert n.ready() is False and n.watchdog() is False and n.stopping() is False
    assert Notifier.from_env({"NOTIFY_SOCKET": "relative/path"}).enabled is False


def test_a_vanished_socket_never_raises(tmp_path, caplog):
    lst = NotifyListener(str(tmp_path / "gone.sock"))
    n = Notifier.from_env({"NOTIFY_SOCKET": lst.path})
    assert n.ready()
    lst.close()  # systemd went away (or the path is wrong)
    assert n.watchdog() is False
    assert n.watchdog() is False
    assert sum("gone.sock" in r.message for r in caplog.records if r.levelname == "WARNING") == 1


def test_a_full_socket_buffer_drops_instead_of_blocking(tmp_path):
    path = str(tmp_path / "full.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)  # bound, never read: the queue fills
    try:
        n = Notifier.from_env({"NOTIFY_SOCKET": path})
        results = [n.status("x" * 1000) for _ in range(2000)]
        assert results[0] is True and results[-1] is False  # dropped, not blocked
    finally:
        sock.close()
