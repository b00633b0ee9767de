"""VMC and plain OSC to a real OSC peer: python-osc's UDP server on 127.0.0.1."""

import math
import threading
import time

import numpy as np
import pytest
from helpers import GUARD_S, wait_until
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_server import BlockingOSCUDPServer

from device.outputs.engines import map_name, unity_head_quaternion, vmc_messages
from device.outputs.osc_out import DEFAULT_PORTS, OscOutput
from device.outputs.sample import Sample
from device.outputs.settings import OscSettings


class Peer:
    """An OSC receiver recording (address, args) in arrival order (one datagram at a time)."""

    def __init__(self) -> None:
        self.messages: list[tuple[str, tuple]] = []
        d = Dispatcher()
        d.set_default_handler(self._record)
        self.server = BlockingOSCUDPServer(("127.0.0.1", 0), d)
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def _record(self, address: str, *args) -> None:
        self.messages.append((address, args))

    def wait_for(self, address: str, count: int = 1) -> bool:
        return wait_until(lambda: sum(a == address for a, _ in self.messages) >= count)

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def peer():
    p = Peer()
    yield p
    p.close()


FACE = Sample(
    3,
    0.1,
    True,
    {"jawOpen": 0.4, "eyeBlinkLeft": 1.7, "mouthSmileRight": math.nan},
    (10.0, 20.0, -5.0),
)


def test_vmc_blendshapes_apply_and_head_arrive(peer):
    out = OscOutput(OscSettings(host="127.0.0.1", port=peer.port))
    out.start()
    out.send(FACE)
    assert peer.wait_for("/VMC/Ext/Bone/Pos")
    out.close()
    vals = [args for a, args in peer.messages if a == "/VMC/Ext/Blend/Val"]
    assert vals[:2] == [("jawOpen", pytest.approx(0.4)), ("eyeBlinkLeft", 1.0)]  # clamped
    assert all(name != "mouthSmileRight" for name, _ in vals)  # NaN is not sent
    order = [a for a, _ in peer.messages]
    assert order[:4] == ["/VMC/Ext/Blend/Val"] * 2 + ["/VMC/Ext/Blend/Apply", "/VMC/Ext/Bone/Pos"]
    bone = next(args for a, args in peer.messages if a == "/VMC/Ext/Bone/Pos")
    assert bone[0] == "Head" and len(bone) == 8
    q = np.array(bone[4:])
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-6)
    assert q == pytest.approx(unity_head_quaternion(FACE.rotation), abs=1e-6)
    # close() sends the shapes back to 0 and the head home
    assert peer.wait_for("/VMC/Ext/Blend/Apply", 2)
    assert ("/VMC/Ext/Blend/Val", ("jawOpen", 0.0)) in peer.messages[4:]
    assert out.stats()["sent"] == 2 and out.stats()["dropped"] == 0  # two bundles


def test_vmc_without_bundles_sends_one_datagram_per_message(peer):
    out = OscOutput(OscSettings(host="127.0.0.1", port=peer.port, bundle=False))
    out.start()
    out.send(FACE)
    assert peer.wait_for("/VMC/Ext/Bone/Pos")
    out.close(timeout=GUARD_S)
    assert out.stats()["sent"] >= 4


def test_no_face_sends_nothing_over_vmc(peer):
    out = OscOutput(OscSettings(host="127.0.0.1", port=peer.port))
    out.start()
    out.send(Sample(0, 0.0, False))
    time.sleep(0.3)  # (the mailbox keeps only the newest sample: let the writer take it)
    assert peer.messages == [] and out.stats()["sent"] == 0
    out.send(FACE)
    assert peer.wait_for("/VMC/Ext/Blend/Apply")
    out.close()
    assert peer.wait_for("/VMC/Ext/Blend/Apply", 2)  # FACE, then neutral on close


def test_plain_mode(peer):
    out = OscOutput(OscSettings(host="127.0.0.1", port=peer.port, protocol="plain", names="pascal"))
    out.start()
    out.send(FACE)
    assert peer.wait_for("/facear/head")
    out.send(Sample(4, 0.2, False))
    assert peer.wait_for("/facear/face", 2)
    out.close()
    got = dict(peer.messages[:4])
    assert got["/facear/blend/JawOpen"] == (pytest.approx(0.4),)
    assert got["/facear/head"] == pytest.approx((10.0, 20.0, -5.0))
    assert [args for a, args in peer.messages if a == "/facear/face"] == [(1,), (0,)]


def test_name_styles_and_table():
    assert map_name("eyeBlinkLeft") == "eyeBlinkLeft"
    assert map_name("eyeBlinkLeft", "pascal") == "EyeBlinkLeft"
    assert map_name("eyeBlinkLeft", "lr") == "eyeBlink_L"
    assert map_name("mouthSmileRight", "lr") == "mouthSmile_R"
    assert map_name("jawOpen", "lr") == "jawOpen"
    table = {"jawOpen": "A", "tongueOut": ""}
    assert map_name("jawOpen", "pascal", table) == "A"
    msgs = vmc_messages(
        Sample(0, 0, True, {"jawOpen": 1.0, "tongueOut": 1.0}, None), "arkit", table
    )
    assert [m.params for m in msgs if m.address == "/VMC/Ext/Blend/Val"] == [["A", 1.0]]


def _rotate(q, v):
    x, y, z, w = q
    u = np.array([x, y, z])
    v = np.asarray(v, float)
    return v + 2 * np.cross(u, np.cross(u, v) + w * v)


def test_head_quaternion_in_unitys_left_handed_frame():
    # Unity: x right, y up, z forward; the avatar faces +z, its own left is -x.
    ident = unity_head_quaternion((0.0, 0.0, 0.0))
    assert ident == pytest.approx((0, 0, 0, 1))
    # Quaternion.Euler(0, 90, 0) is (0, 0.7071, 0, 0.7071): a turn to the avatar's right
    assert unity_head_quaternion((0.0, -90.0, 0.0)) == pytest.approx(
        (0, math.sqrt(0.5), 0, math.sqrt(0.5))
    )
    # yaw > 0: nose to the image's right = the subject's own left on a non-mirrored camera
    fwd = _rotate(unity_head_quaternion((0.0, 30.0, 0.0)), (0, 0, 1))
    assert fwd[0] == pytest.approx(-0.5) and fwd[2] == pytest.approx(math.sqrt(3) / 2)
    fwd_mirror = _rotate(unity_head_quaternion((0.0, 30.0, 0.0), mirror=True), (0, 0, 1))
    assert fwd_mirror[0] == pytest.approx(0.5)  # a mirrored image flips the side
    # pitch > 0: nose up
    assert _rotate(unity_head_quaternion((20.0, 0.0, 0.0)), (0, 0, 1))[1] > 0.3
    # roll > 0 (clockwise on screen): the head's top leans to the subject's own left
    assert _rotate(unity_head_quaternion((0.0, 0.0, 15.0)), (0, 1, 0))[0] < -0.2
    # the Euler order is Unity's (z, then x, then y)
    q = unity_head_quaternion((10.0, 20.0, 30.0))
    qx, qy, qz = (unity_head_quaternion(r) for r in ((10, 0, 0), (0, 20, 0), (0, 0, 30)))
    v = np.array([0.3, 0.5, 0.8])
    assert _rotate(q, v) == pytest.approx(_rotate(qy, _rotate(qx, _rotate(qz, v))))


def test_default_ports():
    assert DEFAULT_PORTS == {"vmc": 39539, "plain": 9000, "livelink": 11111}
    assert OscOutput(OscSettings(host="127.0.0.1")).port == 39539
