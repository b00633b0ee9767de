"""Fuzz: the three serial decoders of the simulated servo controller (hw_sim/serial_sim.py)
and the C decoder of the firmware (firmware/facear/src, through its host harness built with
gcc under AddressSanitizer and UndefinedBehaviorSanitizer). Random bytes, and the encoders'
own frames corrupted, truncated, interleaved with garbage and cut into random chunks: the
decoders return frames or resynchronise (counted), never raise; the same bytes in other chunks
decode alike; uncorrupted frames all come back; the C decoder takes the same decisions as the
Python one, frame for frame and counter for counter, without a sanitizer report."""

import math
import subprocess
import sys

import pytest
from fuzz_budget import MEMORY_LIMIT, Budget  # noqa: E402
from helpers import missing, need_tool  # noqa: E402
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from test_serial_firmware import CFLAGS, FW, parse_decoded, py_decode  # noqa: E402

from device.outputs import wire  # noqa: E402
from hw_sim.serial_sim import Decoded, make_decoder  # noqa: E402

budget = Budget()


@pytest.fixture(scope="module", autouse=True)
def report():
    yield
    rss = HARNESS_RSS[0] / 2**20
    print("\n" + budget.table() + f"\n(the C harness, a child process: at most {rss:.0f} MB RSS)")


pulses = st.dictionaries(st.integers(0, 23), st.floats(500, 2500), min_size=1, max_size=8)


@st.composite
def streams(draw, protocol: str) -> bytes:
    """Encoded frames of `protocol`, some corrupted, with garbage between them, or noise."""
    if draw(st.integers(0, 4)) == 0:
        return draw(st.binary(max_size=600))
    parts = []
    for seq in range(draw(st.integers(1, 8))):
        p = draw(pulses)
        if protocol == "facear":
            frame = wire.encode_facear(seq, draw(st.integers(0, 7)), wire.facear_values(p))
        elif protocol == "maestro":
            frame = wire.encode_maestro(p, draw(st.sampled_from(["mini", "micro"])))
        else:
            frame = wire.encode_ssc32(p, draw(st.integers(0, 5000)))
        frame = bytearray(frame)
        how = draw(st.sampled_from(["as is", "as is", "flip", "cut", "garbage"]))
        if how == "flip" and frame:
            i = draw(st.integers(0, len(frame) - 1))
            frame[i] ^= draw(st.integers(1, 255))
        elif how == "cut":
            frame = frame[: draw(st.integers(0, len(frame)))]
        elif how == "garbage":
            frame = draw(st.binary(max_size=40)) + frame
        parts.append(bytes(frame))
    return b"".join(parts)


def chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    return [data[a:b] for a, b in zip(points, points[1:], strict=False)]


def decode(protocol: str, parts: list[bytes]) -> tuple[list[Decoded], dict]:
    kwargs = (
        {"reply": lambda b: None, "position": lambda ch: 1500.0} if protocol == "maestro" else {}
    )
    dec = make_decoder(protocol, **kwargs)
    out: list[Decoded] = []
    for part in parts:
        got = dec.feed(part)
        assert isinstance(got, list)
        out += got
    stats = vars(dec.stats)
    assert all(isinstance(v, int) and v >= 0 for v in stats.values())
    for d in out:
        assert all(isinstance(ch, int) and 0 <= ch < 256 for ch in d.targets)
        assert all(math.isfinite(v) for v in (*d.targets.values(), *d.speeds.values()))
    return out, stats


def check_decoder(protocol: str, data: bytes, cuts: list[int]) -> str:
    whole, stats = decode(protocol, [data])
    split, split_stats = decode(protocol, chunks(data, cuts))
    assert [vars(d) for d in split] == [vars(d) for d in whole]  # chunking changes nothing
    assert split_stats == stats
    resynced = (
        stats["crc_errors"]
        + stats["bad_headers"]
        + stats["truncated"]
        + stats["bad_commands"]
        + stats["skipped_bytes"]
    )
    return ("frames" if whole else "no frame") + (", resync" if resynced else "")


@pytest.mark.parametrize("protocol", ["facear", "maestro", "ssc32"])
@given(data=st.data())
def test_fuzz_serial_decoders_decode_or_resync(protocol, data):
    stream = data.draw(streams(protocol))
    cuts = data.draw(st.lists(st.integers(0, 10_000), max_size=6))
    budget.run(f"serial decoder {protocol}", lambda: check_decoder(protocol, stream, cuts))


@pytest.mark.parametrize("protocol", ["facear", "maestro", "ssc32"])
@given(data=st.data())
def test_fuzz_clean_frames_all_come_back(protocol, data):
    frames = data.draw(st.lists(pulses, min_size=1, max_size=6))
    if protocol == "facear":
        stream = b"".join(
            wire.encode_facear(i, 1, wire.facear_values(p)) for i, p in enumerate(frames)
        )
    elif protocol == "maestro":
        stream = b"".join(wire.encode_maestro(p, "mini") for p in frames)
    else:
        stream = b"".join(wire.encode_ssc32(p) for p in frames)
    got, stats = decode(protocol, [stream])
    assert stats["crc_errors"] == stats["bad_headers"] == stats["bad_commands"] == 0
    merged: dict[int, float] = {}
    for d in got:
        merged.update(d.targets)
    last = {ch: v for p in frames for ch, v in p.items()}
    assert set(merged) == set(last)
    for ch, v in last.items():  # each protocol's resolution: 1 us, a quarter us
        assert abs(merged[ch] - v) <= 1.0


# ---------------------------------------------------------------- the C decoder

SANITIZE = [
    "-g",
    "-fsanitize=address,undefined",
    "-fno-sanitize-recover=all",
    "-fno-omit-frame-pointer",
]


@pytest.fixture(scope="module")
def c_decoder(tmp_path_factory):
    gcc = need_tool("gcc", "gcc")
    exe = tmp_path_factory.mktemp("fwfuzz") / "decode_stream_asan"
    flags = [f for f in CFLAGS if f != "-O2"] + ["-O1"]
    r = subprocess.run(
        [
            gcc,
            *flags,
            *SANITIZE,
            f"-I{FW / 'facear/src'}",
            str(FW / "facear/src/facear_frame.c"),
            str(FW / "host/decode_stream.c"),
            "-o",
            str(exe),
        ],
        capture_output=True,
        text=True,
    )
    if r.returncode != 0 and "asan" in r.stderr.lower():
        missing(
            f"gcc cannot build with AddressSanitizer here (apt-get install gcc): {r.stderr[-300:]}"
        )
    assert r.returncode == 0, r.stderr
    return exe


HARNESS_RSS = [0]  # the largest peak RSS of one harness run, bytes


# Runs the harness from a small interpreter and reports its peak RSS on the last line of
# stderr: a child forked from this (large) test process would count this process's pages.
MEASURED = (
    "import resource, subprocess, sys\n"
    "rc = subprocess.call(sys.argv[1:])\n"
    "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, file=sys.stderr)\n"
    "sys.exit(rc)\n"
)


def run_harness(exe, data: bytes) -> tuple[list[tuple[int, ...]], tuple[int, ...]]:
    """The C decoder on `data`, its own peak RSS checked against the budget."""
    r = subprocess.run([sys.executable, "-c", MEASURED, str(exe)], input=data, capture_output=True)
    *report, rss_kb = r.stderr.decode(errors="replace").rstrip().splitlines() or ["0"]
    assert r.returncode == 0, f"the C decoder failed (rc {r.returncode}): {report[-40:]!r}"
    HARNESS_RSS[0] = max(HARNESS_RSS[0], int(rss_kb) * 1024)
    assert int(rss_kb) * 1024 < MEMORY_LIMIT
    return parse_decoded(r.stdout.decode())


def compare_c(exe, data: bytes) -> str:
    frames, stats = run_harness(exe, data)
    assert (frames, stats) == py_decode(data)
    return "same as Python" + (", frames" if frames else "")


@given(data=st.data())
def test_fuzz_c_decoder_agrees_with_python_and_never_crashes(c_decoder, data):
    stream = data.draw(streams("facear") | st.binary(max_size=2000))
    budget.run("C decoder (ASan+UBSan)", lambda: compare_c(c_decoder, stream))
