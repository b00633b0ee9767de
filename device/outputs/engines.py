"""What engines receive, as pure functions of a Sample: VMC and plain OSC messages (built with
python-osc) and the Unreal Live Link Face UDP packet. docs/osc.md documents each.

Head-rotation conventions. The pipeline gives (pitch, yaw, roll) in degrees in image terms:
yaw > 0 nose towards the image's right, pitch > 0 nose up, roll > 0 clockwise on screen. On a
non-mirrored camera the image's right is the subject's own left; `mirror` (tracking.mirror)
flips yaw and roll so that engines always get the subject's own directions.
"""

import math
import re
import struct
from collections.abc import Mapping

from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message import OscMessage
from pythonosc.osc_message_builder import OscMessageBuilder

from device.core.arkit import ARKIT_NAMES
from device.outputs.sample import Sample

NAME_STYLES = ("arkit", "pascal", "lr")


def map_name(name: str, style: str = "arkit", table: Mapping[str, str] | None = None) -> str:
    """An ARKit name in the receiver's spelling. `table` (user overrides) wins; an empty
    string in the table means "do not send this shape"."""
    if table and name in table:
        return table[name]
    if style == "pascal":
        return name[:1].upper() + name[1:]
    if style == "lr":
        return re.sub(r"(Left|Right)$", lambda m: "_" + m.group(1)[0], name)
    return name


def subject_angles(
    rotation: tuple[float, float, float], mirror: bool
) -> tuple[float, float, float]:
    """(pitch up, yaw to the subject's own left, roll towards the subject's own left shoulder)
    in degrees, from the pipeline's image-term rotation."""
    pitch, yaw, roll = rotation
    side = -1.0 if mirror else 1.0
    return pitch, side * yaw, side * roll


def unity_head_quaternion(
    rotation: tuple[float, float, float], mirror: bool = False
) -> tuple[float, float, float, float]:
    """(x, y, z, w) for the avatar's Head bone in Unity's left-handed frame (x right, y up,
    z forward; the avatar faces +z), as VMC receivers use it. Euler angles in Unity's order
    (z, then x, then y): turning left is a negative rotation about y, nose up negative about
    x, tilting towards the avatar's own left shoulder positive about z."""
    up, left, tilt_left = subject_angles(rotation, mirror)
    ex, ey, ez = -up, -left, tilt_left
    qx = _axis_quat((1.0, 0.0, 0.0), ex)
    qy = _axis_quat((0.0, 1.0, 0.0), ey)
    qz = _axis_quat((0.0, 0.0, 1.0), ez)
    return _qmul(_qmul(qy, qx), qz)


def _axis_quat(
    axis: tuple[float, float, float], degrees: float
) -> tuple[float, float, float, float]:
    h = math.radians(degrees) / 2
    s = math.sin(h)
    return axis[0] * s, axis[1] * s, axis[2] * s, math.cos(h)


def _qmul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def _msg(address: str, *args: tuple[str | float, str]) -> OscMessage:
    b = OscMessageBuilder(address=address)
    for value, kind in args:
        b.add_arg(value, kind)
    return b.build()


def _weights(
    sample: Sample, style: str, table: Mapping[str, str] | None
) -> list[tuple[str, float]]:
    out = []
    for name, v in sample.weights.items():
        mapped = map_name(name, style, table)
        if mapped and isinstance(v, int | float) and math.isfinite(v):
            out.append((mapped, min(max(float(v), 0.0), 1.0)))
    return out


def vmc_messages(
    sample: Sample,
    style: str = "arkit",
    table: Mapping[str, str] | None = None,
    mirror: bool = False,
) -> list[OscMessage]:
    """/VMC/Ext/Blend/Val per shape, /VMC/Ext/Blend/Apply, then the Head bone's pose."""
    if not sample.face:
        return []
    msgs = [
        _msg("/VMC/Ext/Blend/Val", (n, "s"), (v, "f")) for n, v in _weights(sample, style, table)
    ]
    if msgs:
        msgs.append(_msg("/VMC/Ext/Blend/Apply"))
    if sample.rotation is not None:
        q = unity_head_quaternion(sample.rotation, mirror)
        pose = [(0.0, "f")] * 3 + [(c, "f") for c in q]
        msgs.append(_msg("/VMC/Ext/Bone/Pos", ("Head", "s"), *pose))
    return msgs


def vmc_neutral(names: list[str]) -> list[OscMessage]:
    """Every shape sent so far back to 0 and the head to identity (on shutdown)."""
    msgs = [_msg("/VMC/Ext/Blend/Val", (n, "s"), (0.0, "f")) for n in names]
    msgs.append(_msg("/VMC/Ext/Blend/Apply"))
    ident = [(0.0, "f")] * 6 + [(1.0, "f")]
    msgs.append(_msg("/VMC/Ext/Bone/Pos", ("Head", "s"), *ident))
    return msgs


def plain_messages(
    sample: Sample, style: str = "arkit", table: Mapping[str, str] | None = None
) -> list[OscMessage]:
    """/facear/face 1|0, /facear/blend/<name> value, /facear/head pitch yaw roll (degrees,
    the pipeline's image terms)."""
    msgs = [_msg("/facear/face", (1 if sample.face else 0, "i"))]
    if not sample.face:
        return msgs
    msgs += [_msg(f"/facear/blend/{n}", (v, "f")) for n, v in _weights(sample, style, table)]
    if sample.rotation is not None:
        msgs.append(_msg("/facear/head", *[(float(a), "f") for a in sample.rotation]))
    return msgs


def bundle(msgs: list[OscMessage]) -> bytes:
    b = OscBundleBuilder(IMMEDIATELY)
    for m in msgs:
        b.add_content(m)
    return b.build().dgram


# ---- Unreal Live Link Face ----
LIVELINK_VERSION = 6
LIVELINK_CURVES = ARKIT_NAMES + (
    "headYaw",
    "headPitch",
    "headRoll",
    "leftEyeYaw",
    "leftEyePitch",
    "leftEyeRoll",
    "rightEyeYaw",
    "rightEyePitch",
    "rightEyeRoll",
)


def livelink_head(
    rotation: tuple[float, float, float] | None, mirror: bool
) -> tuple[float, float, float]:
    """(yaw, pitch, roll) in radians in ARKit's face-anchor frame (right-handed: x the face's
    own left, y up, z out of the face): yaw > 0 turning to the subject's own left, pitch > 0
    nose down, roll > 0 tilting towards the subject's own right shoulder."""
    if rotation is None:
        return 0.0, 0.0, 0.0
    up, left, tilt_left = subject_angles(rotation, mirror)
    return math.radians(left), math.radians(-up), math.radians(-tilt_left)


def livelink_packet(
    sample: Sample,
    subject: str,
    device_id: str,
    frame_number: int,
    sub_frame: float,
    fps: int,
    mirror: bool = False,
) -> bytes:
    """The packet the Live Link Face app sends (version 6), network byte order:
    uint8 version, device id and subject name as (int32 length, UTF-8 bytes), the frame time
    (int32 frame number, float32 sub-frame, int32 rate numerator, int32 denominator),
    uint8 count (61), then 61 float32: the 52 ARKit weights in Apple's order, head yaw, pitch,
    roll, left eye yaw, pitch, roll, right eye yaw, pitch, roll (angles in radians)."""
    values = [min(max(float(sample.weights.get(n, 0.0) or 0.0), 0.0), 1.0) for n in ARKIT_NAMES]
    values = [v if math.isfinite(v) else 0.0 for v in values]
    values += list(livelink_head(sample.rotation, mirror)) + [0.0] * 6  # eyes: not tracked
    dev, subj = device_id.encode(), subject.encode()
    return (
        struct.pack(">B", LIVELINK_VERSION)
        + struct.pack(">i", len(dev))
        + dev
        + struct.pack(">i", len(subj))
        + subj
        + struct.pack(">ifiiB", frame_number, sub_frame, fps, 1, len(values))
        + struct.pack(f">{len(values)}f", *values)
    )


def decode_livelink(data: bytes) -> dict[str, object]:
    """Parse a Live Link Face packet (for tests and tools): raises ValueError when malformed."""
    try:
        off = 0
        (version,) = struct.unpack_from(">B", data, off)
        off += 1
        strings = []
        for _ in range(2):
            (n,) = struct.unpack_from(">i", data, off)
            off += 4
            if n < 0 or off + n > len(data):
                raise ValueError("string length out of the packet")
            strings.append(data[off : off + n].decode())
            off += n
        frame, sub, fps, den, count = struct.unpack_from(">ifiiB", data, off)
        off += 17
        values = struct.unpack_from(f">{count}f", data, off)
        if off + 4 * count != len(data):
            raise ValueError(f"{len(data) - off - 4 * count} bytes after the values")
    except struct.error as e:
        raise ValueError(f"truncated Live Link packet ({e})") from None
    return {
        "version": version,
        "device_id": strings[0],
        "subject": strings[1],
        "frame": frame,
        "sub_frame": sub,
        "fps": fps,
        "denominator": den,
        "values": dict(zip(LIVELINK_CURVES, values, strict=False)),
    }
