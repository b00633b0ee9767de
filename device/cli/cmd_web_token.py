"""`facear web-token`: the web console's address and access token (--qr: as a QR code for a
phone). The service writes the token into its state folder on its first start with the
console reachable from the network; this reads it."""

import argparse
import json
import os
from pathlib import Path

from device.cli.args import add_config_arg
from device.core.errors import FaceARError, InputError
from device.service import config
from device.web.security import TOKEN_FILE, read_address, read_token
from device.web.token import console_url

DEFAULT_CONFIG = Path("/etc/facear/config.toml")
DEFAULT_STATE_DIR = Path("/var/lib/facear")

EXIT_CODES = """exit status:
  0   printed
  2   no token yet (start the service with the web console on the network first) or the
      token file is unreadable (run as root or the service's user: sudo -u facear ...)
  78  bad flag or config value"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "web-token",
        help="show the web console's address and access token (--qr for a phone)",
        description="Print the web console's address with its access token, which the "
        f"service keeps in its state folder ({TOKEN_FILE}). Open the address once in a "
        "browser: it stores the token as a cookie. Scripts send it as "
        "'Authorization: Bearer TOKEN'.",
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_config_arg(p, f"the service's config (default: {DEFAULT_CONFIG} when it exists)")
    p.add_argument(
        "--state-dir",
        metavar="DIR",
        help="the service's state folder (default: service.state_dir, else $STATE_DIRECTORY, "
        f"else {DEFAULT_STATE_DIR})",
    )
    p.add_argument("--qr", action="store_true", help="also print the address as a QR code")
    p.add_argument("--json", action="store_true", help="print {token, url, file} as JSON")
    p.set_defaults(func=run)


def _config(args: argparse.Namespace) -> config.Config:
    path = args.config or (str(DEFAULT_CONFIG) if DEFAULT_CONFIG.is_file() else None)
    return config.load(path, {"service.state_dir": args.state_dir})


def run(args: argparse.Namespace) -> int:
    cfg = _config(args)
    folder = config.resolve_state_dir(cfg.service, os.environ) or DEFAULT_STATE_DIR
    try:
        token = read_token(folder)
    except PermissionError:
        raise InputError(
            f"{folder / TOKEN_FILE}: permission denied (run as root or the service's user: "
            "sudo -u facear facear web-token)"
        ) from None
    except (OSError, ValueError) as e:
        raise InputError(str(e)) from None
    if token is None:
        message = (
            f"{folder / TOKEN_FILE}: no token yet; it is written when the service starts with "
            "the web console on ([web] enabled, [http] host not loopback, or web.token = always)"
        )
        if args.json:  # still JSON for a script, with the exit status of the error
            doc = {"token": None, "url": None, "file": str(folder / TOKEN_FILE), "error": message}
            print(json.dumps(doc))
            return InputError.exit_code
        raise InputError(message)
    # the address the service recorded when it started (--web may override the config)
    host, port = read_address(folder) or (cfg.http.host, cfg.http.port)
    url = console_url(host, port, token)
    if args.json:
        print(json.dumps({"token": token, "url": url, "file": str(folder / TOKEN_FILE)}))
        return 0
    print(f"token: {token}\naddress: {url}")
    if args.qr:
        from device.web.qr import terminal  # noqa: PLC0415 - cv2 and segno, for --qr only

        try:
            print(terminal(url), end="")
        except ImportError as e:  # pragma: no cover - segno is a dependency
            raise FaceARError(f"--qr needs the segno package ({e})") from None
    return 0
