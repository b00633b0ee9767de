"""The three wire protocols: encoders against documented bytes, and the simulated controller's
independent decoders against the encoders, corrupt input included."""

import binascii

import pytest

from device.outputs import wire
from hw_sim.serial_sim import FacearDecoder, MaestroDecoder, Ssc32Decoder

# ---- facear ----


def test_crc_check_value():
    # CRC-16/CCITT-FALSE's catalogued check value
    assert wire.crc16_ccitt_false(b"123456789") == 0x29B1
    # and an independent implementation: the standard library's CRC-CCITT (poly 0x1021,
    # no reflection) started at 0xFFFF
    for data in (b"", b"\x00", bytes(range(256)), b"FaceAR" * 50):
        assert wire.crc16_ccitt_false(data) == binascii.crc_hqx(data, 0xFFFF)


def test_facear_frame_bytes_match_the_spec_examples():
    # docs/serial-protocol.md's examples, CRC bytes included, copied from the page
    frame = wire.encode_facear(5, wire.FLAG_FACE, [1500, 1000, 2000])
    assert frame.hex(" ") == "fa ce 01 05 01 03 05 dc 03 e8 07 d0 59 8f"
    assert len(frame) == 8 + 2 * 3
    frame = wire.encode_facear(42, wire.FLAG_FAILSAFE, [1500, 0, 1250])
    assert frame.hex(" ") == "fa ce 01 2a 04 03 05 dc 00 00 04 e2 ff 97"
    frame = wire.encode_facear(200, wire.flags_byte(True, True, False), [1000] * 6)
    assert frame.hex(" ") == "fa ce 01 c8 03 06" + " 03 e8" * 6 + " 89 c8"
    assert wire.encode_facear(0, 0, []).hex(" ") == "fa ce 01 00 00 00 f2 74"


def test_facear_flags_and_gaps():
    assert wire.flags_byte(True, True, True) == 0x07
    assert wire.flags_byte(False, False, True) == wire.FLAG_FAILSAFE
    assert wire.facear_values({0: 1500.4, 3: 1999.6}) == [1500, 0, 0, 2000]
    empty = wire.encode_facear(0, 0, [])
    assert empty[:6] == bytes.fromhex("face01000000")
    with pytest.raises(ValueError):
        wire.encode_facear(0, 0, [1500] * 33)


def test_facear_decoder_round_trip():
    d = FacearDecoder()
    frames = [wire.encode_facear(i, i % 8, [1000 + i, 0, 2000 - i]) for i in range(300)]
    out = d.feed(b"".join(frames))
    assert len(out) == 300
    assert out[299].info == {"seq": 299 & 0xFF, "flags": 299 % 8, "count": 3}
    assert out[10].targets == {0: 1010.0, 2: 1990.0}  # 0 = not driven
    assert d.stats.crc_errors == 0 and d.stats.skipped_bytes == 0


def test_facear_decoder_rejects_corruption_and_resynchronises():
    good = [wire.encode_facear(i, 1, [1100 + i, 1200]) for i in range(6)]
    bad_crc = bytearray(good[1])
    bad_crc[7] ^= 0x40  # a flipped bit in a pulse
    truncated = good[2][:-3]
    wrong_version = bytearray(good[3])
    wrong_version[2] = 9
    stream = (
        b"\x00garbage\xfa"
        + good[0]
        + bytes(bad_crc)
        + truncated
        + b"\xfa\xce\xfa"
        + bytes(wrong_version)
        + good[4]
        + good[5]
    )
    d = FacearDecoder()
    # byte by byte, as a UART delivers it
    seqs = [f.info["seq"] for b in stream for f in d.feed(bytes([b]))]
    assert seqs == [0, 4, 5]
    assert d.stats.crc_errors >= 2  # the flipped bit and the truncated frame
    assert d.stats.bad_headers >= 1
    assert d.stats.skipped_bytes > 0


def test_a_frame_hidden_inside_a_rejected_one_is_found():
    inner = wire.encode_facear(42, 1, [1500])
    outer = bytearray(wire.encode_facear(7, 1, [0] * 10))
    outer[8 : 8 + len(inner)] = inner  # now the outer CRC fails, the inner frame is intact
    out = FacearDecoder().feed(bytes(outer))
    assert [f.info["seq"] for f in out] == [42]


# ---- Pololu Maestro ----


def test_maestro_set_target_matches_pololus_documented_bytes():
    # Pololu's Maestro manual, Set Target (compact protocol): channel 0 to 1500 us is
    # target 6000 quarter-microseconds -> 0x84, 0x00, 0x70, 0x2E
    assert wire.encode_maestro_set_target(0, 1500) == bytes([0x84, 0x00, 0x70, 0x2E])
    assert wire.maestro_target(1500) == 6000
    # the manual's rule: low 7 bits in the third byte, bits 7..13 in the fourth
    assert wire.encode_maestro_set_target(2, 2000) == bytes([0x84, 0x02, 8000 & 0x7F, 8000 >> 7])


def test_maestro_mini_sends_set_multiple_targets_per_run():
    data = wire.encode_maestro({3: 1500, 4: 2000, 5: 1000, 9: 1250}, "mini")
    assert data == bytes(
        [0x9F, 3, 3, 0x70, 0x2E, 0x40, 0x3E, 0x20, 0x1F, 0x84, 9, 5000 & 0x7F, 5000 >> 7]
    )


def test_maestro_micro_sends_one_set_target_per_channel():
    data = wire.encode_maestro({0: 1500, 1: 1000}, "micro")
    assert data == bytes([0x84, 0, 0x70, 0x2E, 0x84, 1, 0x20, 0x1F])
    assert 0x9F not in data


def test_maestro_targets_stay_14_bit():
    assert wire.maestro_target(10000) == 0x3FFF and wire.maestro_target(-5) == 0


def test_maestro_decoder_round_trip_and_recovery():
    d = MaestroDecoder()
    stream = (
        wire.encode_maestro({0: 1500, 1: 1600, 2: 1700}, "mini")
        + bytes([0x84, 0x00, 0x70])  # truncated: the next command byte aborts it
        + bytes([0xF3])  # an unknown command
        + b"\x05\x06"  # data bytes with no command
        + wire.encode_maestro({4: 1234.25}, "micro")
    )
    out = d.feed(stream)
    assert [o.targets for o in out] == [{0: 1500, 1: 1600, 2: 1700}, {4: 1234.25}]
    assert d.stats.truncated == 1 and d.stats.bad_commands == 1 and d.stats.skipped_bytes >= 2


def test_maestro_get_position_is_answered():
    replies = []
    d = MaestroDecoder(reply=replies.append, position=lambda ch: 1500.0)
    d.feed(bytes([0x90, 0x00]))
    assert replies == [bytes([6000 & 0xFF, 6000 >> 8])]


# ---- SSC-32 ----


def test_ssc32_group_move_line():
    assert wire.encode_ssc32({0: 1500, 5: 1750.4, 2: 999.6}) == b"#0P1500#2P1000#5P1750\r"
    assert wire.encode_ssc32({1: 1500}, time_ms=20) == b"#1P1500T20\r"


def test_ssc32_decoder_rejects_malformed_lines():
    d = Ssc32Decoder()
    out = d.feed(
        b"#0P1500#1P1600T20\r"
        + b"#0P15x0\r"
        + b"hello\r"
        + b"#3P9000\r"
        + wire.encode_ssc32({2: 2000})
    )
    assert [o.targets for o in out] == [{0: 1500, 1: 1600}, {2: 2000}]
    assert out[0].move_time == pytest.approx(0.02)
    assert d.stats.bad_commands == 3
