"""A synthetic expressive-face video with known ground truth, built on a real photograph.

The photo is scikit-image's astronaut (public domain). Its 68 landmarks are found once with
dlib; then each frame moves them to script expressions and a head pose, and the photo is warped
piecewise-affinely (a triangle mesh over the landmarks, a ring around the head that moves with
it, and the fixed image border) so the face follows. Expressions move whole anatomical regions
(opening the jaw drops the chin, the jaw line and both lower lips; a smile lifts the corner and
its neighbours), not only the points the seed's pairs read, so the accuracy checks are not
circular. The photo's own expression is the zero point.

Other people (multi-person mode): any photo of ../shared/devdata/faces (120 people with 68
annotated points; never copied into the project) becomes a synthetic person in the same way: see
`load_person` for the placement, the depths and the photo's own pose, `split` for the derive /
report halves. The iris has no landmark, so each eye carries interior control points (its
centre and a ring around the iris, placed between the lids) that the eyeLook* shapes slide while
the lids stay. Shapes a 2-D warp cannot honestly show are named in NOT_SCRIPTED.

Output: a VP8 video in Matroska (lossy, ~12 MB a minute at 640x480; `lossless=True`: FFV1,
which OpenCV reads back exactly, ~600 MB a minute; a name ending in .avi: MJPG, see CODECS)
and a JSON ground truth with, per frame, the true landmarks and iris centres, the true amount
of each expression, the scripted pose and the head's angles. Everything is deterministic from
`seed` and the person. docs/synthetic.md describes it all.
"""

from __future__ import annotations

import json
import math
import os
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from device.core.arkit import SEED_ARKIT
from hw_sim.faces import SHARED_FACES, default_faces_dir

SIZE = (640, 480)
PERSON_SEED = 7  # the synthetic person's face depths
FPS = 30.0
CROP = (7, 0, 427, 320)  # x, y, w, h of the astronaut photo: 4:3 around the face

# Point weights of each expression's displacement, as index -> share of the full movement.
# Whatever moves the lower lip's centre vertically moves the mouth corners by half as much,
# as a real lower lip drags the corners.
JAW_LINE = {
    2: 0.05,
    3: 0.2,
    4: 0.4,
    5: 0.65,
    6: 0.85,
    7: 0.95,
    8: 1.0,
    9: 0.95,
    10: 0.85,
    11: 0.65,
    12: 0.4,
    13: 0.2,
    14: 0.05,
}
LOWER_LIP = dict.fromkeys((55, 56, 57, 58, 59, 65, 66, 67), 1.0)
CORNERS = {48: 0.5, 54: 0.5, 60: 0.5, 64: 0.5}
JAW_DROP = {**JAW_LINE, **LOWER_LIP, **CORNERS}
# A corner and its neighbours, upper and lower lip alike (so the lips keep their thickness).
CORNER_IMAGE_RIGHT = {54: 1.0, 64: 1.0, 53: 0.55, 63: 0.55, 65: 0.55, 55: 0.55, 52: 0.25, 56: 0.25}
CORNER_IMAGE_LEFT = {48: 1.0, 60: 1.0, 49: 0.55, 61: 0.55, 67: 0.55, 59: 0.55, 50: 0.25, 58: 0.25}
BROW_IMAGE_RIGHT = {26: 1.0, 25: 1.0, 24: 0.9, 23: 0.3, 22: 0.05}
BROW_IMAGE_LEFT = {17: 1.0, 18: 1.0, 19: 0.9, 20: 0.3, 21: 0.05}
# Eyelids: (upper point, the lower point it closes onto)
LIDS_IMAGE_RIGHT = ((43, 47), (44, 46))
LIDS_IMAGE_LEFT = ((37, 41), (38, 40))
MOUTH = range(48, 68)

# Movement at amount 1, in head widths (x right, y down in the upright face's frame).
JAW_OPEN_DROP = 0.22
SMILE_LIFT, SMILE_WIDEN = 0.08, 0.01
LID_CLOSE, LID_RISE = 0.85, 0.05  # share of the eye's opening closed by each lid


def _weighted(base: np.ndarray, weights: dict[int, float], dx: float, dy: float) -> np.ndarray:
    d = np.zeros_like(base)
    for i, w in weights.items():
        d[i] = (w * dx, w * dy)
    return d


Move = Callable[[np.ndarray, float, float], np.ndarray]


def _shift(weights: dict[int, float], dx: float, dy: float) -> Move:
    """Move the weighted points by (dx, dy) head widths at amount 1."""

    def move(lm: np.ndarray, a: float, hw: float) -> np.ndarray:
        return _weighted(lm, weights, a * dx * hw, a * dy * hw)

    return move


def _both(*moves: Move) -> Move:
    def move(lm: np.ndarray, a: float, hw: float) -> np.ndarray:
        return sum((m(lm, a, hw) for m in moves), np.zeros_like(lm))

    return move


def _lids(lids: tuple[tuple[int, int], ...], upper: float, lower: float) -> Move:
    """Upper lids move down by `upper` and lower lids up by `lower`, in shares of the eye's
    opening (negative `upper` opens the eye wider)."""

    def move(lm: np.ndarray, a: float, hw: float) -> np.ndarray:
        d = np.zeros_like(lm)
        for up, low in lids:
            gap = lm[low, 1] - lm[up, 1]
            d[up, 1] = a * upper * gap
            d[low, 1] = -a * lower * gap
        return d

    return move


def _pucker(lm: np.ndarray, a: float, hw: float) -> np.ndarray:
    d = np.zeros_like(lm)
    for i, w in {48: 1, 60: 1, 49: 0.5, 59: 0.5, 61: 0.5, 67: 0.5}.items():
        d[i, 0] = a * 0.07 * w * hw
    for i, w in {54: 1, 64: 1, 53: 0.5, 55: 0.5, 63: 0.5, 65: 0.5}.items():
        d[i, 0] = -a * 0.07 * w * hw
    return d


JAW_SIDE = {**JAW_LINE, **LOWER_LIP, **CORNERS}

# ARKit name -> displacement of the 68 points (subject's Left = image right).
EXPRESSIONS: dict[str, Move] = {
    # the seed's seven
    "jawOpen": _shift(JAW_DROP, 0.0, JAW_OPEN_DROP),
    "mouthSmileLeft": _shift(CORNER_IMAGE_RIGHT, SMILE_WIDEN, -SMILE_LIFT),
    "mouthSmileRight": _shift(CORNER_IMAGE_LEFT, -SMILE_WIDEN, -SMILE_LIFT),
    "browOuterUpLeft": _shift(BROW_IMAGE_RIGHT, 0.0, -0.09),
    "browOuterUpRight": _shift(BROW_IMAGE_LEFT, 0.0, -0.09),
    "eyeBlinkLeft": _lids(LIDS_IMAGE_RIGHT, LID_CLOSE, LID_RISE),
    "eyeBlinkRight": _lids(LIDS_IMAGE_LEFT, LID_CLOSE, LID_RISE),
    # beyond the seed
    "jawLeft": _shift(JAW_SIDE, 0.06, 0.0),
    "jawRight": _shift(JAW_SIDE, -0.06, 0.0),
    "mouthClose": _shift({**LOWER_LIP, **CORNERS}, 0.0, -0.05),
    "mouthFunnel": _both(_shift({62: 1.0}, 0.0, -0.035), _shift({66: 1.0}, 0.0, 0.035)),
    "mouthPucker": _pucker,
    "mouthLeft": _shift(dict.fromkeys(MOUTH, 1.0), 0.08, 0.0),
    "mouthRight": _shift(dict.fromkeys(MOUTH, 1.0), -0.08, 0.0),
    "mouthFrownLeft": _shift(CORNER_IMAGE_RIGHT, 0.0, 0.05),
    "mouthFrownRight": _shift(CORNER_IMAGE_LEFT, 0.0, 0.05),
    "mouthStretchLeft": _shift({54: 1.0, 64: 1.0, 53: 0.4, 55: 0.4, 63: 0.4, 65: 0.4}, 0.08, 0),
    "mouthStretchRight": _shift({48: 1.0, 60: 1.0, 49: 0.4, 59: 0.4, 61: 0.4, 67: 0.4}, -0.08, 0),
    "mouthPressLeft": _both(_shift({53: 1.0, 52: 0.3}, 0.0, 0.03),
                            _shift({55: 1.0, 56: 0.3}, 0.0, -0.03)),
    "mouthPressRight": _both(_shift({49: 1.0, 50: 0.3}, 0.0, 0.03),
                             _shift({59: 1.0, 58: 0.3}, 0.0, -0.03)),
    "eyeWideLeft": _lids(LIDS_IMAGE_RIGHT, -0.6, 0.0),
    "eyeWideRight": _lids(LIDS_IMAGE_LEFT, -0.6, 0.0),
    "eyeSquintLeft": _lids(LIDS_IMAGE_RIGHT, 0.0, 0.5),
    "eyeSquintRight": _lids(LIDS_IMAGE_LEFT, 0.0, 0.5),
    "cheekSquintLeft": _both(_shift({14: 1.0, 15: 0.7, 13: 0.5}, 0.03, -0.01),
                             _lids(LIDS_IMAGE_RIGHT, 0.0, 0.05)),
    "cheekSquintRight": _both(_shift({2: 1.0, 1: 0.7, 3: 0.5}, -0.03, -0.01),
                              _lids(LIDS_IMAGE_LEFT, 0.0, 0.05)),
    "browInnerUp": _shift({21: 1.0, 22: 1.0, 20: 0.5, 23: 0.5}, 0.0, -0.08),
    "browDownLeft": _both(_shift(dict.fromkeys(range(22, 27), 1.0), 0.0, 0.06),
                          _shift({22: 1.0, 23: 0.5}, -0.015, 0.0)),
    "browDownRight": _both(_shift(dict.fromkeys(range(17, 22), 1.0), 0.0, 0.06),
                           _shift({21: 1.0, 20: 0.5}, 0.015, 0.0)),
}  # fmt: skip
SEED_EXPRESSIONS = SEED_ARKIT  # the seed's seven, in the order the scripts drive them


def _toward(pairs: dict[int, tuple[int, float]]) -> Move:
    """Each point moves vertically toward its partner by a share of their gap (a lip rolled in:
    the outer edge of its red comes to the inner edge)."""

    def move(lm: np.ndarray, a: float, hw: float) -> np.ndarray:
        d = np.zeros_like(lm)
        for i, (j, share) in pairs.items():
            d[i, 1] = a * share * (lm[j, 1] - lm[i, 1])
        return d

    return move


UPPER_LIP_CENTRE = {50: 1.0, 51: 1.0, 52: 1.0, 61: 1.0, 62: 1.0, 63: 1.0, 49: 0.5, 53: 0.5}
LOWER_LIP_CENTRE = {56: 1.0, 57: 1.0, 58: 1.0, 65: 1.0, 66: 1.0, 67: 1.0, 55: 0.5, 59: 0.5}
CHIN = {7: 0.6, 8: 1.0, 9: 0.6}

# Shapes beyond the 29 (the more-shapes scenario): kept apart from EXPRESSIONS so the
# all-shapes scenario and its figures stay as they were.
MORE_EXPRESSIONS: dict[str, Move] = {
    # the red of the lip shrinks: its outer edge rolls in toward the inner edge
    "mouthRollUpper": _toward({49: (61, 0.5), 50: (61, 0.75), 51: (62, 0.75), 52: (63, 0.75),
                               53: (63, 0.5)}),
    "mouthRollLower": _toward({59: (67, 0.5), 58: (67, 0.75), 57: (66, 0.75), 56: (65, 0.75),
                               55: (65, 0.5)}),
    # the centre of the upper lip pushed up and out, the corners stay
    "mouthShrugUpper": _shift(UPPER_LIP_CENTRE, 0.0, -0.035),
    # the chin raiser: the lower lip pushes up (and the upper lip with it), the chin's soft
    # tissue rises, the corners stay: the mouth arches, its opening hardly changes
    "mouthShrugLower": _both(_shift(LOWER_LIP_CENTRE, 0.0, -0.04),
                             _shift(UPPER_LIP_CENTRE, 0.0, -0.02), _shift(CHIN, 0.0, -0.02)),
    # the nose wing and the upper lip beside it rise on that side
    "noseSneerLeft": _shift({35: 1.0, 34: 0.5, 33: 0.1, 53: 0.55, 52: 0.45, 63: 0.4, 54: 0.15},
                            0.004, -0.035),
    "noseSneerRight": _shift({31: 1.0, 32: 0.5, 33: 0.1, 49: 0.55, 50: 0.45, 61: 0.4, 48: 0.15},
                             -0.004, -0.035),
}  # fmt: skip

# Eyes: the 68 points, upper lid points, lower lid points (from the first corner's side).
EYE_IMAGE_LEFT = (36, 39, (37, 38), (41, 40))  # the subject's right eye
EYE_IMAGE_RIGHT = (42, 45, (43, 44), (47, 46))  # the subject's left eye
EYES = (EYE_IMAGE_LEFT, EYE_IMAGE_RIGHT)
IRIS_RING = 8  # points around the iris, besides its centre
IRIS_RU, IRIS_RV = 0.22, 0.22  # the ring's half-size: eye widths along, lid gaps across
GAZE_U, GAZE_V = 0.13, 0.2  # iris travel at amount 1: eye widths sideways, lid gaps up/down
# eyeLook* -> (eye index in EYES, du toward the image's right, dv toward the upper lid)
GAZE: dict[str, tuple[int, float, float]] = {
    "eyeLookInLeft": (1, -GAZE_U, 0.0), "eyeLookOutLeft": (1, GAZE_U, 0.0),
    "eyeLookUpLeft": (1, 0.0, GAZE_V), "eyeLookDownLeft": (1, 0.0, -GAZE_V),
    "eyeLookInRight": (0, GAZE_U, 0.0), "eyeLookOutRight": (0, -GAZE_U, 0.0),
    "eyeLookUpRight": (0, 0.0, GAZE_V), "eyeLookDownRight": (0, 0.0, -GAZE_V),
}  # fmt: skip
NEW_SHAPES = (*MORE_EXPRESSIONS, *GAZE)
ALL_SHAPES = (*EXPRESSIONS, *NEW_SHAPES)

# The ARKit shapes the generator does not script, and why: a 2-D warp of one photo would
# fake them.
NOT_SCRIPTED: dict[str, str] = {
    "cheekPuff": "a puffed cheek is a change of depth; its outline hardly moves in the image",
    "jawForward": "the jaw moves toward the camera: a change of depth",
    "tongueOut": "the photo has no tongue to show",
    "mouthDimpleLeft": "a dimple is shading in the skin, not a movement of the points",
    "mouthDimpleRight": "a dimple is shading in the skin, not a movement of the points",
    "mouthUpperUpLeft": "it bares the teeth, which a closed-mouth photo does not have",
    "mouthUpperUpRight": "it bares the teeth, which a closed-mouth photo does not have",
    "mouthLowerDownLeft": "it bares the teeth, which a closed-mouth photo does not have",
    "mouthLowerDownRight": "it bares the teeth, which a closed-mouth photo does not have",
}


@dataclass
class Pose:
    """Head pose in degrees (the tracker's conventions: yaw > 0 nose to the image's right,
    pitch > 0 nose up, roll > 0 clockwise on screen), translation in pixels, and scale."""

    roll: float = 0.0
    yaw: float = 0.0
    pitch: float = 0.0
    tx: float = 0.0
    ty: float = 0.0
    scale: float = 1.0

    def to_json(self) -> dict[str, float]:
        return {k: round(v, 6) for k, v in self.__dict__.items()}


@dataclass
class Script:
    """Per-frame expression amounts and poses, with named takes (frame ranges)."""

    amounts: list[dict[str, float]] = field(default_factory=list)
    poses: list[Pose] = field(default_factory=list)
    takes: dict[str, tuple[int, int]] = field(default_factory=dict)

    def hold(self, frames: int, amounts: dict[str, float] | None = None) -> None:
        for _ in range(frames):
            self.amounts.append(dict(amounts or {}))
            self.poses.append(Pose())

    def turn(self, frames: int, amounts: dict[str, float] | None = None, **peaks: float) -> None:
        """One full sine period of head motion with a neutral face (or `amounts` held): each
        keyword (a Pose field) swings to +peak and -peak; scale swings around 1."""
        for i in range(frames):
            ph = math.sin(2 * math.pi * i / frames)
            fields = {k: (1.0 + v * ph if k == "scale" else v * ph) for k, v in peaks.items()}
            self.amounts.append(dict(amounts or {}))
            self.poses.append(Pose(**fields))

    def bump(self, shape: str, peak: float, ramp: int, hold: int, gap: int) -> None:
        """Ease `shape` from 0 to `peak`, hold, ease back, then rest."""
        env = [peak * 0.5 * (1 - math.cos(math.pi * i / ramp)) for i in range(1, ramp + 1)]
        for a in env + [peak] * hold + env[::-1][1:] + [0.0] * (gap + 1):
            self.amounts.append({shape: a} if a > 0 else {})
            self.poses.append(Pose())

    def take(self, name: str, start: int) -> None:
        self.takes[name] = (start, len(self.amounts))


def _calibration_then_test(shapes: tuple[str, ...], bumps: int, seed: int) -> Script:
    """A still second (the neutral-face step), a calibration take that pulls each shape to
    its maximum in turn, then a test take with each shape at `bumps` random amounts in a
    shuffled order."""
    rng = np.random.default_rng(seed)
    s = Script()
    s.hold(20)
    for shape in shapes:
        s.bump(shape, 1.0, ramp=8, hold=4, gap=4)
    s.hold(10)
    s.take("calibration", 0)
    start = len(s.amounts)
    for shape in (shapes[i] for i in rng.permutation(len(shapes))):
        for peak in rng.uniform(0.2, 1.0, size=bumps):
            s.bump(shape, round(float(peak), 3), ramp=6, hold=3, gap=3)
    s.hold(6)
    s.take("test", start)
    return s


def script_calib_test(seed: int = 0) -> Script:
    """The seed's seven expressions: calibration take, then the test take (3 amounts each)."""
    return _calibration_then_test(SEED_EXPRESSIONS, 3, seed)


def script_all_shapes(seed: int = 0) -> Script:
    """Every scripted expression (29 ARKit shapes): calibration take, then 2 amounts each."""
    return _calibration_then_test(tuple(EXPRESSIONS), 2, seed)


def script_more_shapes(seed: int = 0) -> Script:
    """The shapes beyond the 29 (NEW_SHAPES: lip rolls and shrugs, nose sneers, the eight eye
    gazes): calibration take, then 2 amounts each. A scenario of its own, so the all-shapes
    figures stay comparable."""
    return _calibration_then_test(NEW_SHAPES, 2, seed)


# Held expressions of the head scenario: take name -> amounts.
HELD = {
    "jaw": {"jawOpen": 0.6},
    "smile": {"mouthSmileLeft": 0.7, "mouthSmileRight": 0.7},
    "brows": {"browOuterUpLeft": 0.7, "browOuterUpRight": 0.7},
    "blink": {"eyeBlinkLeft": 0.5, "eyeBlinkRight": 0.5},
}
HEAD_AXES = ("roll", "yaw", "pitch")


def script_head(seed: int = 0) -> Script:
    """Pure-axis head takes with known angles: a still second, then roll, yaw and pitch each
    one sine period to +/-20 degrees (2 s), with a neutral face ("neutral", "roll", "yaw",
    "pitch") and then with each of HELD's expressions held ("smile", "smile-roll", ...). The
    still take before each set is the reference its sweeps' weight changes are measured from."""
    s = Script()
    for name, amounts in {"neutral": {}, **HELD}.items():
        start = len(s.amounts)
        s.hold(15, amounts)
        s.take(name, start)
        for axis in HEAD_AXES:
            start = len(s.amounts)
            s.turn(60, amounts, **{axis: 20.0})
            s.take(axis if name == "neutral" else f"{name}-{axis}", start)
    return s


def script_sampler(seed: int = 0) -> Script:
    """A short clip of the generator's parts (the tests' cached multi-person clip): a still
    face, a gaze, a rolled lip, an open jaw, a pitch and a yaw swing."""
    s = Script()
    s.hold(6)
    s.take("still", 0)
    for shape in ("eyeLookOutLeft", "eyeLookUpRight", "mouthRollLower", "jawOpen"):
        start = len(s.amounts)
        s.bump(shape, 1.0, ramp=3, hold=2, gap=1)
        s.take(shape, start)
    for axis in ("pitch", "yaw"):
        start = len(s.amounts)
        s.turn(12, None, **{axis: 20.0})
        s.take(axis, start)
    return s


def script_motion(seed: int = 0) -> Script:
    """A neutral face under pure head motion: roll, yaw and pitch to +/-20 degrees, then
    translation and scale; each its own take."""
    s = Script()
    s.hold(15)
    s.take("neutral", 0)
    for name, peaks in (
        ("roll", {"roll": 20.0}),
        ("yaw", {"yaw": 20.0}),
        ("pitch", {"pitch": 20.0}),
        ("translation", {"tx": 30.0, "ty": 15.0, "scale": 0.12}),
    ):
        start = len(s.amounts)
        s.turn(90, None, **peaks)
        s.take(name, start)
    s.takes["motion"] = (15, len(s.amounts))
    return s


def script_still(seed: int = 0) -> Script:
    """A still neutral face: with camera noise, for jitter."""
    s = Script()
    s.hold(150)
    s.take("still", 0)
    return s


def script_step(seed: int = 0) -> Script:
    """jawOpen steps from 0 to 1 and back: the delay of each step shows the lag."""
    s = Script()
    s.hold(30)
    s.take("before", 0)
    s.hold(30, {"jawOpen": 1.0})
    s.take("open", 30)
    s.hold(30)
    s.take("closed", 60)
    return s


SCENARIOS: dict[str, Callable[[int], Script]] = {
    "calib-test": script_calib_test,
    "all-shapes": script_all_shapes,
    "motion": script_motion,
    "still": script_still,
    "step": script_step,
    "more-shapes": script_more_shapes,
    "head": script_head,
    "sampler": script_sampler,
}


ASTRONAUT = "astronaut"
SPLITS = ("derive", "report")


@dataclass(frozen=True)
class BaseFace:
    image: np.ndarray  # BGR, SIZE
    landmarks: np.ndarray  # (68, 2) float64
    name: str = ASTRONAUT
    # per point: head widths behind the nose tip along the camera's axis (None: the
    # astronaut's person_depths(), as the frontal photo it is taken to be)
    depths: np.ndarray | None = None
    depth_scale: float | None = None  # pixels per head width at the nose (None: head_width)
    photo_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)  # pitch, yaw, roll of the photo
    iris: tuple[tuple[float, float], ...] = ((0.5, 0.5), (0.5, 0.5))  # per eye of EYES: (u, v)

    @property
    def head_width(self) -> float:
        return float(self.landmarks[16, 0] - self.landmarks[0, 0])


@cache
def base_face() -> BaseFace:
    """The astronaut, cropped 4:3 around the face and scaled to SIZE, with its landmarks."""
    import dlib
    import skimage.data

    from device.tracking.landmarks import find_dlib_model

    x, y, w, h = CROP
    rgb = skimage.data.astronaut()[y : y + h, x : x + w]
    image = cv2.resize(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), SIZE, interpolation=cv2.INTER_CUBIC)
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    faces = dlib.get_frontal_face_detector()(gray, 0)
    if len(faces) != 1:
        raise RuntimeError(f"expected one face in the astronaut photo, found {len(faces)}")
    shape = dlib.shape_predictor(str(find_dlib_model()))(gray, faces[0])
    lm = np.array([(p.x, p.y) for p in shape.parts()], dtype=np.float64)
    return BaseFace(image, lm, iris=iris_centres(gray, lm))


# --- other people: the photos of ../shared/devdata/faces -----------------------------------
PERSON_JAW_PX = (150, 200)  # apparent jaw width (points 0 to 16) of a placed person, pixels
PERSON_CENTRE = (320.0, 250.0)  # where the mean of a placed person's 68 points goes


def faces_dir(folder: str | Path | None = None) -> Path:
    """`folder`, else $FACEAR_FACES, else ../shared/devdata/faces beside the repository
    (the path, present or not: the error that finds it absent names it)."""
    if folder:
        return Path(folder)
    return default_faces_dir() or SHARED_FACES


@cache
def _annotations(folder: Path) -> dict[str, tuple[str, np.ndarray]]:
    """Person name (the file's stem) -> (file name, 68 points), from folder/landmarks.json."""
    path = folder / "landmarks.json"
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: no such file; the multi-person mode needs the photos and their "
            "landmarks.json (--faces DIR or $FACEAR_FACES)"
        )
    doc = json.loads(path.read_text())
    faces = doc.get("faces") if isinstance(doc, dict) else None
    if not isinstance(faces, dict) or not faces:
        raise ValueError(f'{path}: expected {{"faces": {{file name: [[x, y] x 68]}}}}')
    out = {}
    for file, pts in faces.items():
        a = np.asarray(pts, np.float64)
        if a.shape != (68, 2):
            raise ValueError(f"{path}: faces[{file!r}]: expected 68 [x, y] points, got {a.shape}")
        out[Path(file).stem] = (file, a)
    return out


def person_names(folder: str | Path | None = None) -> list[str]:
    return sorted(_annotations(faces_dir(folder)))


def split(names: Iterable[str]) -> dict[str, str]:
    """The derive / report halves: the names in sorted order, alternately derive and report
    (so both halves span the alphabet, and adding a person moves only those after it)."""
    return {n: SPLITS[i % 2] for i, n in enumerate(sorted(names))}


def people(which: str, folder: str | Path | None = None) -> list[str]:
    """The names of `which` ("derive", "report" or "all"), sorted."""
    names = person_names(folder)
    if which == "all":
        return names
    if which not in SPLITS:
        raise ValueError(f"unknown people {which!r}; expected derive, report or all")
    halves = split(names)
    return [n for n in names if halves[n] == which]


def _person_seed(name: str) -> int:
    return zlib.crc32(name.encode())


def _placement(lm: np.ndarray, name: str) -> np.ndarray:
    """The 2x3 similarity that levels the eye line (an in-plane turn, exact), scales the face to
    its jaw width in PERSON_JAW_PX (fixed per person) and centres it at PERSON_CENTRE."""
    eyes = lm[45] - lm[36]
    lo, hi = PERSON_JAW_PX
    jaw = lo + _person_seed(name) % (hi - lo + 1)
    c = lm.mean(axis=0)
    m = cv2.getRotationMatrix2D(
        (float(c[0]), float(c[1])),
        math.degrees(math.atan2(eyes[1], eyes[0])),
        jaw / float(np.linalg.norm(lm[16] - lm[0])),
    )
    m[:, 2] += np.array(PERSON_CENTRE) - c
    return m


def _place(photo: np.ndarray, m: np.ndarray) -> np.ndarray:
    """The photo moved by `m` into a SIZE frame; beyond its edges, its border smeared outward
    and blurred (no hard streaks, no mirrored faces for a detector to find)."""
    img = cv2.warpAffine(photo, m, SIZE, flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
    inside = cv2.warpAffine(
        np.full(photo.shape[:2], 255, np.uint8),
        m,
        SIZE,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    inside = cv2.erode(inside, np.ones((9, 9), np.uint8))
    alpha = cv2.GaussianBlur(inside.astype(np.float32) / 255, (0, 0), 3)[..., None]
    blurred = cv2.GaussianBlur(img, (0, 0), 10).astype(np.float32)
    return np.clip(alpha * img + (1 - alpha) * blurred + 0.5, 0, 255).astype(np.uint8)


def _photo_pose(
    lm: np.ndarray, depths: np.ndarray
) -> tuple[tuple[float, float, float], np.ndarray, float]:
    """The photo's own head pose (pitch, yaw, roll), its points' depths along the camera's axis
    (head widths behind the nose tip) and the pixels per head width at the nose, from solvePnP of
    the placed points against the person's 3-D face (the mean face's x, y with the person's
    depths). An estimate: the annotation does not know the true pose."""
    from device.core.face3d import HEAD_POSE_POINTS, MEAN_FACE, PoseEstimator

    model = np.column_stack([MEAN_FACE[:, :2], depths])
    pose = PoseEstimator(model, HEAD_POSE_POINTS).estimate(lm, SIZE)
    cam = model @ pose.rotation.T + pose.translation
    return pose.angles, cam[:, 2] - cam[30, 2], pose.focal / float(pose.translation[2])


@cache
def _load_person(name: str, folder: Path) -> BaseFace:
    table = _annotations(folder)
    if name not in table:
        raise KeyError(
            f"{folder}/landmarks.json has no person {name!r} (names are the photos' "
            f"file stems, e.g. {next(iter(sorted(table)))})"
        )
    file, raw = table[name]
    photo = cv2.imread(str(folder / file), cv2.IMREAD_COLOR)
    if photo is None:
        raise OSError(f"{folder / file}: cannot read the photo")
    m = _placement(raw, name)
    image = _place(photo, m)
    lm = raw @ m[:, :2].T + m[:, 2]
    angles, depths, scale = _photo_pose(lm, region_depths(_person_seed(name)))
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    pitch, yaw, roll = (round(float(a), 3) for a in angles)
    pose = (pitch, yaw, roll)
    return BaseFace(image, lm, name, depths, scale, pose, iris_centres(gray, lm))


def load_person(name: str, folder: str | Path | None = None) -> BaseFace:
    """A synthetic person: the astronaut (ASTRONAUT), or a photo of the faces folder (its file
    stem). The photo is turned in-plane to level the eyes, scaled to a jaw width of 150-200 px
    and centred in a 640x480 frame; each point's depth comes from the person's own perturbed
    mean face (region_depths, seeded by the name) as seen at the photo's own pose, so turning
    the head moves the points as a head at that pose would. Its expression and pose are the
    zero point. Photos turned far (|yaw| > 25 degrees) fold under the +/-20 degree sweeps
    where the nose would hide the far eye: a warp cannot hide anything."""
    if name == ASTRONAUT:
        return base_face()
    return _load_person(name, faces_dir(folder).resolve())


# --- eyes: interior points between the lids --------------------------------------------------
def eye_points(lm: np.ndarray, eye: tuple, uv: np.ndarray) -> np.ndarray:
    """Points of the eye at (u, v): u from the first corner (0) to the other (1), v from the
    lower lid (0) to the upper (1) at that u. So they stay between the lids as these move."""
    a_i, b_i, upper, lower = eye
    a, b = lm[a_i], lm[b_i]
    axis = b - a
    length = float(np.linalg.norm(axis))
    ex = axis / length
    ey = np.array([-ex[1], ex[0]])  # toward the lower lid
    u, v = uv[:, 0], uv[:, 1]

    def lid(idx: tuple[int, int]) -> np.ndarray:
        p = lm[list(idx)] - a
        s = np.concatenate([[0.0], p @ ex / length, [1.0]])
        t = np.concatenate([[0.0], p @ ey, [0.0]])
        order = np.argsort(s, kind="stable")
        return np.interp(u, s[order], t[order])

    low = lid(lower)
    t = low + v * (lid(upper) - low)
    return a + u[:, None] * axis + t[:, None] * ey


def iris_uv(centre: tuple[float, float], du: float = 0.0, dv: float = 0.0) -> np.ndarray:
    """The iris's centre and ring in (u, v), moved by (du, dv), kept inside the eye."""
    ang = 2 * np.pi * np.arange(IRIS_RING) / IRIS_RING
    ring = np.column_stack([centre[0] + IRIS_RU * np.cos(ang), centre[1] + IRIS_RV * np.sin(ang)])
    uv = np.vstack([centre, ring]) + (du, dv)
    return np.column_stack([np.clip(uv[:, 0], 0.05, 0.95), np.clip(uv[:, 1], 0.06, 0.94)])


def iris_centres(gray: np.ndarray, lm: np.ndarray) -> tuple[tuple[float, float], ...]:
    """Per eye, where the iris is in (u, v): the mean of the darkest third of a grid over the
    eye (iris and pupil are its darkest part), held near the middle (0.4-0.6) as a guess of a
    few pixels is all it is."""
    u, v = np.meshgrid(np.linspace(0.15, 0.85, 29), np.linspace(0.2, 0.8, 7))
    uv = np.column_stack([u.ravel(), v.ravel()])
    out = []
    for eye in EYES:
        p = eye_points(lm, eye, uv).astype(np.float32)
        vals = cv2.remap(gray, p[None, :, 0], p[None, :, 1], cv2.INTER_LINEAR).ravel()
        dark = vals <= np.percentile(vals, 33)
        c = np.clip(uv[dark].mean(axis=0), 0.4, 0.6)
        out.append((round(float(c[0]), 4), round(float(c[1]), 4)))
    return tuple(out)


def _ring(lm: np.ndarray, n: int = 20) -> np.ndarray:
    """Points on an ellipse around the head (hair, ears, neck) that move with it rigidly."""
    c = lm.mean(axis=0)
    rx = 1.25 * (lm[:, 0].max() - lm[:, 0].min()) / 2 + 25
    ry = 1.35 * (lm[:, 1].max() - lm[:, 1].min()) / 2 + 40
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([c[0] + rx * np.cos(a), c[1] - 15 + ry * np.sin(a)], axis=1)


def _border(w: int, h: int, n: int = 5) -> np.ndarray:
    xs = np.linspace(0, w - 1, n)
    ys = np.linspace(0, h - 1, n)
    pts = [(x, 0) for x in xs] + [(x, h - 1) for x in xs]
    pts += [(0, y) for y in ys[1:-1]] + [(w - 1, y) for y in ys[1:-1]]
    return np.array(pts, dtype=np.float64)


_MOVES: dict[str, Move] = {**EXPRESSIONS, **MORE_EXPRESSIONS}


def expression_landmarks(base: np.ndarray, amounts: dict[str, float]) -> np.ndarray:
    """The 68 points with `amounts` applied (upright, before the head pose). The gazes move
    no landmark (see Warper.irises)."""
    hw = float(base[16, 0] - base[0, 0])
    lm = base.copy()
    for name, a in amounts.items():
        if a and name not in GAZE:
            lm += _MOVES[name](base, float(a), hw)
    return lm


def person_depths(seed: int = PERSON_SEED) -> np.ndarray:
    """Per-point depth (head widths behind the nose tip) of the synthetic person: the
    tracker's mean-face depths perturbed point by point, so the tracker's 3-D model is close
    to, not the same as, the truth."""
    from device.core.face3d import MEAN_FACE

    rng = np.random.default_rng(seed)
    z = MEAN_FACE[:, 2]
    return z * (1 + 0.15 * rng.standard_normal(len(z))) + 0.02 * rng.standard_normal(len(z))


# Regions of the face that keep their own shape (one depth offset each, both sides alike).
DEPTH_REGIONS = (range(0, 17), range(17, 27), range(27, 36), range(36, 48), range(48, 68))


def region_depths(seed: int) -> np.ndarray:
    """Per-point depth of a person from the photos: the mean face's depths with a depth scale
    of the person's own (1 +/- 0.1) and one offset per DEPTH_REGIONS region (+/- 0.02 head
    widths). Unlike person_depths' point-by-point noise, the lids of an eye stay at one depth,
    so turning the head does not open or close an eye a few pixels high."""
    from device.core.face3d import MEAN_FACE

    rng = np.random.default_rng(seed)
    z = MEAN_FACE[:, 2] * (1 + 0.1 * rng.standard_normal())
    for region in DEPTH_REGIONS:
        z[list(region)] += 0.02 * rng.standard_normal()
    return z - z[30]


def head_angles(pose: Pose, base: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple:
    """The head's (pitch, yaw, roll): the photo's own angles plus the scripted ones (posed turns
    the head so that each of the tracker's angles changes by exactly the scripted amount)."""
    return (base[0] + pose.pitch, base[1] + pose.yaw, base[2] + pose.roll)


def posed(
    points: np.ndarray,
    depths: np.ndarray,
    centre: np.ndarray,
    pose: Pose,
    hw: float,
    base: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """Turn the head in 3-D (depths in head widths behind the nose tip) about an axis through
    `centre` half a head width behind the nose tip, seen by a pinhole camera with a focal
    length of one image width (the photo is taken to be that camera's view of the head at its
    own pose `base`, pitch/yaw/roll, so the zero pose leaves it as it is), then scale and
    translate. The turn takes the head from `base` to base + the pose's angles (face3d's
    convention), so a pure pitch of a turned head stays a pure pitch in the tracker's angles."""
    from device.core.face3d import rotation_matrix

    focal = float(SIZE[0])
    z = depths[:, None] * hw
    xyz = np.hstack([(points - centre) * (focal + z) / focal, z])  # back-projected photo
    pivot = np.array([0.0, 0.0, 0.5 * hw])
    turn = rotation_matrix(*head_angles(pose, base)) @ rotation_matrix(*base).T
    turned = (xyz - pivot) @ turn.T + pivot
    moved = focal * turned[:, :2] / (focal + turned[:, 2:3])
    return centre + pose.scale * moved + (pose.tx, pose.ty)


def _eye_outline(eye: tuple) -> list[int]:
    a, b, upper, lower = eye
    return [a, *upper, b, *lower[::-1]]


def _mesh_triangles(src: np.ndarray) -> np.ndarray:
    """Delaunay triangles of the points without the irises, with each eye's outline re-filled
    by a triangulation of its outline and iris points alone: so the iris points connect only to
    the lids, and sliding them moves nothing outside the eye. (Where an outline edge is not a
    Delaunay edge, which none of the photos has, all the points are triangulated together.)"""
    from scipy.spatial import Delaunay

    n_iris = len(EYES) * (1 + IRIS_RING)
    outer = np.r_[0:68, 68 + n_iris : len(src)]
    tri = outer[Delaunay(src[outer]).simplices]
    edges = {frozenset(e) for t in tri for e in ((t[0], t[1]), (t[1], t[2]), (t[0], t[2]))}
    keep = np.ones(len(tri), dtype=bool)
    inner = []
    for k, eye in enumerate(EYES):
        outline = _eye_outline(eye)
        if any(frozenset((outline[i - 1], outline[i])) not in edges for i in range(6)):
            return Delaunay(src).simplices
        keep &= ~np.all(np.isin(tri, outline), axis=1)
        local = np.array(
            outline + list(range(68 + k * (1 + IRIS_RING), 68 + (k + 1) * (1 + IRIS_RING)))
        )
        poly = src[outline].astype(np.float32)
        for t in local[Delaunay(src[local]).simplices]:
            c = src[t].mean(axis=0)
            if cv2.pointPolygonTest(poly, (float(c[0]), float(c[1])), False) > 0:
                inner.append(t)
    return np.vstack([tri[keep], np.array(inner)])


class Warper:
    """Piecewise-affine warp of the base image along a fixed triangle mesh: the 68 points,
    each eye's iris points (centre and ring), the ring around the head, the image border."""

    def __init__(self, face: BaseFace) -> None:
        self.face = face
        h, w = face.image.shape[:2]
        self.centre = face.landmarks.mean(axis=0)
        self.ring = _ring(face.landmarks)
        self.border = _border(w, h)
        self.src = np.vstack(
            [face.landmarks, self.irises(face.landmarks, {}), self.ring, self.border]
        )
        depths = person_depths() if face.depths is None else face.depths
        # the ring lies around the head at about the depth of the ears
        self.depths = np.concatenate([depths, np.full(len(self.ring), 0.5)])
        self.depth_scale = face.head_width if face.depth_scale is None else face.depth_scale
        self.triangles = _mesh_triangles(self.src)
        yy, xx = np.mgrid[0:h, 0:w]
        self._xx = xx.astype(np.float32)
        self._yy = yy.astype(np.float32)

    def irises(self, landmarks: np.ndarray, amounts: dict[str, float]) -> np.ndarray:
        """Both eyes' iris points (EYES' order, centre first), placed between the lids of
        `landmarks` and moved by the gaze shapes of `amounts`."""
        out = []
        for k, eye in enumerate(EYES):
            du = sum(a * GAZE[n][1] for n, a in amounts.items() if n in GAZE and GAZE[n][0] == k)
            dv = sum(a * GAZE[n][2] for n, a in amounts.items() if n in GAZE and GAZE[n][0] == k)
            out.append(eye_points(landmarks, eye, iris_uv(self.face.iris[k], du, dv)))
        return np.vstack(out)

    def mesh(
        self, landmarks: np.ndarray, pose: Pose, amounts: dict[str, float] | None = None
    ) -> np.ndarray:
        # the iris points are placed between the lids after the turn: posed on their own, at
        # a depth of their own, they would cross the lids of an eye a few pixels high
        moving = posed(
            np.vstack([landmarks, self.ring]),
            self.depths,
            self.centre,
            pose,
            self.depth_scale,
            self.face.photo_pose,
        )
        irises = self.irises(moving[:68], amounts or {})
        return np.vstack([moving[:68], irises, moving[68:], self.border])

    def warp(self, dst: np.ndarray) -> np.ndarray:
        h, w = self.face.image.shape[:2]
        index = np.full((h, w), -1, dtype=np.int32)
        mats = np.zeros((len(self.triangles), 2, 3), dtype=np.float32)
        for k, tri in enumerate(self.triangles):
            d = dst[tri].astype(np.float32)
            mats[k] = cv2.getAffineTransform(d, self.src[tri].astype(np.float32))
            cv2.fillConvexPoly(index, np.round(d).astype(np.int32), k)
        index[index < 0] = 0
        m = mats[index]
        map_x = m[..., 0, 0] * self._xx + m[..., 0, 1] * self._yy + m[..., 0, 2]
        map_y = m[..., 1, 0] * self._xx + m[..., 1, 1] * self._yy + m[..., 1, 2]
        return cv2.remap(
            self.face.image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
        )


IRIS_INDEX = (68, 68 + 1 + IRIS_RING)  # mesh rows of the image-left and image-right iris centres


def render_frames(
    script: Script, noise: float = 0.0, seed: int = 0, face: BaseFace | None = None
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(BGR image, true landmarks) per scripted frame; `noise` is the std of Gaussian camera
    noise in grey levels; `face` the person (default: the astronaut)."""
    for image, dst in _render(script, noise, seed, face):
        yield image, dst[:68]


def _render(
    script: Script, noise: float, seed: int, face: BaseFace | None
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(BGR image, the whole moved mesh) per scripted frame."""
    face = face or base_face()
    warper = Warper(face)
    rng = np.random.default_rng(seed + 1)
    for amounts, pose in zip(script.amounts, script.poses, strict=True):
        lm = expression_landmarks(face.landmarks, amounts)
        dst = warper.mesh(lm, pose, amounts)
        image = warper.warp(dst)
        if noise > 0:
            image = np.clip(image + rng.normal(0, noise, image.shape), 0, 255).astype(np.uint8)
        yield image, dst


def driven_runs(script: Script) -> dict[str, list[list[int]]]:
    """Per shape, the frame ranges [start, end) where its amount is above zero."""
    runs: dict[str, list[list[int]]] = {}
    for i, amounts in enumerate(script.amounts):
        for k, a in amounts.items():
            if a > 0:
                r = runs.setdefault(k, [])
                if r and r[-1][1] == i:
                    r[-1][1] = i + 1
                else:
                    r.append([i, i + 1])
    return {k: runs[k] for k in ALL_SHAPES if k in runs}


# The codecs by their FourCC: VP8 by default (small; coding error ~2.5 grey levels on
# average), FFV1 where exact pixels matter (`lossless`), and MJPG for a name ending in .avi, by
# OpenCV's own encoder at quality MJPG_QUALITY (each frame coded alike, so a still region stays
# bit-identical from frame to frame, which FFmpeg's MJPG, whose quantiser varies, does not do).
LOSSY_CODEC, LOSSLESS_CODEC = "VP80", "FFV1"
CODECS = {".avi": "MJPG"}
MJPG_QUALITY = 90


def _writer(path: Path, lossless: bool) -> tuple[cv2.VideoWriter, str]:
    codec = LOSSLESS_CODEC if lossless else CODECS.get(path.suffix.lower(), LOSSY_CODEC)
    if codec == "MJPG":
        fourcc = cv2.VideoWriter.fourcc(*codec)
        writer = cv2.VideoWriter(str(path), cv2.CAP_OPENCV_MJPEG, fourcc, FPS, SIZE)
        writer.set(cv2.VIDEOWRITER_PROP_QUALITY, MJPG_QUALITY)
    else:
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*codec), FPS, SIZE)
    if not writer.isOpened():
        raise OSError(f"{path}: OpenCV cannot write a {codec} video here")
    return writer, codec


def write_video(
    path: str | Path,
    scenario: str = "calib-test",
    seed: int = 0,
    noise: float = 0.0,
    person: str = ASTRONAUT,
    faces: str | Path | None = None,
    lossless: bool = False,
    label: str | None = None,
) -> dict[str, Any]:
    """Write the scenario's video of `person` to `path` (VP8 in Matroska; FFV1 with
    `lossless`; MJPG for .avi) and its ground truth beside it as <path without
    suffix>.truth.json, with progress on stderr (as `label`). Returns the ground truth."""
    from device.core.progress import Progress

    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; expected one of {', '.join(SCENARIOS)}")
    path = Path(path)
    face = load_person(person, faces)
    script = SCENARIOS[scenario](seed)
    writer, codec = _writer(path, lossless)
    frames = []
    progress = Progress(label or f"synth {scenario}", len(script.amounts))
    try:
        for i, (image, dst) in enumerate(_render(script, noise, seed, face)):
            progress.update(i + 1)
            writer.write(image)
            pitch, yaw, roll = head_angles(script.poses[i], face.photo_pose)
            frames.append(
                {
                    "frame": i,
                    "t": round(i / FPS, 6),
                    "amounts": {k: round(v, 6) for k, v in script.amounts[i].items()},
                    "pose": script.poses[i].to_json(),
                    "head": {
                        "pitch": round(pitch, 6),
                        "yaw": round(yaw, 6),
                        "roll": round(roll, 6),
                    },
                    "landmarks": np.round(dst[:68], 3).tolist(),
                    # the subject's left eye is the image's right one
                    "iris": {
                        "left": np.round(dst[IRIS_INDEX[1]], 3).tolist(),
                        "right": np.round(dst[IRIS_INDEX[0]], 3).tolist(),
                    },
                }
            )
    finally:
        writer.release()
        progress.done()
    pitch, yaw, roll = face.photo_pose
    truth = {
        "kind": "facear-synth-truth",
        "schema": 2,
        "scenario": scenario,
        "seed": seed,
        "noise": noise,
        "codec": codec,
        "fps": FPS,
        "size": list(SIZE),
        "video": path.name,
        "person": face.name,
        "split": None if face.name == ASTRONAUT else split(person_names(faces))[face.name],
        "photo_pose": {"pitch": pitch, "yaw": yaw, "roll": roll},
        "shapes": [k for k in ALL_SHAPES if any(a.get(k) for a in script.amounts)],
        "driven": driven_runs(script),
        "takes": {k: list(v) for k, v in script.takes.items()},
        "frames": frames,
    }
    from device.core.atomicio import write_atomic

    write_atomic(truth_path(path), json.dumps(truth).encode())
    return truth


def truth_path(video: str | Path) -> Path:
    video = Path(video)
    return video.with_name(video.stem + ".truth.json")


def load_truth(path: str | Path) -> dict[str, Any]:
    doc = json.loads(Path(path).read_text())
    if doc.get("kind") != "facear-synth-truth":
        raise ValueError(f"{path}: not a FaceAR synthetic ground-truth file")
    return doc


GENERATOR_VERSION = 6  # bump when the generator's output changes, to refresh caches
# 6: iris points in the mesh (the astronaut's eyes warp a little differently), truth schema 2


CACHE_LIMIT_BYTES = 200_000_000  # the astronaut's videos: the most recently used under this


def cache_dir() -> Path:
    """$XDG_CACHE_HOME/facear (default ~/.cache/facear); `facear cache --clean` empties it.
    The people's videos live in its people/ folder, which the size limit leaves alone (`make
    synth-people` fills it with a few GB on purpose); stale versions go from both."""
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "facear"


def cached_video(
    scenario: str = "calib-test",
    seed: int = 0,
    noise: float = 0.0,
    folder: Path | None = None,
    person: str = ASTRONAUT,
    faces: str | Path | None = None,
    lossless: bool = False,
    label: str | None = None,
) -> Path:
    """The scenario's video of `person`, generated once into `folder` (default: cache_dir(),
    the people's in its people/ folder). Videos of older generator versions are removed, and
    in the shared cache the astronaut's least recently used ones while they hold more than
    CACHE_LIMIT_BYTES."""
    # the size limit is the shared cache's: a folder of the caller's (a test session's) is
    # the caller's to keep (its fixtures hold paths into it)
    limit = CACHE_LIMIT_BYTES if folder is None and person == ASTRONAUT else None
    if folder is None:
        folder = cache_dir() if person == ASTRONAUT else cache_dir() / "people"
    folder.mkdir(parents=True, exist_ok=True)
    who = "" if person == ASTRONAUT else f"{person}-"
    codec = "ffv1" if lossless else "vp8"
    path = folder / f"synth-v{GENERATOR_VERSION}-{who}{scenario}-s{seed}-n{noise:g}-{codec}.mkv"
    if truth_path(path).is_file():  # the truth is written last: its presence means done
        path.touch()  # recently used
        return path
    write_video(path, scenario, seed, noise, person, faces, lossless, label)
    prune_cache(folder, keep=path, limit=limit)
    return path


def prune_cache(folder: Path, keep: Path, limit: int | None = CACHE_LIMIT_BYTES) -> list[Path]:
    """Remove stale videos (another generator version or naming) and then, with a `limit`, the
    least recently used ones until the folder's videos fit it; never `keep`. Returns what was
    removed."""
    current = f"synth-v{GENERATOR_VERSION}-"
    videos = sorted(folder.glob("synth-*.*"), key=lambda p: p.stat().st_mtime)
    videos = [v for v in videos if not v.name.endswith(".truth.json")]
    removed = []

    def remove(video: Path) -> None:
        for p in (video, truth_path(video)):
            p.unlink(missing_ok=True)
        removed.append(video)

    for video in videos:
        named = video.name.startswith(current) and video.stem.endswith(("-vp8", "-ffv1"))
        if video != keep and not named:
            remove(video)
    videos = [v for v in videos if v not in removed]
    total = sum(v.stat().st_size for v in videos)
    for video in videos:
        if limit is None or total <= limit:
            break
        if video != keep:
            total -= video.stat().st_size
            remove(video)
    return removed


PEOPLE_SCENARIOS = ("calib-test", "more-shapes", "head")  # what `facear accuracy --people` reads


def cache_people(
    which: str = "all",
    scenarios: tuple[str, ...] = PEOPLE_SCENARIOS,
    folder: Path | None = None,
    faces: str | Path | None = None,
) -> list[Path]:
    """Generate (once) every video of `which` people in `scenarios` into the cache that
    cached_video reads (what `make synth-people` runs), with progress on stderr."""
    names = people(which, faces)
    out = []
    for i, name in enumerate(names, 1):
        for scenario in scenarios:
            label = f"synth: person {i} of {len(names)} ({name}, {scenario})"
            out.append(cached_video(scenario, folder=folder, person=name, faces=faces, label=label))
    return out
