"""The qemu side of the VM harness (hw_sim/vm/boot.py): the command line of one boot, and
whether KVM can be used here (and did not hang before)."""

import json
import os
import shutil
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
BUILD = REPO / "build" / "vm"
QEMU = "qemu-system-x86_64"

KVM_PROBE_S = 12.0
KVM_VERDICT = BUILD / "kvm-hangs.json"


def host_key() -> str:
    """This host as far as a KVM hang goes: its kernel and the qemu binary."""
    qemu = shutil.which(QEMU) or QEMU
    stat = os.stat(qemu)
    return f"{os.uname().release} {os.uname().version} {qemu} {stat.st_size} {stat.st_mtime_ns}"


def kvm_hung_before() -> bool:
    try:
        return json.loads(KVM_VERDICT.read_text()).get("host") == host_key()
    except (OSError, ValueError):
        return False


def record_kvm_hang() -> None:
    BUILD.mkdir(parents=True, exist_ok=True)
    KVM_VERDICT.write_text(json.dumps({"host": host_key(), "seen": time.time()}))


def kvm_usable() -> bool:
    try:
        fd = os.open("/dev/kvm", os.O_RDWR | os.O_CLOEXEC)
    except OSError:
        return False
    os.close(fd)
    return True


def qemu_path_arg(path: Path) -> str:
    return str(path).replace(",", ",,")  # qemu's option syntax doubles commas


def qemu_command(
    kernel: Path,
    initrd: Path,
    results_dir: Path,
    console_path: Path,
    accel: str,
    memory_mb: int,
    cpus: int,
    init: Path,
    shares: dict[str, Path] | None = None,
) -> list[str]:
    """qemu's arguments: the kernel with the host root over 9p (read-only), the results
    folder (writable), `shares`, the serial console into `console_path`."""
    cmdline = " ".join(
        [
            "root=hostroot",
            "rootfstype=9p",
            "rootflags=trans=virtio,version=9p2000.L,msize=512000,cache=loose",
            "ro",
            f"init={init}",
            "console=ttyS0",
            "panic=-1",
            "loglevel=4",
            "printk.time=1",
            f"facear.results={results_dir}",
            f"facear.python={sys.executable}",
            f"facear.repo={REPO}",
        ]
    )
    accel_args = (
        ["-accel", "kvm", "-cpu", "host"]
        if accel == "kvm"
        else ["-accel", "tcg,thread=multi", "-cpu", "max"]
    )
    cmd = [
        QEMU,
        *accel_args,
        "-m",
        str(memory_mb),
        "-smp",
        str(cpus),
        "-kernel",
        str(kernel),
        "-initrd",
        str(initrd),
        "-append",
        cmdline,
        "-display",
        "none",
        "-vga",
        "std",
        "-monitor",
        "none",
        "-no-reboot",
        "-serial",
        f"file:{qemu_path_arg(console_path)}",
        "-fsdev",
        "local,id=hostroot,path=/,security_model=none,readonly=on,multidevs=remap",
        "-device",
        "virtio-9p-pci,fsdev=hostroot,mount_tag=hostroot",
        "-fsdev",
        f"local,id=results,path={qemu_path_arg(results_dir)},security_model=none",
        "-device",
        "virtio-9p-pci,fsdev=results,mount_tag=results",
    ]
    for tag, folder in (shares or {}).items():
        cmd += [
            "-fsdev",
            f"local,id={tag},path={qemu_path_arg(folder)},security_model=none,readonly=on,"
            "multidevs=remap",
            "-device",
            f"virtio-9p-pci,fsdev={tag},mount_tag={tag}",
        ]
    return cmd
