"""Who may use the web console: the token, the Host check and the cross-site check.

- Token: needed for every API call and stream (not for the page's own files, which hold no
  secret) when the console is reachable from the network (bound to anything but loopback,
  or web.token = "always"). A script sends it as `Authorization: Bearer TOKEN` (or
  `X-FaceAR-Token`, or `?token=`); a browser opens `/?token=TOKEN` once, which sets an
  HttpOnly SameSite=Strict cookie and redirects to `/` (the token leaves the address bar).
- Host header (DNS rebinding: a web page whose name resolves to this device): accepted are IP
  literals, localhost, this machine's host name (and NAME.local), and web.allowed_hosts.
- Cross-site requests: a request that changes anything is a POST, and a POST is refused when
  the browser says it comes from another site (Origin, Sec-Fetch-Site) or when it carries
  neither JSON nor a token header (what an HTML form on another site can send).
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import logging
import secrets
import socket
from collections.abc import Iterable
from dataclasses import dataclass
from http.cookies import CookieError, SimpleCookie
from pathlib import Path

from device.core.atomicio import write_atomic
from device.web.http_head import (
    DEFAULT_PORTS,
    HttpError,
    normal_host,
    parse_authority,
    parse_origin,
)
from device.web.http_request import Request

log = logging.getLogger(__name__)

TOKEN_FILE = "web-token"
# where the running service listens ({"host", "port"}), beside the token: `facear web-token`
# shows that address, not the config's, when the service was started with --web elsewhere
ADDRESS_FILE = "web-address.json"
COOKIE = "facear_token"
TOKEN_HEADER = "X-FaceAR-Token"
PUBLIC_PATHS = ("/", "/favicon.ico")  # and everything under /static/
PUBLIC_PREFIX = "/static/"


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def new_token() -> str:
    return secrets.token_urlsafe(24)


def read_token(folder: Path) -> str | None:
    """The token saved in `folder`, or None when there is none yet. OSError when unreadable."""
    path = folder / TOKEN_FILE
    try:
        text = path.read_text().strip()
    except FileNotFoundError:
        return None
    if len(text) < 16:
        raise ValueError(f"{path}: not a token (delete it; the service writes a new one)")
    return text


def load_or_create_token(folder: Path | None) -> tuple[str, Path | None]:
    """The token and the file it lives in: made on first use, 0600, written atomically. With
    no state folder the token lives only as long as the process (the log shows it)."""
    if folder is None:
        return new_token(), None
    token = read_token(folder)
    path = folder / TOKEN_FILE
    if token is None:
        token = new_token()
        folder.mkdir(parents=True, exist_ok=True)
        write_atomic(path, (token + "\n").encode(), mode=0o600)
        log.info("web console token written to %s", path)
    return token, path


def write_address(folder: Path, host: str, port: int) -> None:
    """Record the console's bound address in the state folder (beside the token)."""
    write_atomic(folder / ADDRESS_FILE, json.dumps({"host": host, "port": port}).encode())


def read_address(folder: Path) -> tuple[str, int] | None:
    """The address the service last listened on, or None (no file, or not one it wrote)."""
    try:
        doc = json.loads((folder / ADDRESS_FILE).read_text())
        host, port = doc["host"], doc["port"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if not isinstance(host, str) or not isinstance(port, int) or isinstance(port, bool):
        return None
    return host, port


def host_names() -> set[str]:
    """The names under which this machine may be addressed (besides IP literals)."""
    name = socket.gethostname().lower()
    names = {"localhost", name, name.split(".")[0]}
    names |= {n + ".local" for n in list(names) if not n.endswith(".local") and n != "localhost"}
    return names


def host_of(header: str) -> str:
    """'name:port', '[::1]:port', 'name' -> the host part, lower case (ValueError when the
    header is not exactly one of those)."""
    return normal_host(parse_authority(header.strip())[0])


def is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True


@dataclass
class Guard:
    """The console's checks; `check` is registered on the HTTP server (runs before every
    handler)."""

    token: str | None  # None: no token needed (loopback only)
    allowed_hosts: frozenset[str]
    # paths that need no token even in token mode (the page, its files)
    public: tuple[str, ...] = PUBLIC_PATHS
    public_prefix: str = PUBLIC_PREFIX

    @classmethod
    def build(cls, token: str | None, extra_hosts: Iterable[str] = ()) -> Guard:
        return cls(token, frozenset(host_names() | {h.lower() for h in extra_hosts}))

    def check(self, req: Request) -> None:
        self.check_host(req)
        if req.method == "POST":
            self.check_same_site(req)
        if self.token is not None:
            if self.is_public(req.path):
                req.anonymous = True  # served from a smaller share of the server's threads
            else:
                self.check_token(req)

    def is_public(self, path: str) -> bool:
        return path in self.public or path.startswith(self.public_prefix)

    def check_host(self, req: Request) -> None:
        header = req.headers.get("Host")
        if not header:
            raise HttpError(400, "a Host header is required")
        try:
            host = host_of(header)
        except ValueError:
            raise HttpError(400, "malformed Host header (expected NAME[:PORT])") from None
        if not (is_ip(host) or host in self.allowed_hosts):
            log.warning("refused Host %r from %s (not in web.allowed_hosts)", header, req.client[0])
            raise HttpError(
                403, f"Host {header!r} is not this device's; add it to web.allowed_hosts"
            )

    def check_same_site(self, req: Request) -> None:
        site = req.headers.get("Sec-Fetch-Site")
        if site not in (None, "same-origin", "none"):
            raise HttpError(403, f"cross-site request refused (Sec-Fetch-Site: {site})")
        origin = req.headers.get("Origin")
        if origin is not None and not same_origin(origin, req.headers.get("Host") or ""):
            raise HttpError(403, f"cross-site request refused (Origin {origin})")
        content_type = (req.headers.get("Content-Type") or "").split(";")[0].strip().lower()
        tokened = req.headers.get("Authorization") or req.headers.get(TOKEN_HEADER)
        if content_type != "application/json" and not tokened:
            raise HttpError(415, "POST needs Content-Type: application/json (or a token header)")

    def presented(self, req: Request) -> str | None:
        """The token the request carries, from wherever it carries it."""
        auth = req.headers.get("Authorization") or ""
        if auth.lower().startswith("bearer "):
            return auth[7:].strip()
        if req.headers.get(TOKEN_HEADER):
            return req.headers[TOKEN_HEADER].strip()
        if "token" in req.query:
            return req.query["token"]
        return cookie_token(req.headers.get("Cookie"))

    def valid(self, token: str | None) -> bool:
        return self.token is None or (
            token is not None and hmac.compare_digest(token.encode(), self.token.encode())
        )

    def check_token(self, req: Request) -> None:
        token = self.presented(req)
        if token is None:
            raise HttpError(
                401,
                "token required: open the address `facear web-token` shows",
                {"WWW-Authenticate": 'Bearer realm="facear"'},
            )
        if not self.valid(token):
            log.warning("refused a bad web token from %s for %s", req.client[0], req.path)
            raise HttpError(403, "wrong token")


def same_origin(origin: str, host_header: str) -> bool:
    """Origin (scheme://host[:port]) names the host and port the request was sent to (the
    Host header; its port defaults to the Origin scheme's). "null", another scheme, a path
    or anything malformed is not the same origin."""
    try:
        scheme, o_host, o_port = parse_origin(origin.strip())
        h_host, h_port = parse_authority(host_header.strip())
    except ValueError:
        return False
    return o_host == normal_host(h_host) and o_port == (h_port or DEFAULT_PORTS[scheme])


def cookie_token(header: str | None) -> str | None:
    if not header:
        return None
    try:
        jar = SimpleCookie(header)
    except CookieError:
        return None
    morsel = jar.get(COOKIE)
    return morsel.value if morsel is not None else None


def token_cookie(token: str) -> str:
    return f"{COOKIE}={token}; Path=/; HttpOnly; SameSite=Strict"
