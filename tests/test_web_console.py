"""The web console over plain HTTP, as scripts and browsers use it: the real `facear run
--web 0.0.0.0:PORT` process on the synthetic face video (reachable from the network, so a
token is required), its API, its SSE weights, its camera view and rendered-face streams,
calibration and reset, and the refusals: missing or wrong tokens, cross-site POSTs, foreign
Host headers (DNS rebinding), path traversal."""

import http.client
import json
import os
import socket
import stat
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from helpers import GUARD_S, WebService, require, wait_until

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def service(tmp_path_factory, calib_test_video):
    svc = WebService(tmp_path_factory.mktemp("web"), calib_test_video, host="0.0.0.0")
    yield svc
    assert svc.stop() == 0, svc.log()


def request(svc, method, path, body=None, headers=None, token=True):
    h = {"Host": f"127.0.0.1:{svc.port}", **(headers or {})}
    if token and svc.token:
        h.setdefault("Authorization", f"Bearer {svc.token}")
    conn = http.client.HTTPConnection("127.0.0.1", svc.port, timeout=10)
    conn.request(method, path, body=body, headers=h)
    r = conn.getresponse()
    data = r.read()
    conn.close()
    return r.status, dict(r.getheaders()), data


def raw(svc, text: bytes) -> bytes:
    """A request sent byte for byte (no client normalising the path)."""
    with socket.create_connection(("127.0.0.1", svc.port), timeout=10) as s:
        s.sendall(text)
        chunks = []
        while chunk := s.recv(65536):
            chunks.append(chunk)
    return b"".join(chunks)


def stream(svc, path, until, token=True):
    """Read a streaming response until `until(bytes so far)` says enough (GUARD_S at most,
    against a hang: what is read, not how long, decides); (status, headers, bytes)."""
    s = socket.create_connection(("127.0.0.1", svc.port), timeout=GUARD_S)
    auth = f"Authorization: Bearer {svc.token}\r\n" if token and svc.token else ""
    s.sendall(f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{svc.port}\r\n{auth}\r\n".encode())
    data = b""
    end = time.monotonic() + GUARD_S
    while time.monotonic() < end and not until(data):
        try:
            chunk = s.recv(65536)
        except TimeoutError:
            break
        if not chunk:
            break
        data += chunk
    s.close()
    head, _, body = data.partition(b"\r\n\r\n")
    status = int(head.split(b" ")[1])
    return status, head.decode(), body


def status(svc):
    code, _, body = request(svc, "GET", "/api/status")
    assert code == 200, body
    return json.loads(body)


def has_jpeg(body: bytes) -> bool:
    """A whole JPEG (start and end markers) is in `body`."""
    start = body.find(b"\xff\xd8")
    return start >= 0 and body.find(b"\xff\xd9", start) >= 0


def first_jpeg(body: bytes) -> np.ndarray:
    start = body.index(b"\xff\xd8")
    end = body.index(b"\xff\xd9", start) + 2
    image = cv2.imdecode(np.frombuffer(body[start:end], np.uint8), cv2.IMREAD_COLOR)
    assert image is not None
    return image


def test_page_is_public_and_the_api_needs_the_token(service):
    code, headers, body = request(service, "GET", "/", token=False)
    assert code == 200 and b"FaceAR device" in body and b"/static/app.js" in body
    assert headers["X-Frame-Options"] == "DENY"
    for path in ("/static/app.js", "/static/app.css", "/favicon.ico"):
        assert request(service, "GET", path, token=False)[0] == 200, path
    for path in ("/api/status", "/api/events", "/camera.mjpg", "/stream.mjpg", "/api/health"):
        code, headers, body = request(service, "GET", path, token=False)
        assert code == 401 and b"facear web-token" in body, path
        assert headers["WWW-Authenticate"].startswith("Bearer")
    code, _, body = request(
        service, "GET", "/api/status", headers={"Authorization": "Bearer not-the-token"}
    )
    assert code == 403 and body == b"wrong token\n"
    doc = status(service)
    assert doc["state"] == "running" and doc["web"]["token_required"] is True
    assert doc["camera"]["state"] == "streaming"


def test_token_file_log_and_web_token_command(service):
    path = service.state / "web-token"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert f"?token={service.token}" in service.log()  # the log shows the address
    cmd = [sys.executable, "-m", "device", "web-token", "--config", str(service.config)]
    out = subprocess.run([*cmd, "--json"], cwd=ROOT, capture_output=True, text=True, check=True)
    doc = json.loads(out.stdout)
    assert doc["token"] == service.token and doc["url"].endswith(
        f":{service.port}/?token={service.token}"
    )
    qr = subprocess.run([*cmd, "--qr"], cwd=ROOT, capture_output=True, text=True, check=True)
    assert service.token in qr.stdout and "\u2588" in qr.stdout  # block characters
    missing = subprocess.run(
        [*cmd[:-2], "--state-dir", str(service.folder / "nothing")],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert missing.returncode == 2 and "no token yet" in missing.stderr
    as_json = subprocess.run(
        [*cmd[:-2], "--state-dir", str(service.folder / "nothing"), "--json"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert as_json.returncode == 2, as_json.stderr
    doc = json.loads(as_json.stdout)  # a script gets JSON either way
    assert doc["token"] is None and doc["url"] is None and "no token yet" in doc["error"]


def test_web_token_shows_the_port_the_service_listens_on(service, tmp_path):
    """A config that says nothing of the port (8080 by default) and the state folder of a
    service started with --web on another port: the address is the service's."""
    other = tmp_path / "config.toml"
    other.write_text(f'[service]\nstate_dir = "{service.state}"\n')
    cmd = [sys.executable, "-m", "device", "web-token", "--config", str(other), "--json"]
    doc = json.loads(
        subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True).stdout
    )
    assert service.port != 8080
    assert doc["url"].endswith(f":{service.port}/?token={service.token}"), doc


def test_token_in_the_address_becomes_a_cookie(service):
    code, headers, _ = request(service, "GET", f"/?token={service.token}", token=False)
    assert code == 303 and headers["Location"] == "/"
    cookie = headers["Set-Cookie"]
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
    jar = cookie.split(";")[0]
    code, _, body = request(service, "GET", "/api/status", headers={"Cookie": jar}, token=False)
    assert code == 200 and json.loads(body)["state"] == "running"
    assert request(service, "GET", "/?token=wrong", token=False)[0] == 403


def events(body: bytes, kind: str) -> list[str]:
    """The complete server-sent events of `kind` in `body`."""
    blocks = body.decode(errors="replace").split("\n\n")[:-1]  # the last may be partial
    return [b for b in blocks if b.startswith(f"event: {kind}")]


def test_events_carry_moving_weights_at_10_hz(service):
    """The weights stream continuously (web.events_hz = 15): 30 sample events and 2 status
    events are waited for (load only makes that take longer), and they come no faster
    than events_hz (an upper bound on the count by the time it took)."""
    t0 = time.monotonic()
    code, head, body = stream(
        service,
        "/api/events",
        lambda b: len(events(b, "sample")) >= 30 and len(events(b, "status")) >= 2,
    )
    elapsed = time.monotonic() - t0
    assert code == 200 and "text/event-stream" in head
    samples = [json.loads(block.split("data: ", 1)[1]) for block in events(body, "sample")]
    statuses = events(body, "status")
    print(f"SSE: {len(samples) / elapsed:.1f} weight updates/s, {len(statuses)} status events")
    assert len(samples) >= 30 and len(statuses) >= 2, "weights must stream continuously"
    assert len(samples) <= 15 * elapsed + 2, (len(samples), elapsed)
    faces = [s["weights"] for s in samples if s["face"]]
    moved = {n: max(w[n] for w in faces) - min(w[n] for w in faces) for n in faces[0]}
    assert max(moved.values()) > 0.05, f"the synthetic face pulls faces: bars must move {moved}"
    assert set(samples[-1]["rotation"]) == {"pitch", "yaw", "roll"}
    assert samples[-1]["calibration"]["state"] in ("defaults", "calibrated", "calibrating")


def test_camera_view_has_the_landmarks_drawn(service):
    code, head, body = stream(service, "/camera.mjpg", has_jpeg)
    assert code == 200 and "multipart/x-mixed-replace" in head
    frame = first_jpeg(body)  # BGR
    assert frame.shape[:2] == (480, 640)
    b, g, r = (frame[:, :, i].astype(int) for i in range(3))
    green = (g > 150) & (g > r + 60) & (g > b + 40)  # landmark dots and contours
    assert green.sum() > 200, "landmarks are drawn over the camera frame"
    # in colour, as the camera gives it (the astronaut's orange suit and skin), not grey
    warm = (r > b + 40).mean()
    assert warm > 0.05, f"{warm:.3f} of the view is warm: the frame is shown grey"


def test_rendered_face_stream(service):
    doc = status(service)
    require(
        not doc["render"].get("error"),
        f"no OpenGL here: {doc['render'].get('error')} (apt-get install libegl1 libgl1-mesa-dri)",
    )
    assert doc["web"]["face_stream"] == "/stream.mjpg"
    code, _, body = stream(service, "/stream.mjpg", has_jpeg)
    assert code == 200
    face = first_jpeg(body)
    assert face.shape[:2] == (480, 640) and face.std() > 10  # a shaded face, not blank


def test_calibrate_from_a_script_then_reset(service):
    before = status(service)["calibration"]
    assert request(service, "GET", "/api/calibrate")[0] == 405  # changes happen by POST only
    assert (
        request(
            service,
            "POST",
            "/api/calibrate",
            b"{}",
            token=False,
            headers={"Content-Type": "application/json"},
        )[0]
        == 401
    )
    code, _, body = request(
        service, "POST", "/api/calibrate", b"{}", headers={"Content-Type": "application/json"}
    )
    assert code == 202 and json.loads(body)["accepted"] is True
    code, _, body = request(service, "POST", "/api/calibrate")  # a token header, no body
    assert code == 409 and json.loads(body)["accepted"] is False
    seen = []
    assert wait_until(
        lambda: seen.append(status(service)["calibration"]) or seen[-1]["takes"] > before["takes"],
        60,
        0.3,
    ), seen[-1]
    progress = [c["collected"] for c in seen if c["state"] == "calibrating"]
    assert progress == sorted(progress) and seen[-1]["state"] == "calibrated"
    saved = service.state / "calibration.json"
    assert wait_until(saved.exists)
    code, _, body = request(service, "GET", "/api/calibration")
    doc = json.loads(body)
    assert code == 200 and doc["state"] == "calibrated" and doc["calibration"]["samples"] == 60
    assert "lip_gap" in doc["calibration"]["shapes"]  # the default profile on the mesh

    code, _, body = request(service, "POST", "/api/calibration/reset")
    assert code == 200 and json.loads(body)["reset"] is True
    assert wait_until(lambda: status(service)["calibration"]["state"] == "defaults")
    assert not saved.exists() and (service.state / "calibration.json.previous").exists()
    assert json.loads(request(service, "GET", "/api/calibration")[2])["source"] == "defaults"


def test_cross_site_posts_are_refused(service):
    jar = {"Cookie": f"facear_token={service.token}"}
    cases = {
        "Origin": {"Origin": "http://evil.example", "Content-Type": "application/json", **jar},
        "Sec-Fetch-Site": {
            "Sec-Fetch-Site": "cross-site",
            "Content-Type": "application/json",
            **jar,
        },
        "form": {"Content-Type": "application/x-www-form-urlencoded", **jar},
    }
    for name, headers in cases.items():
        code, _, body = request(service, "POST", "/api/calibrate", b"a=1", headers, token=False)
        assert code in (403, 415), (name, code, body)
    assert status(service)["calibration"]["state"] != "calibrating"


def test_foreign_host_header_is_refused_even_with_the_token(service):
    code, _, body = request(service, "GET", "/api/status", headers={"Host": "rebind.evil:80"})
    assert code == 403 and b"web.allowed_hosts" in body
    assert request(service, "GET", "/api/status", headers={"Host": "localhost"})[0] == 200


@pytest.mark.parametrize(
    "path",
    [
        "/static/../../../../etc/passwd",
        "/static/..%2f..%2f..%2fetc%2fpasswd",
        "/static/%2e%2e/%2e%2e/etc/passwd",
        "/static/",
        "/static",
        "/../device/web/console.py",
        "/static/app.js/../../console.py",
    ],
)
def test_no_traversal_no_listing(service, path):
    reply = raw(
        service, f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n".encode()
    )
    assert reply.split(b" ")[1] in (b"401", b"404"), reply[:200]  # refused, nothing listed
    assert b"root:" not in reply and b"import" not in reply


def test_bad_requests_get_short_answers_not_tracebacks(service):
    code, _, body = request(
        service,
        "POST",
        "/api/calibrate",
        b"{not json",
        headers={"Content-Type": "application/json"},
    )
    assert code == 400 and b"Traceback" not in body and len(body) < 200
    code, _, body = request(service, "GET", "/nowhere")
    assert code == 404 and b"Traceback" not in body
    assert request(service, "GET", "/api/health")[0] == 200


def test_an_authenticated_client_is_served_while_100_slow_sockets_trickle(service):
    """100 unauthenticated sockets send their request heads a byte at a time and never
    finish (each reopened when the server drops it); an authenticated client polling
    /api/status meanwhile gets every answer. The figures: `facear bench web --slow-clients
    100`."""
    from device.cli.bench_web import SlowClients, StatusPoller

    def http() -> dict:
        return status(service)["web"]["http"]

    def processed() -> tuple[int, float]:
        return status(service)["run"]["processed"], time.monotonic()

    p0 = processed()
    slow = SlowClients(service.port, 100, interval=0.5)
    poller = StatusPoller(service.port, service.token, interval=0.1)
    slow.start()
    try:
        assert wait_until(lambda: slow.open == 100 and http()["waiting"] >= 100), http()
        p1 = processed()
        poller.start()
        assert wait_until(lambda: len(poller.results) >= 30), poller.results
        p2 = processed()
        waiting = http()["waiting"]
    finally:
        poller.stop.set()
        slow.stop.set()
        poller.join(70)
        slow.join(10)
    summary = poller.summary()
    fps = [(b[0] - a[0]) / (b[1] - a[1]) for a, b in ((p0, p1), (p1, p2))]
    print(
        f"slow sockets: {slow.open} open, {slow.sent} bytes trickled; /api/status "
        f"{summary['ok']}/{summary['answers']} answered 200, worst {summary['worst_ms']:.0f} ms;"
        f" tracking {fps[0]:.1f} fps before, {fps[1]:.1f} during"
    )
    assert waiting >= 100  # they were all still held open while it was served
    assert summary["ok"] == summary["answers"] >= 30, poller.results


def test_loopback_console_needs_no_token(tmp_path, calib_test_video):
    svc = WebService(tmp_path, calib_test_video, config="[web]\nface_stream = false\n")
    try:
        assert svc.token is None and not (svc.state / "web-token").exists()
        doc = status(svc)
        assert doc["web"]["token_required"] is False and doc["web"]["face_stream"] is None
        code, _, _ = request(
            svc, "POST", "/api/calibrate", b"{}", headers={"Content-Type": "application/json"}
        )
        assert code == 202
        # a page on another site still cannot make the browser post to it
        code, _, _ = request(
            svc,
            "POST",
            "/api/calibration/reset",
            b"{}",
            headers={"Origin": "http://evil.example", "Content-Type": "application/json"},
        )
        assert code == 403
    finally:
        assert svc.stop() == 0, svc.log()
    assert "loopback only: no token needed" in svc.log()


def test_port_in_use_keeps_tracking(tmp_path, calib_test_video):
    """A console that cannot bind is reported; the service tracks on."""
    blocker = socket.socket()
    blocker.bind(("127.0.0.1", 0))
    blocker.listen()
    port = blocker.getsockname()[1]
    cfg = tmp_path / "c.toml"
    cfg.write_text(f"[web]\nenabled = true\nface_stream = false\n[http]\nport = {port}\n")
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "device",
            "run",
            "--config",
            str(cfg),
            "--camera",
            str(calib_test_video),
            "--duration",
            "4",
            "--stats",
            str(tmp_path / "s.json"),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    blocker.close()
    assert out.returncode == 0, out.stderr
    assert f"http server on 127.0.0.1:{port}" in out.stderr and "web console" in out.stderr
    assert json.loads((tmp_path / "s.json").read_text())["run"]["processed"] > 0


def test_sighup_turns_the_console_on_and_off(tmp_path, calib_test_video):
    import signal

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg = tmp_path / "c.toml"
    base = f'[service]\ncalibrate_at_start = "never"\n[http]\nport = {port}\n'
    cfg.write_text(base + "[web]\nenabled = false\n")
    log = tmp_path / "run.log"

    def health() -> int | None:
        try:
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=2)
            conn.request("GET", "/api/health")
            return conn.getresponse().status
        except OSError:
            return None

    with open(log, "w") as out:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "device",
                "run",
                "--config",
                str(cfg),
                "--camera",
                str(calib_test_video),
                "--loop",
            ],
            cwd=ROOT,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    try:
        assert wait_until(lambda: "ready in" in log.read_text()), log.read_text()
        assert health() is None
        cfg.write_text(base + "[web]\nenabled = true\nface_stream = false\n")
        proc.send_signal(signal.SIGHUP)
        assert wait_until(lambda: health() == 200), log.read_text()
        cfg.write_text(base + "[web]\nenabled = false\n")
        proc.send_signal(signal.SIGHUP)
        assert wait_until(lambda: health() is None), log.read_text()
    finally:
        proc.terminate()
        assert proc.wait(GUARD_S) == 0


def test_a_bad_token_file_turns_the_console_off_and_says_why(tmp_path, calib_test_video):
    from device.service.control import request as control

    state = tmp_path / "state"
    state.mkdir()
    (state / "web-token").write_text("short\n")  # not a token: the service must not guess
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    sock = tmp_path / "control.sock"
    log = tmp_path / "run.log"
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
                "--state-dir",
                str(state),
                "--control-socket",
                str(sock),
                "--web",
                f"0.0.0.0:{port}",
            ],
            cwd=ROOT,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    try:
        assert wait_until(lambda: "ready in" in log.read_text()), log.read_text()
        web = control(sock, {"cmd": "status"})["status"]["web"]
        assert web["enabled"] and "not a token" in web["error"], web
        assert web["url"] is None and (state / "web-token").read_text() == "short\n"
    finally:
        proc.terminate()
        assert proc.wait(GUARD_S) == 0
