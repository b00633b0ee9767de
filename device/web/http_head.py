"""The HTTP/1.1 request head, parsed: a pure function of the bytes a client sent.

`parse_head(data)` returns a `Head` or raises `HttpError` with the status to answer (400,
411, 413, 414, 417, 431 or 505) and a short reason; it never raises anything else, whatever
the bytes (tests/test_fuzz_http.py). What it refuses:

- a request line that is not `METHOD SP /target SP HTTP/1.x` (only origin-form targets:
  this server is nobody's proxy), control bytes or spaces in the target;
- header lines without a colon, with space before it, with control bytes in the value, or
  folded (obs-fold); more than MAX_HEADERS lines, a head over MAX_HEAD bytes (431);
- Content-Length that is not a plain decimal number or that appears twice (400), more than
  15 digits (413); any Transfer-Encoding (411: send Content-Length; chunked bodies are not
  read); an Expect other than 100-continue (417);
- a repeated header that must appear once (Host, Origin, Authorization, Cookie, ...): the
  checks would otherwise read one copy and a proxy another.

`parse_authority` and `parse_origin` read a Host header and an Origin exactly (scheme, host
and port) for the console's checks.
"""

from __future__ import annotations

import ipaddress
import re
from collections.abc import Iterator
from dataclasses import dataclass
from http import HTTPStatus

MAX_HEAD = 16 * 1024  # request line and headers, bytes
MAX_LINE = 8 * 1024  # the request line
MAX_HEADERS = 100
MAX_LENGTH_DIGITS = 15

# headers whose second copy would make the request ambiguous
SINGLETONS = frozenset(
    {
        "host",
        "content-length",
        "content-type",
        "origin",
        "authorization",
        "cookie",
        "x-facear-token",
        "sec-fetch-site",
        "expect",
        "connection",
    }
)

_TOKEN = re.compile(rb"[!#$%&'*+\-.^_`|~0-9A-Za-z]+")
_TARGET = re.compile(rb"[\x21-\x7e]+")
_VERSION = re.compile(rb"HTTP/([0-9])\.([0-9])")
_DIGITS = re.compile(r"[0-9]+")
_BAD_VALUE = re.compile(rb"[\x00-\x08\x0a-\x1f\x7f]")
_END = re.compile(rb"\r?\n\r?\n")
_NAME = re.compile(r"[a-z0-9_](?:[a-z0-9_-]{0,62}[a-z0-9_])?")
_PORT = re.compile(r"[0-9]{1,5}")


class HttpError(Exception):
    """Raise from a handler or a check to answer with `status` and a short text."""

    def __init__(
        self, status: int, message: str = "", headers: dict[str, str] | None = None
    ) -> None:
        super().__init__(message)
        self.status = int(status)
        self.message = message or HTTPStatus(self.status).phrase
        self.headers = headers or {}


class Headers:
    """The request's headers: case-insensitive names, values as sent (latin-1)."""

    def __init__(self, items: list[tuple[str, str]]) -> None:
        self._items = items
        self._first: dict[str, str] = {}
        for name, value in items:
            self._first.setdefault(name.lower(), value)

    def get(self, name: str, default: str | None = None) -> str | None:
        return self._first.get(name.lower(), default)

    def get_all(self, name: str) -> list[str]:
        key = name.lower()
        return [v for n, v in self._items if n.lower() == key]

    def __getitem__(self, name: str) -> str:
        return self._first[name.lower()]

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name.lower() in self._first

    def __iter__(self) -> Iterator[str]:
        return iter(n for n, _ in self._items)

    def items(self) -> list[tuple[str, str]]:
        return list(self._items)


@dataclass(frozen=True)
class Head:
    method: str
    target: str
    version: tuple[int, int]
    headers: Headers
    content_length: int  # 0 when absent
    keep_alive: bool
    expect_continue: bool


def head_end(buf: bytes | bytearray) -> int | None:
    """Where the head in `buf` ends (just past its blank line), or None: not complete yet."""
    m = _END.search(buf)
    return m.end() if m else None


def skip_blank_lines(buf: bytearray) -> None:
    """RFC 9112 2.2: empty lines before a request line are ignored (some clients send one
    after a POST body)."""
    n = 0
    while buf[n : n + 2] == b"\r\n" or buf[n : n + 1] == b"\n":
        n += 2 if buf[n : n + 1] == b"\r" else 1
    del buf[:n]


def parse_head(data: bytes) -> Head:
    if len(data) > MAX_HEAD:
        raise HttpError(431, f"request head over {MAX_HEAD} bytes")
    lines = [ln[:-1] if ln.endswith(b"\r") else ln for ln in data.split(b"\n")]
    while lines and not lines[-1]:
        lines.pop()
    if not lines:
        raise HttpError(400, "empty request")
    method, target, version = _request_line(lines[0])
    headers = _header_lines(lines[1:])
    return Head(
        method,
        target,
        version,
        headers,
        _content_length(headers),
        _keep_alive(headers, version),
        _expect(headers),
    )


def _request_line(line: bytes) -> tuple[str, str, tuple[int, int]]:
    if len(line) > MAX_LINE:
        raise HttpError(414, f"request line over {MAX_LINE} bytes")
    parts = line.split(b" ")
    if len(parts) != 3:
        raise HttpError(400, "malformed request line (expected METHOD /path HTTP/1.1)")
    method, target, version = parts
    if not _TOKEN.fullmatch(method):
        raise HttpError(400, "malformed request method")
    if not _TARGET.fullmatch(target) or not target.startswith(b"/"):
        raise HttpError(400, "malformed request target (expected a path starting with /)")
    m = _VERSION.fullmatch(version)
    if m is None:
        raise HttpError(400, "malformed HTTP version")
    if m.group(1) != b"1":
        raise HttpError(505, "only HTTP/1.0 and HTTP/1.1 are served")
    return method.decode("ascii"), target.decode("ascii"), (1, min(int(m.group(2)), 1))


def _header_lines(lines: list[bytes]) -> Headers:
    if len(lines) > MAX_HEADERS:
        raise HttpError(431, f"more than {MAX_HEADERS} header lines")
    items: list[tuple[str, str]] = []
    for line in lines:
        if line[:1] in (b" ", b"\t"):
            raise HttpError(400, "folded header lines are not accepted")
        name, colon, value = line.partition(b":")
        if not colon or not _TOKEN.fullmatch(name):
            raise HttpError(400, "malformed header line")
        value = value.strip(b" \t")
        if _BAD_VALUE.search(value):
            raise HttpError(400, f"control characters in header {name.decode('ascii')}")
        items.append((name.decode("ascii"), value.decode("latin-1")))
    seen: set[str] = set()
    for field_name, _ in items:
        key = field_name.lower()
        if key in SINGLETONS and key in seen:
            raise HttpError(400, f"{field_name} header repeated")
        seen.add(key)
    return Headers(items)


def _content_length(headers: Headers) -> int:
    if "Transfer-Encoding" in headers:
        raise HttpError(411, "Transfer-Encoding is not accepted: send Content-Length")
    value = headers.get("Content-Length")
    if value is None:
        return 0
    if not _DIGITS.fullmatch(value):
        raise HttpError(400, "Content-Length must be a decimal number of bytes")
    if len(value) > MAX_LENGTH_DIGITS:
        raise HttpError(413)
    return int(value)


def _keep_alive(headers: Headers, version: tuple[int, int]) -> bool:
    tokens = {t.strip().lower() for t in (headers.get("Connection") or "").split(",")}
    if "close" in tokens:
        return False
    return version >= (1, 1) or "keep-alive" in tokens


def _expect(headers: Headers) -> bool:
    value = headers.get("Expect")
    if value is None:
        return False
    if value.lower() != "100-continue":
        raise HttpError(417, "only Expect: 100-continue is understood")
    return True


# -- Host and Origin ---------------------------------------------------------------------


def parse_authority(text: str) -> tuple[str, int | None]:
    """A Host header's value -> (host in lower case, port or None). ValueError unless it is
    exactly `name`, `IPv4`, or `[IPv6]`, each with an optional `:port` (1-65535)."""
    text = text.lower()
    if text.startswith("["):
        inner, bracket, rest = text[1:].partition("]")
        if not bracket:
            raise ValueError("unclosed [")
        host = str(ipaddress.IPv6Address(inner))  # ValueError when not an IPv6 address
    else:
        host, colon, after = text.partition(":")
        rest = colon + after
        if not _host_name(host):
            raise ValueError(f"not a host name: {host!r}")
    if not rest:
        return host, None
    if not rest.startswith(":") or not _PORT.fullmatch(rest[1:]):
        raise ValueError(f"not a port: {rest!r}")
    port = int(rest[1:])
    if not 1 <= port <= 65535:
        raise ValueError(f"port {port} out of range")
    return host, port


def _host_name(host: str) -> bool:
    """A DNS name (letters, digits, -, _; dot-separated labels; one trailing dot allowed)
    or an IPv4 address."""
    labels = host[:-1].split(".") if host.endswith(".") else host.split(".")
    return 0 < len(host) <= 253 and all(_NAME.fullmatch(label) for label in labels)


DEFAULT_PORTS = {"http": 80, "https": 443}


def parse_origin(text: str) -> tuple[str, str, int]:
    """An Origin header -> (scheme, host, port with the scheme's default filled in).
    ValueError for "null", another scheme, a path, user info or anything else."""
    scheme, sep, authority = text.partition("://")
    scheme = scheme.lower()
    if not sep or scheme not in DEFAULT_PORTS:
        raise ValueError(f"not an http(s) origin: {text!r}")
    if "/" in authority or "@" in authority or "?" in authority or "#" in authority:
        raise ValueError(f"an origin has no path or user: {text!r}")
    host, port = parse_authority(authority)
    return scheme, normal_host(host), port if port is not None else DEFAULT_PORTS[scheme]


def normal_host(host: str) -> str:
    return host[:-1] if host.endswith(".") else host
