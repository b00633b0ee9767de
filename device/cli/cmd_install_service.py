"""`facear install-service`: install the program and the systemd service, idempotently.

    PREFIX/venv                 the program in a virtualenv of its own (systemd's ProtectHome
                                hides a clone in a home folder from the service)
    PREFIX/systemd, PREFIX/docs the unit, rules and config templates; docs/service.md
    /etc/systemd/system/facear.service   the unit (@PREFIX@ filled in), enabled
    /etc/sysusers.d/facear.conf          the user `facear` and its device groups
    /etc/udev/rules.d/70-facear.rules    /dev/facear/camera, /dev/facear/servo, button
    /etc/facear/config.toml              the default config, only if there is none

Every step compares what it would write with what is there: a second run changes nothing
and says so. `--root DIR` installs into an image tree instead of this system (DESTDIR-style:
files go under DIR, paths inside them are those the system will see, nothing runs against
the live system); systemd-sysusers then runs at the image's first boot.

Dependencies: `--deps pip` (default) lets pip install the project and its requirements
from the package index; `--deps copy` copies the installed distributions the program
needs from the environment running this command (offline; hard links where the file
system allows) and installs the project's own packages from the running code.
"""

import argparse
import json

from device.cli.installer import Installer

EXIT_CODES = """exit status:
  0   installed (or already up to date)
  1   a step failed (pip, systemd-sysusers, systemctl: their output is shown)
  2   a template or the source is missing, or not root for a system install
  78  bad flag value"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "install-service",
        help="install the program under /opt/facear and the systemd service (idempotent)",
        description=__doc__.split("\n\n")[0].split(": ", 1)[1],
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--prefix", default="/opt/facear", help="installation folder (/opt/facear)")
    p.add_argument("--root", default="/", help="install into this image tree instead of /")
    p.add_argument("--source", metavar="DIR", help="the project checkout (default: this one)")
    p.add_argument(
        "--deps",
        choices=("pip", "copy"),
        default="pip",
        help="pip: from the package index; copy: from this environment (offline)",
    )
    p.add_argument(
        "--camera-name",
        metavar="NAME",
        help="udev: the V4L2 device named NAME is /dev/facear/camera (default: the "
        "first capture node of a USB camera)",
    )
    p.add_argument("--camera-id", metavar="VID:PID", help="udev: the USB camera with this id")
    p.add_argument(
        "--servo-id",
        metavar="VID:PID",
        help="udev: the servo controller's USB id (default: any Pololu Maestro)",
    )
    p.add_argument(
        "--servo-serial",
        metavar="SERIAL",
        help="udev: only the controller with this USB serial number",
    )
    p.add_argument(
        "--button-name",
        metavar="NAME",
        help="udev: the input device named NAME is /dev/facear/button",
    )
    p.add_argument(
        "--python",
        metavar="PATH",
        help="the interpreter of the venv (default: the system's python3.X of the "
        "running version; not one under /root or /home, which ProtectHome hides)",
    )
    p.add_argument("--no-enable", action="store_true", help="do not enable the unit")
    p.add_argument("--start", action="store_true", help="(re)start the service when done")
    p.add_argument("--json", action="store_true", help="print the steps as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    inst = Installer.from_args(args)
    steps = inst.install()
    if args.json:
        print(json.dumps({"root": str(inst.root), "prefix": inst.prefix, "steps": steps}))
    else:
        width = max(len(s["what"]) for s in steps)
        for s in steps:
            print(f"{s['what']:<{width}}  {s['state']}{': ' + s['detail'] if s['detail'] else ''}")
    return 0
