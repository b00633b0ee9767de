"""device/v4l2/abi.py against the real ABI: gcc compiles hw_sim/v4l2_abi_probe.c with
<linux/videodev2.h> and prints every size, alignment, offset, request number and constant the
package uses; each must match the Python definitions exactly. Natively; for aarch64 and armhf
with Debian's cross compilers (the probe's values read from the assembly, nothing runs on the
target), armhf both as time32 (68-byte v4l2_buffer) and with _TIME_BITS=64 (80 bytes). Not
gcc -m32: that is i386, whose 64-bit fields align to 4 bytes (76 bytes with a 64-bit time_t),
and Debian's gcc-multilib cannot be installed beside the cross compilers."""

import ctypes
import re
import subprocess
from pathlib import Path

import pytest
from helpers import need_tool

from device.v4l2 import abi, formats

PROBE = Path(__file__).resolve().parents[1] / "hw_sim" / "v4l2_abi_probe.c"
TIME64 = ("-D_TIME_BITS=64", "-D_FILE_OFFSET_BITS=64")
ILP32 = {"long_t": ctypes.c_int32, "ulong_t": ctypes.c_uint32, "ptr_t": ctypes.c_uint32}
LP64 = {"long_t": ctypes.c_int64, "ulong_t": ctypes.c_uint64, "ptr_t": ctypes.c_uint64}


def parse(lines: list[str]) -> dict[str, dict]:
    out: dict[str, dict] = {"size": {}, "offset": {}, "ioctl": {}, "const": {}}
    for line in lines:
        kind, *rest = line.split()
        if kind == "size":
            out["size"][rest[0]] = (int(rest[1]), int(rest[2]))
        elif kind == "offset":
            out["offset"][(rest[0], rest[1])] = int(rest[2])
        else:
            out[kind][rest[0]] = int(rest[1])
    return out


def probe(tmp_path: Path, *flags: str) -> dict[str, dict]:
    gcc = need_tool("gcc", "gcc")
    exe = tmp_path / ("probe" + "".join(flags).replace("-", "_").replace("=", "_"))
    build = subprocess.run(
        [gcc, "-std=gnu11", "-Wall", "-Werror", *flags, str(PROBE), "-o", str(exe)],
        capture_output=True,
        text=True,
    )
    if build.returncode != 0:
        pytest.fail(f"the probe does not compile:\n{build.stderr}")
    run = subprocess.run([str(exe)], capture_output=True, text=True, check=True)
    return parse(run.stdout.splitlines())


def cross_probe(triplet: str, *flags: str) -> dict[str, dict]:
    """The probe compiled (-S) by `triplet`-gcc; its values come from the assembly's
    `.ascii "probe ..."` lines. A missing cross compiler is a missing part (helpers)."""
    gcc = need_tool(f"{triplet}-gcc", f"gcc-{triplet}")
    build = subprocess.run(
        [gcc, "-std=gnu11", "-Wall", "-Werror", "-S", "-DPROBE_ASM", *flags, str(PROBE), "-o", "-"],
        capture_output=True,
        text=True,
    )
    assert build.returncode == 0, f"{triplet}-gcc: the probe does not compile:\n{build.stderr}"
    values: dict[tuple[str, ...], int] = {}
    for words, number in re.findall(r'\.ascii\s+"probe ([^"]*?) [$#]?(-?\d+)\\n"', build.stdout):
        values[tuple(words.split())] = int(number) % (1 << 32) if int(number) < 0 else int(number)
    lines = []
    for key, v in values.items():
        if key[0] == "size":
            lines.append(f"size {key[1]} {v} {values[('align', key[1])]}")
        elif key[0] != "align":
            lines.append(" ".join(key) + f" {v}")
    assert lines, f"{triplet}-gcc: no probe lines in the assembly"
    return parse(lines)


def python_offsets(ns) -> dict[tuple[str, str], int]:
    """(struct, field) -> offset for every field, anonymous unions' members under their own
    names and named unions' members as `union.member`, as offsetof() writes them."""
    out = {}
    for name in abi.STRUCT_NAMES:
        struct = getattr(ns, name)
        anonymous = getattr(struct, "_anonymous_", ())
        for fname, ftype, *_ in struct._fields_:
            base = getattr(struct, fname).offset
            members = [m[0] for m in getattr(ftype, "_fields_", [])]
            if fname in anonymous:
                for m in members:
                    out[(name, m)] = base + getattr(ftype, m).offset
                continue
            out[(name, fname)] = base
            if issubclass(ftype, ctypes.Union):
                for m in members:
                    out[(name, f"{fname}.{m}")] = base + getattr(ftype, m).offset
    return out


def compare(c: dict[str, dict], ns) -> None:
    sizes = {
        n: (ctypes.sizeof(getattr(ns, n)), ctypes.alignment(getattr(ns, n)))
        for n in abi.STRUCT_NAMES
    }
    assert sizes == c["size"]
    ours = python_offsets(ns)
    missing_in_probe = sorted(set(ours) - set(c["offset"]))
    # the probe may name union members the package never touches; every one it names must match
    assert not missing_in_probe, f"fields the probe does not check: {missing_in_probe}"
    assert {k: ours.get(k) for k in c["offset"]} == c["offset"]
    assert abi.ioctl_numbers(ns) == c["ioctl"]


def test_native_layout_and_request_numbers_match_the_kernel_headers(tmp_path):
    c = probe(tmp_path)
    compare(c, abi._native)
    assert c["ioctl"] == abi.IOCTLS
    assert c["ioctl"]["VIDIOC_DQBUF"] == abi.VIDIOC_DQBUF


def test_aarch64_layout_matches_the_cross_compiler():
    c = cross_probe("aarch64-linux-gnu")
    compare(c, abi.layout(**LP64))
    assert c["size"]["v4l2_buffer"] == (88, 8)
    assert c["ioctl"]["VIDIOC_DQBUF"] == 0xC0585611


def test_armhf_time32_layout_is_what_the_package_sends_there():
    c = cross_probe("arm-linux-gnueabihf")
    ns = abi.layout(**ILP32)  # what ctypes builds on armhf: c_long is 32 bits
    compare(c, ns)
    assert c["size"]["v4l2_buffer"] == (68, 4)
    assert abi.ioctl_numbers(ns)["VIDIOC_DQBUF"] == c["ioctl"]["VIDIOC_DQBUF"] == 0xC0445611


def test_armhf_time64_layout_and_the_request_sent_there():
    """Built with a 64-bit time_t the header's v4l2_buffer has a 16-byte, 8-aligned timeval:
    80 bytes and another request number. The package keeps sending the 68-byte time32 one
    (VIDIOC_DQBUF_TIME32 to the kernel, which serves both: device/v4l2/abi.py)."""
    c = cross_probe("arm-linux-gnueabihf", *TIME64)
    compare(c, abi.layout(**ILP32, time_t=ctypes.c_int64))
    assert c["size"]["v4l2_buffer"] == (80, 8) and c["size"]["timeval"] == (16, 8)
    assert c["ioctl"]["VIDIOC_DQBUF"] == 0xC0505611  # _IOWR('V', 17, 80)
    sent = abi.ioctl_numbers(abi.layout(**ILP32))
    assert sent["VIDIOC_DQBUF"] == 0xC0445611 != c["ioctl"]["VIDIOC_DQBUF"]
    # the structures without a timeval are the same either way
    time32 = cross_probe("arm-linux-gnueabihf")
    assert c["ioctl"]["VIDIOC_G_FMT"] == time32["ioctl"]["VIDIOC_G_FMT"] == sent["VIDIOC_G_FMT"]


def test_constants_match_the_kernel_headers(tmp_path):
    c = probe(tmp_path)["const"]
    for name, value in abi.CONSTANTS.items():
        assert c.get(name) == value, name
    named = {f"V4L2_PIX_FMT_{f.name}": f.code for f in formats.PIXEL_FORMATS}
    assert {k: c[k] for k in named} == named


def test_fourcc_round_trip():
    assert abi.fourcc("YUYV") == 0x56595559
    assert abi.fourcc_str(abi.fourcc("Y16")) == "Y16 "
    assert abi.fourcc_str(abi.fourcc("Y16 ") | 1 << 31) == "Y16 -BE"
