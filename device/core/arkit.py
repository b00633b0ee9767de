"""ARKit blendshape names and the seed paper's names for its seven shapes.

ARKit's "Left" is the subject's own left, which appears on the image's right for a
non-mirrored camera. The seed names its shapes by the side of the image they are on.
"""

ARKIT_NAMES: tuple[str, ...] = (
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft",
    "eyeSquintLeft", "eyeWideLeft", "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight",
    "eyeLookOutRight", "eyeLookUpRight", "eyeSquintRight", "eyeWideRight", "jawForward",
    "jawLeft", "jawRight", "jawOpen", "mouthClose", "mouthFunnel", "mouthPucker", "mouthLeft",
    "mouthRight", "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthFrownRight",
    "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight",
    "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper",
    "mouthPressLeft", "mouthPressRight", "mouthLowerDownLeft", "mouthLowerDownRight",
    "mouthUpperUpLeft", "mouthUpperUpRight", "browDownLeft", "browDownRight", "browInnerUp",
    "browOuterUpLeft", "browOuterUpRight", "cheekPuff", "cheekSquintLeft", "cheekSquintRight",
    "noseSneerLeft", "noseSneerRight", "tongueOut",
)  # fmt: skip

# The seed's shapes in the order of its face_pairs table, with the ARKit name each drives
# on a non-mirrored camera (image-left is the subject's right).
SEED_TO_ARKIT: dict[str, str] = {
    "left_brow_raise": "browOuterUpRight",
    "right_brow_raise": "browOuterUpLeft",
    "jaw_open": "jawOpen",
    "left_smile": "mouthSmileRight",
    "right_smile": "mouthSmileLeft",
    "left_eye_closed": "eyeBlinkRight",
    "right_eye_closed": "eyeBlinkLeft",
}
ARKIT_TO_SEED: dict[str, str] = {v: k for k, v in SEED_TO_ARKIT.items()}
SEED_SHAPES: tuple[str, ...] = tuple(SEED_TO_ARKIT)
# The seed's seven shapes by their ARKit names, in the order summaries and scripts list them.
SEED_ARKIT: tuple[str, ...] = (
    "jawOpen",
    "mouthSmileLeft",
    "mouthSmileRight",
    "browOuterUpLeft",
    "browOuterUpRight",
    "eyeBlinkLeft",
    "eyeBlinkRight",
)
assert set(SEED_ARKIT) == set(SEED_TO_ARKIT.values())


def swap_side(name: str) -> str:
    """The same shape on the other side of the face (what a mirrored camera needs)."""
    for a, b in (("Left", "Right"), ("left_", "right_")):
        if a in name:
            return name.replace(a, b)
        if b in name:
            return name.replace(b, a)
    return name


def arkit_name(seed_name: str, mirror: bool = False) -> str:
    """The ARKit name a seed shape drives; `mirror` for selfie-style mirrored cameras."""
    name = SEED_TO_ARKIT[seed_name]
    return swap_side(name) if mirror else name
