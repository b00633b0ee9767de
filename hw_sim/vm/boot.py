"""Host side of the VM harness: find the kernel, build the initramfs, boot qemu once and run
the guest checks in that boot, then collect their results.

The guest is the Debian kernel (/boot/vmlinuz-*, its modules in /lib/modules) with the host's
root filesystem shared read-only over virtio-9p, so the guest runs this very checkout and its
.venv with no disk image. A second 9p share, writable, is the host's results folder, mounted
in the guest at the same path. The guest's init (guest_init.sh) runs `python -m
hw_sim.vm.guest PLAN`, which runs each check in its own process and writes
RESULTS/<check>.json, then prints a marker on the serial console and powers off.

KVM is tried first where /dev/kvm opens, with a short deadline for the kernel's first console
line (on these machines, themselves VMs, a KVM guest can hang in the firmware); otherwise, or
after that deadline, TCG (-accel tcg -cpu max).
"""

import contextlib
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from .qemu import (
    BUILD,
    KVM_PROBE_S,
    KVM_VERDICT,
    QEMU,
    REPO,
    kvm_hung_before,
    kvm_usable,
    qemu_command,
    record_kvm_hang,
)
from .registry import KERNEL_MODULES, GuestCheck

GUEST_INIT = Path(__file__).resolve().with_name("guest_init.sh")
# the initramfs only has to mount the root over 9p; everything else loads from that root
INITRAMFS_MODULES = ("9p", "9pnet", "9pnet_virtio", "virtio_pci")
DONE = "FACEAR-VM-DONE"
UP = "FACEAR-GUEST-UP"
# the console lines that tell how far a run got: the guest up, a check started or ended (with
# its result), a line a check logged ("[NAME] ..."), the runner done
PHASE_LINE = re.compile(rf"^({UP}|FACEAR-CHECK |{DONE}|\[\w+\] )")

Progress = Callable[[str], None]


def print_progress(line: str) -> None:
    """The default progress: a line on stderr (shown by pytest -s, or on a failure)."""
    print(f"vm: {line}", file=sys.stderr, flush=True)


class VMUnavailable(Exception):
    """qemu cannot run here at all (binary, kernel or initramfs tool missing): tests skip
    (fail in CI)."""


class VMFailed(Exception):
    """The VM booted (or tried to) but did not finish: tests fail, with the console's tail."""


@dataclass
class CheckResult:
    name: str
    ok: bool
    value: dict = field(default_factory=dict)
    error: str | None = None
    seconds: float = 0.0
    log: str = ""

    def describe(self) -> str:
        text = f"guest check {self.name}: {self.error or 'failed'}"
        if self.log.strip():
            text += "\n--- its output ---\n" + self.log[-6000:]
        return text


@dataclass
class VMRun:
    accel: str
    kernel: str
    boot_s: float  # host wall time from qemu start to the guest's init running
    total_s: float
    results: dict[str, CheckResult]
    console: str  # the serial console log
    results_dir: Path
    notes: list[str] = field(default_factory=list)

    def result(self, name: str) -> CheckResult:
        if name not in self.results:
            raise KeyError(f"no guest check {name!r} ran (checks: {', '.join(self.results)})")
        return self.results[name]

    def summary(self) -> str:
        lines = [
            f"VM: kernel {self.kernel}, accel {self.accel}, boot {self.boot_s:.1f} s, "
            f"whole run {self.total_s:.1f} s"
        ] + self.notes
        for r in self.results.values():
            lines.append(f"  {r.name}: {'ok' if r.ok else 'FAILED'} ({r.seconds:.1f} s)")
        return "\n".join(lines)

    def report(self, max_lines: int = 25) -> str:
        """The summary and, per check, the first lines it logged (what a CI log shows)."""
        lines = [self.summary()]
        for r in self.results.values():
            logged = [x for x in r.log.splitlines() if x.strip()][:max_lines]
            if logged:
                lines.append(f"--- {r.name} ---")
                lines += [f"  {x}" for x in logged]
        return "\n".join(lines)


# --- what is needed -----------------------------------------------------------------------


def find_kernel() -> tuple[Path, str]:
    """The newest /boot/vmlinuz-VERSION whose /lib/modules/VERSION exists."""
    found = []
    for image in Path("/boot").glob("vmlinuz-*"):
        version = image.name.removeprefix("vmlinuz-")
        if (Path("/lib/modules") / version / "modules.dep").exists() and os.access(image, os.R_OK):
            found.append((_version_key(version), image, version))
    if not found:
        raise VMUnavailable(
            "no kernel: /boot/vmlinuz-* with /lib/modules/* (apt-get install linux-image-amd64)"
        )
    _, image, version = max(found)
    return image, version


def _version_key(version: str) -> tuple:
    return tuple(int(n) if n.isdigit() else n for n in re.split(r"[.-]", version))


def unavailable_reason() -> str | None:
    """Why the VM cannot run here, or None."""
    if platform_machine() != "x86_64":
        return f"the harness boots an x86_64 guest; this host is {platform_machine()}"
    if shutil.which(QEMU) is None:
        return f"{QEMU} not installed (apt-get install qemu-system-x86)"
    if shutil.which("mkinitramfs") is None:
        return "mkinitramfs not installed (apt-get install initramfs-tools)"
    try:
        find_kernel()
    except VMUnavailable as e:
        return str(e)
    return None


def platform_machine() -> str:
    return os.uname().machine


def build_initramfs(version: str, progress: Progress = print_progress) -> Path:
    """An initramfs that can mount a 9p root, built once per kernel into build/vm/ with a
    private copy of the initramfs-tools config (nothing in /etc or /boot is touched)."""
    conf_src = Path("/etc/initramfs-tools")
    recipe = f"{version} {' '.join(INITRAMFS_MODULES)} v1"
    tag = hashlib.sha256(recipe.encode()).hexdigest()[:12]
    out = BUILD / f"initrd-{version}-{tag}.img"
    if out.exists():
        return out
    progress(f"building an initramfs for {version} (once per kernel)")
    BUILD.mkdir(parents=True, exist_ok=True)
    conf = BUILD / f"initramfs-conf-{tag}-{os.getpid()}"  # private: sessions may overlap
    shutil.rmtree(conf, ignore_errors=True)
    if conf_src.is_dir():
        shutil.copytree(conf_src, conf, symlinks=True)
    else:
        (conf / "scripts").mkdir(parents=True)
    conf_file = conf / "initramfs.conf"
    text = conf_file.read_text() if conf_file.exists() else ""
    text = re.sub(r"(?m)^(MODULES|COMPRESS|BUSYBOX)=.*\n?", "", text)
    conf_file.write_text(text + "MODULES=list\nCOMPRESS=gzip\nBUSYBOX=auto\n")
    (conf / "modules").write_text("\n".join(INITRAMFS_MODULES) + "\n")
    tmp = out.with_suffix(f".{os.getpid()}.tmp")
    proc = subprocess.run(
        ["mkinitramfs", "-d", str(conf), "-o", str(tmp), version],
        capture_output=True,
        text=True,
        timeout=600,
    )
    if proc.returncode != 0 or not tmp.exists():
        raise VMFailed(f"mkinitramfs failed ({proc.returncode}): {proc.stderr[-2000:]}")
    tmp.rename(out)
    shutil.rmtree(conf, ignore_errors=True)
    return out


# --- one boot ------------------------------------------------------------------------------


def run_checks(
    checks: list[GuestCheck],
    results_dir: Path,
    *,
    boot_timeout_s: float = 300.0,
    accel: str | None = None,
    memory_mb: int = 2048,
    cpus: int = 2,
    init: Path = GUEST_INIT,
    shares: dict[str, Path] | None = None,
    progress: Progress = print_progress,
) -> VMRun:
    """Boot once, run `checks` in order inside the guest, return every result.

    accel: "kvm", "tcg" or "auto" (default: $FACEAR_VM_ACCEL or auto).
    init: the guest's PID 1 (another init, e.g. one that starts systemd, must in the end run
    `python -m hw_sim.vm.guest RESULTS/plan.json` and print the FACEAR-VM-DONE marker).
    shares: more host folders for the guest, read-only 9p shares by mount tag (an image tree
    the systemd boot overlays on the root, say).
    progress: gets a line per phase as it happens (a run takes minutes)."""
    reason = unavailable_reason()
    if reason:
        raise VMUnavailable(reason)
    kernel, version = find_kernel()
    initrd = build_initramfs(version, progress)
    if not os.access(init, os.X_OK):  # a checkout that lost the mode bit
        init.chmod(init.stat().st_mode | 0o111)
    results_dir = results_dir.resolve()
    results_dir.mkdir(parents=True, exist_ok=True)
    plan = {
        "repo": str(REPO),
        "python": sys.executable,
        "results": str(results_dir),
        "modules": KERNEL_MODULES,
        "checks": [
            {
                "name": c.name,
                "target": c.target,
                "modules": list(c.modules),
                "timeout_s": c.timeout_s,
            }
            for c in checks
        ],
    }
    (results_dir / "plan.json").write_text(json.dumps(plan, indent=2))
    budget = boot_timeout_s + sum(c.timeout_s + 10 for c in checks)
    mode = (accel or os.environ.get("FACEAR_VM_ACCEL") or "auto").lower()
    notes = []
    if mode in ("auto", "kvm") and kvm_usable():
        if mode == "auto" and kvm_hung_before():
            notes.append(
                f"KVM: hung on this host before ({KVM_VERDICT.relative_to(REPO)}): "
                "TCG straight away"
            )
        else:
            run = _boot(
                kernel,
                initrd,
                results_dir,
                "kvm",
                budget,
                memory_mb,
                cpus,
                KVM_PROBE_S,
                init,
                shares,
                progress,
            )
            if run is not None:
                return _collect(run, checks, version, notes)
            record_kvm_hang()
            progress(f"KVM: no console output within {KVM_PROBE_S:g} s: booting with TCG")
            notes.append(
                f"KVM: no console output within {KVM_PROBE_S:g} s (the guest hung): "
                "fell back to TCG"
            )
    elif mode == "kvm":
        notes.append("KVM: /dev/kvm not usable: fell back to TCG")
    run = _boot(
        kernel, initrd, results_dir, "tcg", budget, memory_mb, cpus, None, init, shares, progress
    )
    assert run is not None
    return _collect(run, checks, version, notes)


@dataclass
class _Boot:
    accel: str
    boot_s: float
    total_s: float
    console: str
    results_dir: Path


def _boot(
    kernel: Path,
    initrd: Path,
    results_dir: Path,
    accel: str,
    budget_s: float,
    memory_mb: int,
    cpus: int,
    probe_s: float | None,
    init: Path,
    shares: dict[str, Path] | None = None,
    progress: Progress = print_progress,
) -> _Boot | None:
    """One qemu run; None if `probe_s` passed with no console output (KVM hang). The
    console's phase lines go to `progress` as they come."""
    console_path = results_dir / f"console-{accel}.log"
    console_path.unlink(missing_ok=True)
    cmd = qemu_command(
        kernel, initrd, results_dir, console_path, accel, memory_mb, cpus, init, shares
    )
    (results_dir / f"qemu-{accel}.cmd").write_text(" ".join(cmd) + "\n")
    progress(f"booting {kernel.name} ({accel}), at most {budget_s:.0f} s")
    started = time.monotonic()
    stderr_path = results_dir / f"qemu-{accel}.stderr"
    with open(stderr_path, "w") as err:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=err, stderr=err)
    boot_s: float | None = None
    shown = 0  # console lines passed to `progress` (or skipped)
    try:
        while True:
            time.sleep(0.25)
            elapsed = time.monotonic() - started
            text = _read(console_path)
            shown = _show_phases(text, shown, elapsed, progress)
            if probe_s is not None and not text.strip() and elapsed > probe_s:
                return None
            if boot_s is None and UP in text:
                boot_s = elapsed
            if DONE in text or proc.poll() is not None:
                break
            if elapsed > budget_s:
                raise VMFailed(
                    f"the VM ({accel}) did not finish within {budget_s:.0f} s; "
                    f"console tail:\n{text[-4000:]}"
                )
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=30)  # the guest powers itself off after the marker
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    total = time.monotonic() - started
    text = _read(console_path)
    if DONE not in text:
        raise VMFailed(
            f"the VM ({accel}) stopped (qemu exit {proc.returncode}) before its checks "
            f"finished; qemu said: {_read(stderr_path)[-1000:]}\nconsole tail:\n"
            f"{text[-4000:]}"
        )
    return _Boot(accel, boot_s if boot_s is not None else total, total, text, results_dir)


def _show_phases(text: str, shown: int, elapsed: float, progress: Progress) -> int:
    """Pass the phase lines among the console's complete lines after the first `shown`;
    returns how many lines are done."""
    lines = text.split("\n")[:-1]  # the last one may still be being written
    for line in lines[shown:]:
        line = line.strip()
        if PHASE_LINE.match(line):
            progress(f"{elapsed:6.1f} s  {line}")
    return max(shown, len(lines))


def _read(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except FileNotFoundError:
        return ""


def _collect(run: _Boot, checks: list[GuestCheck], version: str, notes: list[str]) -> VMRun:
    results = {}
    for c in checks:
        path = run.results_dir / f"{c.name}.json"
        log = _read(run.results_dir / f"{c.name}.log")
        if not path.exists():
            results[c.name] = CheckResult(
                c.name,
                False,
                error="no result: the check did not finish (timed out or killed)",
                log=log,
            )
            continue
        data = json.loads(path.read_text())
        results[c.name] = CheckResult(
            c.name,
            bool(data.get("ok")),
            data.get("value") or {},
            data.get("error"),
            float(data.get("seconds", 0)),
            log,
        )
    m = re.search(rf"{DONE} rc=(\d+)", run.console)
    if m and m.group(1) != "0":
        notes.append(f"guest runner exit status {m.group(1)}")
    return VMRun(
        run.accel, version, run.boot_s, run.total_s, results, run.console, run.results_dir, notes
    )
