"""Byte encoders for the three serial wire protocols. Pure functions; docs/serial-protocol.md
specifies each with byte-level examples.

- facear: our binary frame for microcontroller firmware (sync, version, sequence, flags,
  16-bit pulses, CRC-16/CCITT-FALSE).
- maestro: Pololu Maestro compact protocol, targets in quarter-microseconds.
- ssc32: Lynxmotion SSC-32 ASCII group move.
"""

import struct
from collections.abc import Mapping

# ---- facear ----
SYNC = b"\xfa\xce"
VERSION = 1
MAX_CHANNELS = 32
FLAG_FACE = 0x01
FLAG_CALIBRATING = 0x02
FLAG_FAILSAFE = 0x04
HEADER_SIZE = 6  # sync (2), version, sequence, flags, count
CRC_SIZE = 2


def crc16_ccitt_false(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE: polynomial 0x1021, initial 0xFFFF, no reflection, no final XOR.
    crc16_ccitt_false(b"123456789") == 0x29B1."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def flags_byte(face: bool, calibrating: bool, failsafe: bool) -> int:
    return (
        (FLAG_FACE if face else 0)
        | (FLAG_CALIBRATING if calibrating else 0)
        | (FLAG_FAILSAFE if failsafe else 0)
    )


def encode_facear(seq: int, flags: int, values: list[int]) -> bytes:
    """One frame: values[i] is channel i's pulse in microseconds (0 = not driven).
    Multi-byte fields are big-endian; the CRC covers version .. last value."""
    if len(values) > MAX_CHANNELS:
        raise ValueError(f"a facear frame carries at most {MAX_CHANNELS} channels")
    body = bytes((VERSION, seq & 0xFF, flags & 0xFF, len(values)))
    body += struct.pack(f">{len(values)}H", *(min(max(int(v), 0), 0xFFFF) for v in values))
    return SYNC + body + struct.pack(">H", crc16_ccitt_false(body))


def facear_values(pulses: Mapping[int, float]) -> list[int]:
    """Channel -> pulse map as the frame's value list (channels 0 .. highest; gaps are 0)."""
    if not pulses:
        return []
    out = [0] * (max(pulses) + 1)
    for ch, us in pulses.items():
        out[ch] = int(round(us))
    return out


# ---- Pololu Maestro compact protocol ----
MAESTRO_SET_TARGET = 0x84
MAESTRO_SET_MULTIPLE = 0x9F
MAESTRO_MODELS = ("mini", "micro")
MAESTRO_CHANNELS = {"mini": 24, "micro": 6}
MAESTRO_PULSE_US = (64.0, 4095.75)  # a 14-bit target in quarter-microseconds


def maestro_target(us: float) -> int:
    """Microseconds -> the 14-bit target in quarter-microseconds."""
    return min(max(int(round(us * 4)), 0), 0x3FFF)


def _target_bytes(us: float) -> bytes:
    t = maestro_target(us)
    return bytes((t & 0x7F, (t >> 7) & 0x7F))


def encode_maestro_set_target(channel: int, us: float) -> bytes:
    """Set Target: 0x84, channel, low 7 bits, high 7 bits (1500 us on 0 -> 84 00 70 2E)."""
    return bytes((MAESTRO_SET_TARGET, channel & 0x7F)) + _target_bytes(us)


def encode_maestro(pulses: Mapping[int, float], model: str = "mini") -> bytes:
    """All channels in one write. Mini Maestro: Set Multiple Targets (0x9F, count, first
    channel, targets) for each run of consecutive channels, Set Target for a lone channel.
    Micro Maestro 6 (no 0x9F): one Set Target per channel."""
    if model not in MAESTRO_MODELS:
        raise ValueError(f"maestro model {model!r}; expected one of {', '.join(MAESTRO_MODELS)}")
    out = bytearray()
    channels = sorted(pulses)
    if model == "micro":
        for ch in channels:
            out += encode_maestro_set_target(ch, pulses[ch])
        return bytes(out)
    for run in _runs(channels):
        if len(run) == 1:
            out += encode_maestro_set_target(run[0], pulses[run[0]])
        else:
            out += bytes((MAESTRO_SET_MULTIPLE, len(run), run[0]))
            for ch in run:
                out += _target_bytes(pulses[ch])
    return bytes(out)


def _runs(channels: list[int]) -> list[list[int]]:
    runs: list[list[int]] = []
    for ch in channels:
        if runs and ch == runs[-1][-1] + 1:
            runs[-1].append(ch)
        else:
            runs.append([ch])
    return runs


# ---- Lynxmotion SSC-32 ----
SSC32_PULSE_US = (500.0, 2500.0)


def encode_ssc32(pulses: Mapping[int, float], time_ms: int = 0) -> bytes:
    """Group move: '#<ch>P<us>' per channel, then 'T<ms>' when time_ms > 0, then CR."""
    parts = [f"#{ch}P{int(round(pulses[ch]))}" for ch in sorted(pulses)]
    if time_ms > 0:
        parts.append(f"T{int(time_ms)}")
    return ("".join(parts) + "\r").encode("ascii")


PROTOCOLS = ("facear", "maestro", "ssc32")
PULSE_LIMITS = {"facear": (1.0, 65535.0), "maestro": MAESTRO_PULSE_US, "ssc32": SSC32_PULSE_US}
