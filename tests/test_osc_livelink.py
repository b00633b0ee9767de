"""The Unreal Live Link Face packet: the layout Unreal's AppleARKitFaceSupport receiver reads
(network byte order, FString = int32 length + UTF-8), what naive third-party decoders assume,
and the units (weights 0..1, angles in radians)."""

import math
import socket
import struct

import pytest

from device.core.arkit import ARKIT_NAMES
from device.outputs.engines import LIVELINK_CURVES, decode_livelink, livelink_packet
from device.outputs.osc_out import OscOutput
from device.outputs.sample import Sample
from device.outputs.settings import OscSettings

FACE = Sample(
    0, 0.0, True, {"jawOpen": 0.75, "eyeBlinkRight": 0.25, "browInnerUp": 3.0}, (10.0, 30.0, 20.0)
)
DEV = "0f8fad5b-d9cb-469f-a165-70867728950e"  # 36 characters, like the app's UUID


def test_packet_layout_byte_by_byte():
    p = livelink_packet(FACE, "FaceAR", DEV, frame_number=1234, sub_frame=0.5, fps=60)
    off = 0
    assert p[0] == 6  # packet version (uint8)
    assert struct.unpack_from(">i", p, 1)[0] == 36 and p[5:41].decode() == DEV
    assert struct.unpack_from(">i", p, 41)[0] == 6 and p[45:51] == b"FaceAR"
    off = 51
    assert struct.unpack_from(">ifii", p, off) == (1234, 0.5, 60, 1)  # FQualifiedFrameTime
    assert p[off + 16] == 61  # EARFaceBlendShape::MAX
    values = struct.unpack_from(">61f", p, off + 17)
    assert len(p) == off + 17 + 61 * 4
    assert len(LIVELINK_CURVES) == 61 and LIVELINK_CURVES[:52] == ARKIT_NAMES
    assert values[ARKIT_NAMES.index("jawOpen")] == 0.75 and values[17] == 0.75  # Apple's order
    assert values[ARKIT_NAMES.index("eyeBlinkRight")] == 0.25
    assert values[ARKIT_NAMES.index("browInnerUp")] == 1.0  # clamped
    assert values[58:] == (0.0,) * 3  # eyes: not tracked


def test_head_angles_are_radians_in_arkits_face_frame():
    v = decode_livelink(livelink_packet(FACE, "s", DEV, 0, 0.0, 60))["values"]
    # yaw 30 degrees nose towards the image's right = turning to the subject's own left
    assert v["headYaw"] == pytest.approx(math.radians(30), rel=1e-6)
    assert v["headPitch"] == pytest.approx(math.radians(-10), rel=1e-6)  # nose up = negative
    assert v["headRoll"] == pytest.approx(math.radians(-20), rel=1e-6)
    m = decode_livelink(livelink_packet(FACE, "s", DEV, 0, 0.0, 60, mirror=True))["values"]
    assert m["headYaw"] == pytest.approx(-v["headYaw"]) and m["headRoll"] == pytest.approx(
        -v["headRoll"]
    )
    assert m["headPitch"] == pytest.approx(v["headPitch"])


def test_naive_decoders_read_the_same_bytes():
    # Some decoders read the first 4 bytes as a little-endian uint32 version (6) followed by
    # a '$' + 36-character id: with a 36-character device id those are the same bytes.
    p = livelink_packet(FACE, "FaceAR", DEV, 0, 0.0, 60)
    assert struct.unpack_from("<I", p, 0)[0] == 6 and p[4:5] == b"$"


def test_decoder_rejects_truncated_packets():
    p = livelink_packet(FACE, "FaceAR", DEV, 0, 0.0, 60)
    with pytest.raises(ValueError):
        decode_livelink(p[:-3])
    with pytest.raises(ValueError):
        decode_livelink(p[:30])


def test_output_sends_packets_over_udp():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(5.0)
    out = OscOutput(
        OscSettings(
            host="127.0.0.1", port=rx.getsockname()[1], protocol="livelink", livelink_subject="Rig1"
        )
    )
    out.start()
    out.send(Sample(0, 0.0, False))  # no face: the app sends no curves either
    out.send(FACE)
    data, _ = rx.recvfrom(2048)
    out.close()
    rx.close()
    doc = decode_livelink(data)
    assert doc["version"] == 6 and doc["subject"] == "Rig1" and doc["fps"] == 60
    assert len(doc["device_id"]) == 36  # a UUID made from the host name
    assert doc["values"]["jawOpen"] == 0.75
    assert out.stats()["sent"] == 1
