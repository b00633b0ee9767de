"""The one HTTP server: routes, checks, the MJPEG stream helper, and a real browser."""

import contextlib
import http.client
import logging
import os
import select
import shutil
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import GUARD_S, need_tool, wait_until

from device.web.http_server import HttpError, HttpServer, MjpegStream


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
    took = []
    for i in range(60):  # a publish that waited for the stuck client would never return
        t = time.perf_counter()
        stream.publish(noise[i % 4])
        took.append(time.perf_counter() - t)
        time.sleep(0.01)
    # publishing is a pointer swap, whatever the clients do: the median, as a preempted
    # publish on a loaded machine may take a time slice (the worst is printed)
    print(f"publish: median {np.median(took) * 1e3:.3f} ms, worst {max(took) * 1e3:.3f} ms")
    assert np.median(took) < 0.002, took  # 50 times what it takes on a quiet machine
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


@pytest.mark.slow  # a headless browser
def test_headless_chromium_shows_the_stream(tmp_path):
    """`facear render --live --sink mjpeg` opened by headless Chromium: a screenshot of
    the face."""
    chromium = CHROMIUM or need_tool("chromium", "chromium")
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
        deadline = time.monotonic() + GUARD_S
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
                chromium,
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


def test_requests_beyond_the_limit_get_503_and_the_server_serves_on():
    """max_connections requests are served at once (a thread each); one more is answered
    503 at once, and the server serves again when one ends."""
    server = HttpServer("127.0.0.1", 0, max_connections=2).start()
    release = threading.Event()
    entered = threading.Semaphore(0)

    def block(req):
        entered.release()
        release.wait(30)
        req.send(200, "done")

    server.route("/block", block)
    server.route("/hello", lambda req: req.send(200, "hi"))
    holders = [threading.Thread(target=get, args=(server, "/block")) for _ in range(2)]
    try:
        for t in holders:
            t.start()
        assert entered.acquire(timeout=GUARD_S) and entered.acquire(timeout=GUARD_S)
        status, headers, body = get(server, "/hello")
        assert status == 503 and headers["Retry-After"] == "1", body
        release.set()
        for t in holders:
            t.join(10)
        assert wait_until(lambda: server.stats()["active"] == 0)
        assert get(server, "/hello")[2] == b"hi"
        assert server.stats()["busy"] == 1
    finally:
        release.set()
        server.stop()


def test_anonymous_requests_get_at_most_half_the_threads():
    """Requests a check marks anonymous (the console's public page in token mode) may take
    half of max_connections; the rest stay for the others."""
    server = HttpServer("127.0.0.1", 0, max_connections=2).start()
    release = threading.Event()
    entered = threading.Semaphore(0)

    def block(req):
        entered.release()
        release.wait(30)
        req.send(200, "done")

    def mark(req):
        req.anonymous = req.path.startswith("/public")

    server.add_check(mark)
    server.route("/public", block, prefix=True)
    server.route("/private", lambda req: req.send(200, "private"))
    holder = threading.Thread(target=get, args=(server, "/public/a"))
    try:
        holder.start()
        assert entered.acquire(timeout=GUARD_S)
        assert get(server, "/public/b")[0] == 503
        assert get(server, "/private")[2] == b"private"
    finally:
        release.set()
        holder.join(10)
        server.stop()


def test_idle_connections_hold_no_thread_and_the_oldest_is_dropped():
    """Connections waiting for their request heads are read by one thread; past
    max_pending the oldest is closed, and a new client is served."""
    server = HttpServer("127.0.0.1", 0, max_connections=2, max_pending=3).start()
    server.route("/hello", lambda req: req.send(200, "hi"))
    idle = [socket.create_connection(("127.0.0.1", server.port), timeout=10) for _ in range(3)]
    try:
        assert wait_until(lambda: server.stats()["waiting"] == 3)
        assert get(server, "/hello")[2] == b"hi"  # its connection pushed out the oldest
        assert idle[0].recv(10) == b""  # closed, without an answer
        assert server.stats()["dropped_oldest"] >= 1
    finally:
        for s in idle:
            s.close()
        server.stop()


def exchange(server, data: bytes, linger: float = 10.0) -> bytes:
    """Send raw bytes, read until the server closes (or `linger` s of silence)."""
    with socket.create_connection(("127.0.0.1", server.port), timeout=linger) as s:
        s.sendall(data)
        chunks = []
        with contextlib.suppress(TimeoutError, ConnectionResetError):
            while chunk := s.recv(65536):
                chunks.append(chunk)
    return b"".join(chunks)


def status_of(reply: bytes) -> int:
    assert reply.startswith(b"HTTP/1.1 "), reply[:80]
    return int(reply.split(b" ", 2)[1])


@pytest.mark.parametrize(
    ("head", "status"),
    [
        (b"POST /echo HTTP/1.1\r\nHost: x\r\nContent-Length: -1\r\n\r\n", 400),
        (b"POST /echo HTTP/1.1\r\nHost: x\r\nContent-Length: abc\r\n\r\n", 400),
        (b"POST /echo HTTP/1.1\r\nHost: x\r\nContent-Length: 1, 1\r\n\r\nx", 400),
        (b"POST /echo HTTP/1.1\r\nHost: x\r\nContent-Length: 1\r\nContent-Length: 1\r\n\r\nx", 400),
        (b"POST /echo HTTP/1.1\r\nHost: x\r\nContent-Length: 99999999999999999\r\n\r\n", 413),
        (b"POST /echo HTTP/1.1\r\nHost: x\r\nContent-Length: 2000000\r\n\r\n", 413),
        (
            b"POST /echo HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: chunked\r\n\r\n"
            b"5\r\nhello\r\n0\r\n\r\n",
            411,
        ),
        (b"GET /echo HTTP/1.1\r\nHost: a\r\nHost: b\r\n\r\n", 400),
        (b"GET /echo HTTP/1.1\r\nHost: x\r\n folded\r\n\r\n", 400),
        (b"GET /echo HTTP/1.1\r\nHost x\r\n\r\n", 400),
        (b"GET /echo HTTP/2.0\r\nHost: x\r\n\r\n", 505),
        (b"GET echo HTTP/1.1\r\nHost: x\r\n\r\n", 400),
        (b"GET /echo\r\n\r\n", 400),
        (b"\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03\r\n\r\n", 400),  # TLS hello
        (b"GET /" + b"a" * 20000 + b" HTTP/1.1\r\n\r\n", 431),
        (b"POST /echo HTTP/1.1\r\nHost: x\r\nExpect: magic\r\n\r\n", 417),
    ],
)
def test_malformed_requests_are_4xx_never_500(server, head, status):
    server.route("/echo", lambda req: req.send(200, req.body()), methods=("GET", "POST"))
    reply = exchange(server, head)
    assert status_of(reply) == status, reply[:200]
    assert b"Traceback" not in reply
    ok = exchange(server, b"GET /echo HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
    assert ok.startswith(b"HTTP/1.1 200")


def test_keep_alive_pipelining_and_expect_continue(server):
    server.route("/echo", lambda req: req.send(200, req.body()), methods=("POST",))
    two = (
        b"POST /echo HTTP/1.1\r\nHost: x\r\nContent-Length: 3\r\n\r\nabc"
        b"POST /echo HTTP/1.1\r\nHost: x\r\nContent-Length: 2\r\nConnection: close"
        b"\r\n\r\nde"
    )
    reply = exchange(server, two)
    assert reply.count(b"HTTP/1.1 200") == 2 and reply.endswith(b"de"), reply
    with socket.create_connection(("127.0.0.1", server.port), timeout=10) as s:
        s.sendall(
            b"POST /echo HTTP/1.1\r\nHost: x\r\nContent-Length: 4\r\nExpect: 100-continue\r\n\r\n"
        )
        assert s.recv(100) == b"HTTP/1.1 100 Continue\r\n\r\n"
        s.sendall(b"wxyz")
        assert s.recv(1000).endswith(b"wxyz")


def test_a_body_cut_short_by_a_half_close_gets_400(server):
    """A client that sends fewer body bytes than its Content-Length and then stops sending
    (shutdown of its write side) still reads an answer: 400, not silence (the fuzzer's
    find)."""
    server.route("/echo", lambda req: req.send(200, req.body()), methods=("POST",))
    with socket.create_connection(("127.0.0.1", server.port), timeout=GUARD_S) as s:
        s.sendall(b"POST /echo HTTP/1.1\r\nHost: x\r\nContent-Length: 5\r\n\r\nab")
        s.shutdown(socket.SHUT_WR)
        reply = b"".join(iter(lambda: s.recv(65536), b""))
    assert status_of(reply) == 400 and b"2 of 5 bytes" in reply, reply


def test_the_deadline_covers_the_whole_request_not_each_read():
    """A client sending its head (or body) a byte at a time is cut off once the request's
    deadline passes, however steadily it sends; it gets 408."""
    server = HttpServer("127.0.0.1", 0, request_timeout=1.0).start()
    server.route("/echo", lambda req: req.send(200, req.body()), methods=("POST",))
    try:
        for text in (
            b"GET /echo HTTP/1.1\r\nHost: x\r\nX-Pad: " + b"a" * 400,
            b"POST /echo HTTP/1.1\r\nHost: x\r\nContent-Length: 400\r\n\r\n" + b"a" * 400,
        ):
            with socket.create_connection(("127.0.0.1", server.port), timeout=10) as s:
                got = b""
                for i in range(len(text)):  # one byte every 20 ms: 8 s for all of it
                    try:
                        s.sendall(text[i : i + 1])
                    except (BrokenPipeError, ConnectionResetError):
                        break
                    if select.select([s], [], [], 0.02)[0]:
                        got = s.recv(1000)
                        break
                assert i < len(text) - 1, "the server waited for all of it"
                assert status_of(got) == 408, got
        assert server.stats()["timed_out"] >= 1
    finally:
        server.stop()


def test_a_client_that_goes_away_leaves_no_traceback(server, caplog, capfd):
    stream = MjpegStream()
    server.route("/stream.mjpg", stream.handle)
    server.route("/echo", lambda req: req.send(200, req.body()), methods=("POST",))
    stream.publish(np.zeros((480, 640, 3), np.uint8))
    caplog.set_level(logging.DEBUG, logger="device.http_server")
    for text in (
        b"GET /stream.mjpg HTTP/1.1\r\nHost: x\r\n\r\n",
        b"POST /echo HTTP/1.1\r\nHost: x\r\nContent-Length: 100\r\n\r\nab",
        b"GET /stre",
    ):
        s = socket.create_connection(("127.0.0.1", server.port), timeout=10)
        s.sendall(text)
        time.sleep(0.1)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        s.close()  # a reset, not a clean close
    for _ in range(3):
        stream.publish(np.zeros((480, 640, 3), np.uint8))
    assert wait_until(lambda: server.stats()["active"] == 0)
    assert get(server, "/echo", "POST")[0] == 200
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING or r.exc_info]
    assert "Traceback" not in capfd.readouterr().err


def test_host_and_origin_are_parsed_exactly():
    from device.web.http_head import parse_authority
    from device.web.security import same_origin

    assert parse_authority("Example.local:8080") == ("example.local", 8080)
    assert parse_authority("[::1]:80") == ("::1", 80)
    assert parse_authority("10.0.0.2") == ("10.0.0.2", None)
    for bad in (
        "[::1]x",
        "[::1",
        "127.0.0.1:abc",
        "a:1:2",
        "127.0.0.1:0",
        "h:99999",
        "a b",
        "user@host",
        "host/path",
        "",
        ":80",
        "[evil.com]",
        "a..b",
    ):
        with pytest.raises(ValueError):
            parse_authority(bad)
    assert same_origin("http://127.0.0.1:8080", "127.0.0.1:8080")
    assert same_origin("http://localhost", "localhost:80")
    assert same_origin("https://dev.local", "dev.local:443")
    for origin, host in (
        ("http://127.0.0.1:8081", "127.0.0.1:8080"),
        ("http://127.0.0.1", "127.0.0.1:8080"),
        ("http://127.0.0.1:8080/x", "127.0.0.1:8080"),
        ("ftp://127.0.0.1:8080", "127.0.0.1:8080"),
        ("null", "127.0.0.1:8080"),
        ("http://evil@127.0.0.1:8080", "127.0.0.1:8080"),
        ("http://127.0.0.1:8080", "127.0.0.1:8080:1"),
    ):
        assert not same_origin(origin, host), (origin, host)
