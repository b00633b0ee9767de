"""device/v4l2/abi.py against the real ABI: gcc compiles hw_sim/v4l2_abi_probe.c with
<linux/videodev2.h> and prints every size, alignment, offset, request number and constant the
package uses; each must match the Python definitions exactly. Natively, and for the 32-bit
ABI with gcc -m32 (the layout of armhf and other 32-bit boards: 32-bit long and pointers,
so a 68-byte v4l2_buffer and other request numbers)."""

import ctypes
import subprocess
from pathlib import Path

import pytest
from helpers import missing, need_tool

from device.v4l2 import abi, formats

PROBE = Path(__file__).resolve().parents[1] / "hw_sim" / "v4l2_abi_probe.c"


def probe(tmp_path: Path, *flags: str) -> dict[str, dict]:
    gcc = need_tool("gcc", "gcc")
    exe = tmp_path / ("probe" + "".join(flags).replace("-", "_"))
    build = subprocess.run(
        [gcc, "-std=gnu11", "-Wall", "-Werror", *flags, str(PROBE), "-o", str(exe)],
        capture_output=True,
        text=True,
    )
    if build.returncode != 0:
        if flags and ("bits/" in build.stderr or "gnu/stubs" in build.stderr):
            flag = " ".join(flags)
            missing(f"gcc {flag} has no 32-bit libc headers (apt-get install gcc-multilib)")
        pytest.fail(f"the probe does not compile:\n{build.stderr}")
    out: dict[str, dict] = {"size": {}, "offset": {}, "ioctl": {}, "const": {}}
    for line in subprocess.run(
        [str(exe)], capture_output=True, text=True, check=True
    ).stdout.splitlines():
        kind, *rest = line.split()
        if kind == "size":
            out["size"][rest[0]] = (int(rest[1]), int(rest[2]))
        elif kind == "offset":
            out["offset"][(rest[0], rest[1])] = int(rest[2])
        else:
            out[kind][rest[0]] = int(rest[1])
    return out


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


def test_32bit_layout_matches_gcc_m32(tmp_path):
    c = probe(tmp_path, "-m32")
    ns32 = abi.layout(long_t=ctypes.c_int32, ulong_t=ctypes.c_uint32, ptr_t=ctypes.c_uint32)
    compare(c, ns32)
    assert c["size"]["v4l2_buffer"][0] == 68  # timeval of two 32-bit longs
    # a different request number from the 64-bit one: not pasted from one machine
    assert c["ioctl"]["VIDIOC_DQBUF"] != abi.ioctl_numbers(abi._native)["VIDIOC_DQBUF"] or (
        ctypes.sizeof(ctypes.c_long) == 4
    )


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
