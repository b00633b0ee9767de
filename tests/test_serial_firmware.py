"""The C decoder of the facear frame (firmware/) and the Arduino sketch that uses it
(examples/arduino/), built with gcc/g++ here and fed the exact bytes the Python encoder makes,
corrupt ones included. The sketch runs against a host stand-in for Arduino.h and Servo.h
(firmware/host/arduino_stub): the stand-in is the only mock, for a board we do not have."""

import random
import subprocess
from pathlib import Path

import pytest
from helpers import need_tool

from device.outputs import wire
from hw_sim.serial_sim import FacearDecoder

ROOT = Path(__file__).resolve().parent.parent
FW = ROOT / "firmware"
SKETCH = ROOT / "examples" / "arduino" / "facear_servo" / "facear_servo.ino"
CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic"]


@pytest.fixture(scope="module")
def decoder_exe(tmp_path_factory) -> Path:
    gcc = need_tool("gcc", "gcc")
    exe = tmp_path_factory.mktemp("fw") / "decode_stream"
    subprocess.run(
        [
            gcc,
            *CFLAGS,
            f"-I{FW / 'facear/src'}",
            str(FW / "facear/src/facear_frame.c"),
            str(FW / "host/decode_stream.c"),
            "-o",
            str(exe),
        ],
        check=True,
    )
    return exe


def c_decode(exe: Path, data: bytes) -> tuple[list[tuple[int, ...]], tuple[int, ...]]:
    out = subprocess.run([str(exe)], input=data, capture_output=True, check=True).stdout.decode()
    return parse_decoded(out)


def parse_decoded(out: str) -> tuple[list[tuple[int, ...]], tuple[int, ...]]:
    """The host decoder's output: a `frame ...` line per frame, then its counters."""
    frames, stats = [], ()
    for line in out.splitlines():
        kind, *nums = line.split()
        if kind == "frame":
            frames.append(tuple(int(n) for n in nums))
        else:
            stats = tuple(int(n) for n in nums)
    return frames, stats


def py_decode(data: bytes) -> tuple[list[tuple[int, ...]], tuple[int, ...]]:
    d = FacearDecoder()
    frames = []
    for f in d.feed(data):
        count = f.info["count"]
        pulses = [int(f.targets.get(i, 0)) for i in range(count)]
        frames.append((f.info["seq"], f.info["flags"], count, *pulses))
    s = d.stats
    return frames, (s.frames, s.crc_errors, s.bad_headers, s.skipped_bytes)


def encoded_stream(n: int, seed: int = 0) -> tuple[list[bytes], list[tuple[int, ...]]]:
    rng = random.Random(seed)
    frames, expect = [], []
    for i in range(n):
        count = rng.randint(0, 32)
        values = [rng.randint(1, 0xFFFF) for _ in range(count)]
        flags = rng.randint(0, 7)
        frames.append(wire.encode_facear(i, flags, values))
        expect.append((i & 0xFF, flags, count, *values))
    return frames, expect


def test_crc_matches_python(decoder_exe):
    # the harness decodes; a frame is only accepted if the C CRC equals the Python one
    frames, expect = encoded_stream(400)
    got, stats = c_decode(decoder_exe, b"".join(frames))
    assert got == expect
    assert stats == (400, 0, 0, 0)


def test_corrupt_input_is_rejected_and_resynchronised(decoder_exe):
    good = [wire.encode_facear(i, 1, [1100 + i, 1200]) for i in range(6)]
    bad_crc = bytearray(good[1])
    bad_crc[7] ^= 0x40
    wrong_version = bytearray(good[3])
    wrong_version[2] = 9
    stream = (
        b"\x00garbage\xfa"
        + good[0]
        + bytes(bad_crc)
        + good[2][:-3]
        + b"\xfa\xce\xfa"
        + bytes(wrong_version)
        + good[4]
        + good[5]
    )
    frames, stats = c_decode(decoder_exe, stream)
    assert [f[0] for f in frames] == [0, 4, 5]
    assert frames[1] == (4, 1, 2, 1104, 1200)
    frames_total, crc_errors, header_errors, skipped = stats
    assert frames_total == 3 and crc_errors >= 2 and header_errors >= 1 and skipped > 0
    # the independent Python decoder in hw_sim follows the same rules to the byte
    assert py_decode(stream) == (frames, stats)


def test_random_damage_never_yields_a_frame_that_was_not_sent(decoder_exe):
    frames, expect = encoded_stream(600, seed=3)
    rng = random.Random(11)
    damaged = bytearray()
    for f in frames:
        f = bytearray(f)
        r = rng.random()
        if r < 0.1:
            f[rng.randrange(len(f))] ^= 1 << rng.randrange(8)  # a bit error
        elif r < 0.15:
            del f[rng.randrange(len(f)) :]  # cut short
        elif r < 0.2:
            f[rng.randrange(len(f) + 1) : 0] = bytes(rng.randrange(256) for _ in range(3))
        damaged += f
    got, stats = c_decode(decoder_exe, bytes(damaged))
    assert set(got) <= set(expect)  # nothing invented
    assert len(got) >= int(0.75 * len(expect))  # the undamaged ones come through
    assert stats[1] > 0
    assert py_decode(bytes(damaged)) == (got, stats)


@pytest.fixture(scope="module")
def sketch_exe(tmp_path_factory) -> Path:
    gcc, gxx = need_tool("gcc", "gcc"), need_tool("g++", "g++")
    out = tmp_path_factory.mktemp("sketch")
    obj = out / "facear_frame.o"
    subprocess.run(
        [gcc, *CFLAGS, "-c", str(FW / "facear/src/facear_frame.c"), "-o", str(obj)], check=True
    )
    exe = out / "facear_servo"
    stub = FW / "host" / "arduino_stub"
    subprocess.run(
        [
            gxx,
            "-std=c++11",
            "-O2",
            "-Wall",
            "-Wextra",
            "-Werror",
            f"-I{FW / 'facear/src'}",
            f"-I{stub}",
            "-x",
            "c++",
            str(SKETCH),
            "-x",
            "none",
            str(stub / "host_main.cpp"),
            str(obj),
            "-o",
            str(exe),
        ],
        check=True,
    )
    return exe


def test_arduino_sketch_drives_servos_from_frames(sketch_exe):
    stream = (
        b"noise" + wire.encode_facear(1, 1, [1500, 0, 1800, 3000, 100, 1234]) + b"\xfa\xce\x01\x02"
    )  # a frame cut short at the end
    out = subprocess.run([str(sketch_exe)], input=stream, capture_output=True, check=True)
    writes = [tuple(int(x) for x in line.split()) for line in out.stdout.decode().splitlines()]
    pins = (3, 5, 6, 9, 10, 11)
    neutral = (1000, 1000, 1000, 1000, 1000, 1500)
    assert writes[:6] == [(0, p, n) for p, n in zip(pins, neutral, strict=True)]  # setup()
    # the frame: channel 1 is 0 (not driven); 3000 and 100 are clamped by the sketch
    assert [(p, us) for _, p, us in writes[6:11]] == [
        (3, 1500),
        (6, 1800),
        (9, 2500),
        (10, 500),
        (11, 1234),
    ]
    # then silence: the sketch's own failsafe returns every servo to neutral after 500 ms
    failsafe = writes[11:]
    assert [(p, us) for _, p, us in failsafe] == list(zip(pins, neutral, strict=True))
    assert all(490 <= t <= 520 for t, _, _ in failsafe)
