"""The console's address as a browser on another machine uses it (the service's log and QR
code, `facear web-token`)."""

import ipaddress
import socket


def this_machine_address() -> str:
    """The address other machines reach this one at: the source address of the default
    route (a UDP connect sends nothing), else the host name."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("192.0.2.1", 9))  # TEST-NET-1: never answered, only routed
            return str(s.getsockname()[0])
        except OSError:
            return socket.gethostname()


def console_url(host: str, port: int, token: str | None = None) -> str:
    """The console's address as a browser on another machine would use it."""
    if host in ("0.0.0.0", "", "::"):
        host = this_machine_address()
    try:
        if ipaddress.ip_address(host).version == 6:
            host = f"[{host}]"
    except ValueError:
        pass
    return f"http://{host}:{port}/" + (f"?token={token}" if token else "")
