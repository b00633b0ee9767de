"""The one HTTP server: routes, checks, the MJPEG stream helper, and a real browser."""

import http.client
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import wait_until

from device.http_server import HttpError, HttpServer, MjpegStream


@pytest.fixture
def server():
    s = HttpServer("127.0.0.1", 0).start()
    yield s
    s.stop()


def get(server, path, method="GET", headers=None):
    c = http.client.HTTPConnection("127.0.0.1", server.port, timeout=5)
    c.request(method, path, headers=headers or {})
    r = c.getresponse()
    body = r.read()
    c.close()
    return r.status, dict(r.getheaders()), body


def test_routes_404_405_prefix_and_checks(server):
    server.route("/hello", lambda req: req.send(200, f"hi {req.query.get('name', '')}"))
    server.route("/api", lambda req: req.send_json({"path": req.path}), prefix=True)
    server.route("/post", lambda req: req.send(201, req.body()), methods=("POST",))
    assert get(server, "/hello?name=x")[2] == b"hi x"
    assert get(server, "/api/a/b")[2] == b'{"path": "/api/a/b"}'
    assert get(server, "/nope")[0] == 404
    status, headers, _ = get(server, "/post")
    assert status == 405 and headers["Allow"] == "POST"
    assert get(server, "/hello", "HEAD")[0] == 200

    def host_check(req):
        if req.headers.get("Host", "").split(":")[0] not in ("127.0.0.1", "localhost"):
            raise HttpError(403, "bad host")

    server.add_check(host_check)
    assert get(server, "/hello")[0] == 200
    assert get(server, "/hello", headers={"Host": "evil.example"})[0] == 403
    with pytest.raises(ValueError, match="twice"):
        server.route("/hello", lambda req: None)


def test_handler_errors_are_500_and_the_server_lives(server):
    def broken(req):
        raise RuntimeError("bug")

    server.route("/broken", broken)
    server.route("/ok", lambda req: req.send(200, "ok"))
    assert get(server, "/broken")[0] == 500
    assert get(server, "/ok")[2] == b"ok"


def test_binds_loopback_by_default():
    s = HttpServer(port=0).start()
    try:
        assert s.host == "127.0.0.1"
        assert s._httpd.server_address[0] == "127.0.0.1"
        assert s.url("/x") == f"http://127.0.0.1:{s.port}/x"
    finally:
        s.stop()


def read_parts(sock_file, n):
    """n JPEG parts from a multipart/x-mixed-replace body."""
    parts = []
    while len(parts) < n:
        line = sock_file.readline()
        if not line:
            break
        if line.startswith(b"Content-Length:"):
            length = int(line.split(b":")[1])
            sock_file.readline()
            parts.append(sock_file.read(length))
    return parts


def test_mjpeg_stream_serves_newest_frames(server):
    stream = MjpegStream(quality=80)
    server.route("/stream.mjpg", stream.handle)
    server.route("/frame.jpg", stream.handle_snapshot)
    assert get(server, "/frame.jpg")[0] == 503
    img = np.zeros((48, 64, 3), np.uint8)
    stream.publish(img)
    status, headers, body = get(server, "/frame.jpg")
    assert status == 200 and headers["Content-Type"] == "image/jpeg" and body[:2] == b"\xff\xd8"
    sock = socket.create_connection(("127.0.0.1", server.port), timeout=5)
    sock.sendall(b"GET /stream.mjpg HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
    f = sock.makefile("rb")
    assert f.readline().startswith(b"HTTP/1.1 200")
    head = b""
    while not head.endswith(b"\r\n\r\n"):
        head += f.readline()
    assert b"multipart/x-mixed-replace; boundary=facearframe" in head
    for v in (50, 100, 150):
        time.sleep(0.05)
        stream.publish(np.full((48, 64, 3), v, np.uint8))
    parts = read_parts(f, 2)
    assert len(parts) == 2 and all(p[:2] == b"\xff\xd8" for p in parts)
    sock.close()


def test_slow_client_never_blocks_the_producer(server):
    stream = MjpegStream(quality=95)
    server.route("/stream.mjpg", stream.handle)
    rng = np.random.default_rng(0)
    noise = [rng.integers(0, 255, (480, 640, 3), dtype=np.uint8) for _ in range(4)]
    stream.publish(noise[0])
    stalled = socket.create_connection(("127.0.0.1", server.port), timeout=5)
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled.sendall(b"GET /stream.mjpg HTTP/1.1\r\nHost: x\r\n\r\n")  # and never reads
    time.sleep(0.3)
    worst = 0.0
    for i in range(60):
        t = time.perf_counter()
        stream.publish(noise[i % 4])
        worst = max(worst, time.perf_counter() - t)
        time.sleep(0.01)
    assert worst < 0.01, worst  # publishing is a pointer swap, whatever the clients do
    # a second client still gets fresh frames while the first is stuck
    c = socket.create_connection(("127.0.0.1", server.port), timeout=5)
    c.sendall(b"GET /stream.mjpg HTTP/1.1\r\nHost: x\r\n\r\n")
    f = c.makefile("rb")
    stream.publish(noise[1])
    assert len(read_parts(f, 1)) == 1
    assert stream.clients == 2
    c.close()
    stalled.close()


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(
    CHROMIUM is None and not os.environ.get("CI"),
    reason="chromium not installed (scripts/apt-test.txt installs it)",
)
def test_headless_chromium_shows_the_stream(tmp_path):
    """`facear render --live --sink mjpeg` opened by headless Chromium: a screenshot of
    the face."""
    assert CHROMIUM, "chromium is in scripts/apt-test.txt: setup should install it"
    import cv2

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "device",
            "render",
            "--live",
            "--sink",
            "mjpeg",
            "--port",
            str(port),
            "--size",
            "480x360",
            "--seconds",
            "40",
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        url = None
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and url is None:
            line = proc.stderr.readline()
            if "stream at" in line:
                url = line.split("stream at", 1)[1].strip()
        assert url == f"http://127.0.0.1:{port}/stream.mjpg"
        shot = tmp_path / "stream.png"
        profile = tmp_path / "profile"
        profile.mkdir()
        subprocess.run(
            [
                CHROMIUM,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                f"--user-data-dir={profile}",
                "--window-size=640,480",
                "--timeout=4000",
                f"--screenshot={shot}",
                url,
            ],
            capture_output=True,
            timeout=90,
        )
        assert shot.exists(), "chromium wrote no screenshot"
        keep = os.environ.get("FACEAR_SCREENSHOT")
        if keep:
            Path(keep).write_bytes(shot.read_bytes())
        img = cv2.imread(str(shot))[:, :, ::-1].astype(int)
        assert img.shape[:2] == (480, 640)
        # the stream's 480x360 frame, centred: skin-coloured pixels in the middle of it
        mid = img[150:330, 220:420]
        skin = (mid[..., 0] > 150) & (mid[..., 0] > mid[..., 2] + 30)
        assert skin.mean() > 0.3, skin.mean()
        # and the dark page around the image
        assert img[5:40, 5:40].mean() < 40
    finally:
        proc.terminate()
        proc.wait(10)


def test_connections_beyond_the_limit_are_closed_and_the_server_serves_on():
    server = HttpServer("127.0.0.1", 0, max_connections=2).start()
    server.route("/hello", lambda req: req.send(200, "hi"))
    idle = [socket.create_connection(("127.0.0.1", server.port)) for _ in range(2)]
    try:
        time.sleep(0.3)  # both accepted, each holding a thread
        extra = socket.create_connection(("127.0.0.1", server.port), timeout=5)
        extra.sendall(b"GET /hello HTTP/1.1\r\nHost: x\r\n\r\n")
        try:
            answer = extra.recv(100)
        except ConnectionResetError:
            answer = b""
        assert answer == b""  # closed without an answer
        extra.close()
        idle.pop().close()

        def answered() -> bool:  # once the closed connection's thread has let go
            try:
                return get(server, "/hello")[0] == 200
            except (OSError, http.client.HTTPException):
                return False

        assert wait_until(answered, 5)
    finally:
        for s in idle:
            s.close()
        server.stop()
