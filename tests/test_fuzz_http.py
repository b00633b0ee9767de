"""Property-based fuzzing of the HTTP server's parsers (issue 14): the request head
(device/http_head.py), Host and Origin, the console's JSON body, and a few hundred raw
requests end to end over a socket. Each input gives what is documented and nothing else:
a parsed head or HttpError 4xx/505, a tuple or ValueError, an answer that is never 500,
within 2 s of CPU time and 500 MB. `make fuzz` runs many more examples."""

import json
import socket

import pytest
from fuzz_budget import Budget  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from device.web.console import parse_json_body  # noqa: E402
from device.web.http_head import Head, HttpError, parse_authority, parse_head, parse_origin  # noqa: E402
from device.web.http_server import HttpServer  # noqa: E402
from device.web.security import Guard, same_origin  # noqa: E402

HEAD_STATUSES = {400, 411, 413, 414, 417, 431, 505}
budget = Budget()


@pytest.fixture(scope="module", autouse=True)
def report():
    yield
    print("\n" + budget.table())


def check_head(name: str, data: bytes) -> None:
    with budget.example(name) as box:
        try:
            head = parse_head(data)
        except HttpError as e:
            assert e.status in HEAD_STATUSES, (e.status, data[:200])
            box["outcome"] = str(e.status)
            return
        assert isinstance(head, Head) and head.content_length >= 0
        assert head.target.startswith("/") and head.version in ((1, 0), (1, 1))
        box["outcome"] = "parsed"


@given(st.binary(max_size=20000))
def test_head_parser_on_any_bytes(data):
    check_head("HTTP head: any bytes", data)


# a request head from pieces that are mostly valid, so the deeper checks are reached
_token = st.text(st.sampled_from("GETPOSTHEADabc-!~"), min_size=1, max_size=8)
# valid pieces most of the time, so that most heads reach the checks after the first line
_methods = st.one_of(
    st.sampled_from(["GET", "POST", "HEAD", "PUT", "OPTIONS"]), _token, st.text(max_size=8)
)
_targets = st.one_of(
    st.sampled_from(["/", "/api/status", "/static/../x", "/?token=a"]),
    st.text(max_size=40).map(lambda t: "/" + t),
    st.sampled_from(["*", "x", "", "http://h/"]),
)
_versions = st.sampled_from(
    ["HTTP/1.1"] * 6 + ["HTTP/1.0", "HTTP/2.0", "HTTP/1.9", "HTTP/1", "http/1.1", "HTTP/11.1"]
)
_good_names = [
    "Host",
    "Content-Length",
    "Transfer-Encoding",
    "Expect",
    "Connection",
    "Origin",
    "Authorization",
    "Cookie",
    "X-Any",
    "content-length",
    "host",
]
_names = st.one_of(st.sampled_from(_good_names), st.text(max_size=12))
_lengths = st.one_of(
    st.integers(-(10**20), 10**20).map(str),
    st.sampled_from(["", "abc", "1,1", " 5", "0x10", "+5", "5 5", "1e3", "\u0663"]),
)
_values = st.one_of(
    _lengths,
    st.text(max_size=40),
    st.sampled_from(["chunked", "100-continue", "close", "keep-alive"]),
)
_seps = st.sampled_from([": "] * 8 + [":", " : ", "", ":\t"])
_eol = st.sampled_from(["\r\n"] * 4 + ["\n", "\r", "\r\r\n"])


@st.composite
def heads(draw) -> bytes:
    eol = draw(_eol)
    line = f"{draw(_methods)} {draw(_targets)} {draw(_versions)}"
    name = st.one_of(st.sampled_from(_good_names), st.sampled_from(_good_names), _names)
    headers = draw(st.lists(st.tuples(name, _values, _seps), max_size=12))
    text = line + eol + "".join(f"{n}{sep}{v}{eol}" for n, v, sep in headers) + eol
    return text.encode("utf-8", errors="surrogatepass")


@given(heads())
def test_head_parser_on_plausible_heads(data):
    check_head("HTTP head: plausible heads", data)


@given(st.text(max_size=80), st.text(max_size=80))
def test_host_and_origin_parsers(host, origin):
    with budget.example("Host / Origin headers") as box:
        for fn, arg in ((parse_authority, host), (parse_origin, origin)):
            try:
                fn(arg)
                box["outcome"] = "parsed"
            except ValueError:
                box.setdefault("outcome", "ValueError")
        assert same_origin(origin, host) in (True, False)


_json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda kids: (
        st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=4), kids, max_size=4)
    ),
    max_leaves=20,
)
_bodies = st.one_of(
    st.binary(max_size=2000),
    _json_values.map(lambda v: json.dumps(v).encode()),
    st.integers(1, 60000).map(lambda n: b"[" * n + b"]" * n),
    st.integers(1, 30000).map(lambda n: b'{"a":' * n + b"1" + b"}" * n),
)


@given(_bodies)
def test_json_body_parser(raw):
    with budget.example("console POST body (JSON)") as box:
        try:
            doc = parse_json_body(raw)
        except HttpError as e:
            assert e.status == 400
            box["outcome"] = "400"
            return
        assert isinstance(doc, dict)
        box["outcome"] = "object"


# -- end to end: raw requests over a socket to a server with the console's checks --------

TOKEN = "t" * 32


@pytest.fixture(scope="module")
def server():
    s = HttpServer("127.0.0.1", 0, request_timeout=0.3).start()
    s.add_check(Guard.build(TOKEN).check)
    s.route("/", lambda req: req.send(200, "page"))
    s.route("/api/status", lambda req: req.send_json({"ok": True}))
    s.route(
        "/api/post",
        lambda req: req.send_json(parse_json_body(req.body(64 * 1024))),
        methods=("POST",),
    )
    yield s
    s.stop()


def exchange(port: int, data: bytes) -> bytes:
    with socket.create_connection(("127.0.0.1", port), timeout=5) as c:
        try:
            c.sendall(data)
            c.shutdown(socket.SHUT_WR)
        except OSError:
            pass  # the server may have answered and closed before it was all sent
        chunks = []
        try:
            while chunk := c.recv(65536):
                chunks.append(chunk)
        except ConnectionResetError:
            pass
    return b"".join(chunks)


@st.composite
def requests(draw) -> bytes:
    method = draw(st.sampled_from(["GET", "POST", "HEAD", "PUT"]))
    path = draw(st.sampled_from(["/", "/api/status", "/api/post", "/nope"]))
    body = draw(_bodies.filter(lambda b: len(b) < 70000))
    declared = draw(st.one_of(st.just(str(len(body))), _lengths, st.none()))
    extra = draw(st.lists(st.tuples(_names, _values), max_size=4))
    hosts = ["Host: 127.0.0.1"] * 4 + ["Host: evil.example", "Host: [::1]x", "Host: a:b", ""]
    lines = [f"{method} {path} HTTP/1.1", draw(st.sampled_from(hosts))]
    if draw(st.booleans()):
        lines.append(f"Authorization: Bearer {draw(st.sampled_from([TOKEN, 'wrong']))}")
    lines.append(
        draw(
            st.sampled_from(
                ["Content-Type: application/json", "", "Origin: null", "Origin: http://127.0.0.1"]
            )
        )
    )
    if declared is not None:
        lines.append(f"Content-Length: {declared}")
    lines += [f"{n}: {v}" for n, v in extra]
    head = "\r\n".join(x for x in lines if x) + "\r\n\r\n"
    return head.encode("utf-8", errors="surrogatepass") + body


@settings(max_examples=max(30, settings.default.max_examples // 2))
@given(requests())
def test_raw_requests_end_to_end(server, data):
    with budget.example("HTTP requests end to end") as box:
        reply = exchange(server.port, data)
        assert reply.startswith(b"HTTP/1.1 "), (data[:300], reply[:200])
        status = int(reply[9:12])
        assert status != 500 and 200 <= status < 600, (data[:300], reply[:300])
        assert b"Traceback" not in reply
        box["outcome"] = str(status)
    assert server.stats()["active"] <= 1  # nothing stuck
