"""The harness's second boot: systemd as PID 1, booting what `facear install-service` put
into an image tree (docs/vm-harness.md, "A different boot").

On the host:
1. `facear install-service --root IMAGE --deps copy` installs the program (a virtualenv under
   IMAGE/opt/facear, dependencies hard-linked from this checkout's .venv), the unit (enabled),
   the user (systemd-sysusers --root on a copy of this host's user database), the udev rules
   (the camera: vivid's capture node by name; the button: the uinput device the check makes)
   and the VM's config (IMAGE/etc/facear/config.toml, written first: the installer keeps an
   existing config).
2. A *layer* for the test goes into the results folder: masks for what the test does not
   need (the host's enabled services, gettys, timers, generators ...), the unit that runs
   the guest checks, the kernel modules to load (vivid, uinput) with their parameters.

In the guest, systemd_init.sh mounts the image share over the host's root with an overlay
(tmpfs on top), copies the layer in and execs systemd. multi-user.target starts
facear.service because install-service enabled it; facear-vm-checks.service runs the
"systemd" guest checks and powers off.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from .boot import Progress, VMRun, print_progress, run_checks
from .qemu import REPO
from .registry import KERNEL_MODULES, discover

SYSTEMD_INIT = Path(__file__).resolve().with_name("systemd_init.sh")
BUTTON_NAME = "FaceAR button"
CAMERA_NAME = "vivid-000-vid-cap"  # vivid's capture node, as sysfs names it

# the service's config in the VM: vivid's camera by its udev name, small frames (TCG is
# slow), OSC to a port nobody listens on (sent anyway), the uinput button as a trigger, the
# web console on every interface (so with its token)
VM_CONFIG = """# the VM boot test's config (hw_sim/vm/systemd_boot.py)
[camera]
device = "/dev/facear/camera"
width = 320
height = 240
fps = 15.0
[osc]
host = "127.0.0.1"
port = 39539
[calibration]
samples = 200
[service]
calibrate_at_start = "never"
status_interval_s = 1.0
[triggers]
evdev_device = "/dev/facear/button"
evdev_key = "KEY_F12"
[web]
enabled = true
face_stream = false
[http]
host = "0.0.0.0"
port = 8080
"""

# units that start on a stock Debian but play no part in the test
MASK = (
    "systemd-logind.service",
    "dbus.service",
    "dbus.socket",
    "getty.target",
    "getty@.service",
    "serial-getty@.service",
    "console-getty.service",
    "systemd-ask-password-wall.path",
    "systemd-ask-password-console.path",
    "systemd-update-utmp.service",
    "systemd-update-utmp-runlevel.service",
    "systemd-user-sessions.service",
    "dev-hugepages.mount",
    "dev-mqueue.mount",
    "proc-sys-fs-binfmt_misc.automount",
    "sys-fs-fuse-connections.mount",
    "sys-kernel-config.mount",
    "sys-kernel-debug.mount",
    "sys-kernel-tracing.mount",
    "systemd-binfmt.service",
    "systemd-firstboot.service",
    "systemd-machine-id-commit.service",
    "systemd-pcrphase-sysinit.service",
    "systemd-pcrphase.service",
    "systemd-repart.service",
    "systemd-random-seed.service",
    "systemd-remount-fs.service",
    "systemd-fsck-root.service",
    "systemd-hwdb-update.service",
    "ldconfig.service",
    "systemd-journal-catalog-update.service",
    "systemd-journal-flush.service",
    "systemd-update-done.service",
    "timers.target",
    "remote-fs.target",
    "cryptsetup.target",
    "integritysetup.target",
    "veritysetup.target",
    "systemd-networkd.service",
    "systemd-resolved.service",
    "systemd-timesyncd.service",
    "networking.service",
    "ssh.service",
    "cron.service",
    "rsyslog.service",
    "systemd-networkd-wait-online.service",
    "NetworkManager-wait-online.service",
    # walks the host's /var and /tmp over 9p: a minute under TCG; StateDirectory= and
    # RuntimeDirectory= are made by systemd itself
    "systemd-tmpfiles-setup.service",
    "systemd-tmpfiles-clean.timer",
)
KEEP_GENERATORS = ("systemd-fstab-generator",)


def host_enabled_units(etc: Path = Path("/etc/systemd/system")) -> set[str]:
    """What this host enables (a database server, say): none of it runs in the test."""
    units = set()
    for wants in etc.glob("*.wants"):
        units |= {p.name for p in wants.iterdir()}
    return units - {"facear.service"}


def prepare_image(image: Path) -> list[str]:
    """`facear install-service --root IMAGE`, the way a person would run it; its report."""
    conf = image / "etc/facear/config.toml"
    conf.parent.mkdir(parents=True, exist_ok=True)
    conf.write_text(VM_CONFIG)
    for name in ("passwd", "group", "shadow", "gshadow"):  # the image is made from this host
        if Path("/etc", name).exists():
            shutil.copy2(Path("/etc", name), image / "etc" / name)
    cmd = [
        sys.executable,
        "-m",
        "device",
        "install-service",
        "--root",
        str(image),
        "--deps",
        "copy",
        "--camera-name",
        CAMERA_NAME,
        "--button-name",
        BUTTON_NAME,
    ]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)
    if proc.returncode != 0:
        raise RuntimeError(f"install-service failed:\n{proc.stdout}{proc.stderr}")
    return proc.stdout.splitlines()


def prepare_layer(layer: Path, results: Path) -> None:
    """The test's own files, copied into the guest's root before systemd starts."""
    system = layer / "etc/systemd/system"
    system.mkdir(parents=True, exist_ok=True)
    for unit in sorted(set(MASK) | host_enabled_units()):
        _symlink("/dev/null", system / unit)
    generators = layer / "etc/systemd/system-generators"
    generators.mkdir(parents=True, exist_ok=True)
    for gen in Path("/lib/systemd/system-generators").glob("*"):
        if gen.name not in KEEP_GENERATORS:
            _symlink("/dev/null", generators / gen.name)
    (layer / "etc/fstab").write_text("# the VM boot test: no file systems to mount\n")
    (layer / "etc/modules-load.d").mkdir(parents=True, exist_ok=True)
    (layer / "etc/modules-load.d/facear-vm.conf").write_text("vivid\nuinput\nevdev\n")
    (layer / "etc/modprobe.d").mkdir(parents=True, exist_ok=True)
    (layer / "etc/modprobe.d/facear-vm.conf").write_text(
        f"options vivid {KERNEL_MODULES['vivid']}\n"
    )
    # a calibration made with the other profile (seed) in the state folder: the service must
    # set it aside and run on the defaults, not crash-loop at boot
    state = layer / "var/lib/facear"
    state.mkdir(parents=True, exist_ok=True)
    (state / "calibration.json").write_text(json.dumps(other_profiles_calibration()) + "\n")
    # the service's output on the serial console too: the console log tells what happened
    dropin = system / "facear.service.d"
    dropin.mkdir(exist_ok=True)
    (dropin / "vm-console.conf").write_text("[Service]\nStandardError=journal+console\n")
    script = layer / "etc/facear-vm/run-checks.sh"
    script.parent.mkdir(parents=True, exist_ok=True)
    script.write_text(f"""#!/bin/sh
# the guest checks of the systemd boot; then the marker the host waits for, and power off
{sys.executable} -m hw_sim.vm.guest {results}/plan.json > {results}/runner.log 2>&1
rc=$?
echo "FACEAR-VM-DONE rc=$rc uptime=$(cut -d' ' -f1 /proc/uptime)" > /dev/console
sync
echo o > /proc/sysrq-trigger
""")
    script.chmod(0o755)
    (system / "facear-vm-checks.service").write_text(f"""[Unit]
Description=FaceAR VM harness: the guest checks of the systemd boot
[Service]
Type=simple
Environment=HOME=/run/facear-vm TMPDIR=/run/facear-vm PYTHONDONTWRITEBYTECODE=1
Environment=PYTHONUNBUFFERED=1 PYTHONPATH={REPO} LANG=C.UTF-8
WorkingDirectory={REPO}
ExecStartPre=/bin/mkdir -p /run/facear-vm
ExecStart=/bin/sh /etc/facear-vm/run-checks.sh
""")
    wants = system / "multi-user.target.wants"
    wants.mkdir(exist_ok=True)
    _symlink("/etc/systemd/system/facear-vm-checks.service", wants / "facear-vm-checks.service")


def other_profiles_calibration() -> dict:
    """A seed-profile calibration file, for the VM's default-profile service."""
    from device.core.arkit import SEED_SHAPES
    from device.core.calibration import Calibration

    return Calibration(
        profile="seed",
        landmarks="dlib",
        lo=dict.fromkeys(SEED_SHAPES, 0.1),
        hi=dict.fromkeys(SEED_SHAPES, 0.4),
        samples=56,
        rotation_reference={"pitch": 0.1, "yaw": 0.5, "roll": -90.0},
    ).to_json()


def _symlink(target: str, link: Path) -> None:
    if link.is_symlink() or link.exists():
        link.unlink()
    os.symlink(target, link)


def run_systemd_checks(folder: Path, progress: Progress = print_progress, **kwargs) -> VMRun:
    """Prepare the image and the layer in `folder`, boot once with systemd as PID 1, run the
    "systemd" guest checks. The install report is in the run's notes."""
    folder = folder.resolve()
    image, results = folder / "image", folder / "results"
    results.mkdir(parents=True, exist_ok=True)
    progress("installing into the image: facear install-service --root")
    report = prepare_image(image)
    prepare_layer(results / "layer", results)
    checks = list(discover("systemd").values())
    kwargs.setdefault("memory_mb", 2560)
    run = run_checks(
        checks, results, init=SYSTEMD_INIT, shares={"image": image}, progress=progress, **kwargs
    )
    run.notes[:0] = [
        "systemd boot; facear install-service --root: "
        + "; ".join(" ".join(line.split()) for line in report)
    ]
    return run
