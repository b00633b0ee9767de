"""A synthetic expressive-face video with known ground truth, built on a real photograph.

The photo is scikit-image's astronaut (public domain). Its 68 landmarks are found once with
dlib; then each frame moves them to script expressions and a head pose, and the photo is warped
piecewise-affinely (a triangle mesh over the landmarks, a ring around the head that moves with
it, and the fixed image border) so the face follows. Expressions move whole anatomical regions
(opening the jaw drops the chin, the jaw line and both lower lips; a smile lifts the corner and
its neighbours), not only the points the seed's pairs read, so the accuracy checks are not
circular. The photo's own expression is the zero point.

Output: a lossless FFV1 video (OpenCV reads it back exactly) and a JSON ground truth with,
per frame, the true landmark positions, the true amount of each expression and the pose.
Everything is deterministic from `seed`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import cv2
import numpy as np

SIZE = (640, 480)
FPS = 30.0
CROP = (7, 0, 427, 320)  # x, y, w, h of the astronaut photo: 4:3 around the face

# Point weights of each expression's displacement, as index -> share of the full movement.
JAW_DROP = {
    2: 0.05, 3: 0.2, 4: 0.4, 5: 0.65, 6: 0.85, 7: 0.95, 8: 1.0, 9: 0.95, 10: 0.85, 11: 0.65,
    12: 0.4, 13: 0.2, 14: 0.05,
    55: 0.75, 56: 0.9, 57: 0.9, 58: 0.9, 59: 0.75, 65: 0.9, 66: 0.9, 67: 0.9,
    48: 0.4, 54: 0.4, 60: 0.45, 64: 0.45,
}  # fmt: skip
SMILE_IMAGE_RIGHT = {54: 1.0, 53: 0.55, 55: 0.55, 64: 0.55, 52: 0.25, 56: 0.25, 63: 0.25, 65: 0.25}
SMILE_IMAGE_LEFT = {48: 1.0, 49: 0.55, 59: 0.55, 60: 0.55, 50: 0.25, 58: 0.25, 61: 0.25, 67: 0.25}
BROW_IMAGE_RIGHT = {26: 1.0, 25: 1.0, 24: 0.9, 23: 0.6, 22: 0.3}
BROW_IMAGE_LEFT = {17: 1.0, 18: 1.0, 19: 0.9, 20: 0.6, 21: 0.3}
# Eyelids: (upper point, the lower point it closes onto)
LIDS_IMAGE_RIGHT = ((43, 47), (44, 46))
LIDS_IMAGE_LEFT = ((37, 41), (38, 40))

# Movement at amount 1, in head widths (x right, y down in the upright face's frame).
JAW_OPEN_DROP = 0.22
SMILE_LIFT, SMILE_WIDEN = 0.08, 0.05
BROW_LIFT = 0.09
LID_CLOSE, LID_RISE = 0.85, 0.15  # share of the eye's opening closed by each lid


def _weighted(base: np.ndarray, weights: dict[int, float], dx: float, dy: float) -> np.ndarray:
    d = np.zeros_like(base)
    for i, w in weights.items():
        d[i] = (w * dx, w * dy)
    return d


def _jaw_open(lm: np.ndarray, a: float, hw: float) -> np.ndarray:
    d = _weighted(lm, JAW_DROP, 0.0, a * JAW_OPEN_DROP * hw)
    for corner, sign in ((48, 1), (60, 1), (54, -1), (64, -1)):  # corners draw in as it opens
        d[corner, 0] += sign * a * 0.03 * hw
    return d


def _smile(side: int) -> Callable[[np.ndarray, float, float], np.ndarray]:
    weights = SMILE_IMAGE_RIGHT if side > 0 else SMILE_IMAGE_LEFT

    def move(lm: np.ndarray, a: float, hw: float) -> np.ndarray:
        return _weighted(lm, weights, side * a * SMILE_WIDEN * hw, -a * SMILE_LIFT * hw)

    return move


def _brow(side: int) -> Callable[[np.ndarray, float, float], np.ndarray]:
    weights = BROW_IMAGE_RIGHT if side > 0 else BROW_IMAGE_LEFT

    def move(lm: np.ndarray, a: float, hw: float) -> np.ndarray:
        return _weighted(lm, weights, 0.0, -a * BROW_LIFT * hw)

    return move


def _blink(side: int) -> Callable[[np.ndarray, float, float], np.ndarray]:
    lids = LIDS_IMAGE_RIGHT if side > 0 else LIDS_IMAGE_LEFT

    def move(lm: np.ndarray, a: float, hw: float) -> np.ndarray:
        d = np.zeros_like(lm)
        for upper, lower in lids:
            gap = lm[lower, 1] - lm[upper, 1]
            d[upper, 1] = a * LID_CLOSE * gap
            d[lower, 1] = -a * LID_RISE * gap
        return d

    return move


# ARKit name -> displacement of the 68 points (subject's Left = image right).
EXPRESSIONS: dict[str, Callable[[np.ndarray, float, float], np.ndarray]] = {
    "jawOpen": _jaw_open,
    "mouthSmileLeft": _smile(+1),
    "mouthSmileRight": _smile(-1),
    "browOuterUpLeft": _brow(+1),
    "browOuterUpRight": _brow(-1),
    "eyeBlinkLeft": _blink(+1),
    "eyeBlinkRight": _blink(-1),
}
SEED_EXPRESSIONS = tuple(EXPRESSIONS)


@dataclass
class Pose:
    """Head pose: roll in degrees (clockwise on screen > 0), translation in pixels, scale."""

    roll: float = 0.0
    tx: float = 0.0
    ty: float = 0.0
    scale: float = 1.0

    def to_json(self) -> dict[str, float]:
        return {"roll": self.roll, "tx": self.tx, "ty": self.ty, "scale": self.scale}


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

    def bump(self, shape: str, peak: float, ramp: int, hold: int, gap: int) -> None:
        """Ease `shape` from 0 to `peak`, hold, ease back, then rest."""
        env = [peak * 0.5 * (1 - math.cos(math.pi * i / ramp)) for i in range(1, ramp + 1)]
        for a in env + [peak] * hold + env[::-1][1:] + [0.0] * (gap + 1):
            self.amounts.append({shape: a} if a > 0 else {})
            self.poses.append(Pose())

    def take(self, name: str, start: int) -> None:
        self.takes[name] = (start, len(self.amounts))


def script_calib_test(seed: int = 0) -> Script:
    """A calibration take (each seed expression to its maximum, one after another), then a
    test take exercising each at varied amounts, in a shuffled order."""
    rng = np.random.default_rng(seed)
    s = Script()
    s.hold(10)
    start = len(s.amounts)
    for shape in SEED_EXPRESSIONS:
        s.bump(shape, 1.0, ramp=8, hold=4, gap=4)
    s.hold(10)
    s.take("calibration", 0)
    start = len(s.amounts)
    order = [SEED_EXPRESSIONS[i] for i in rng.permutation(len(SEED_EXPRESSIONS))]
    for shape in order:
        for peak in rng.uniform(0.2, 1.0, size=3):
            s.bump(shape, round(float(peak), 3), ramp=6, hold=3, gap=3)
    s.hold(6)
    s.take("test", start)
    return s


def script_motion(seed: int = 0) -> Script:
    """Neutral face under pure head motion: roll to +/-20 degrees, translation, scale."""
    s = Script()
    s.hold(10)
    s.take("neutral", 0)
    start = len(s.amounts)
    n = 90
    for i in range(n):
        ph = 2 * math.pi * i / n
        s.amounts.append({})
        s.poses.append(Pose(roll=20.0 * math.sin(ph)))
    for i in range(n):
        ph = 2 * math.pi * i / n
        s.amounts.append({})
        s.poses.append(Pose(tx=30 * math.sin(ph), ty=15 * math.sin(2 * ph),
                            scale=1.0 + 0.12 * math.sin(ph)))  # fmt: skip
    s.take("motion", start)
    return s


def script_still(seed: int = 0) -> Script:
    """A still neutral face: with camera noise, for jitter."""
    s = Script()
    s.hold(150)
    s.take("still", 0)
    return s


SCENARIOS: dict[str, Callable[[int], Script]] = {
    "calib-test": script_calib_test,
    "motion": script_motion,
    "still": script_still,
}


@dataclass(frozen=True)
class BaseFace:
    image: np.ndarray  # BGR, SIZE
    landmarks: np.ndarray  # (68, 2) float64

    @property
    def head_width(self) -> float:
        return float(self.landmarks[16, 0] - self.landmarks[0, 0])


@cache
def base_face() -> BaseFace:
    """The astronaut, cropped 4:3 around the face and scaled to SIZE, with its landmarks."""
    import dlib
    import skimage.data

    from device.landmarks import find_dlib_model

    x, y, w, h = CROP
    rgb = skimage.data.astronaut()[y : y + h, x : x + w]
    image = cv2.resize(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), SIZE, interpolation=cv2.INTER_CUBIC)
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    faces = dlib.get_frontal_face_detector()(gray, 0)
    if len(faces) != 1:
        raise RuntimeError(f"expected one face in the astronaut photo, found {len(faces)}")
    shape = dlib.shape_predictor(str(find_dlib_model()))(gray, faces[0])
    lm = np.array([(p.x, p.y) for p in shape.parts()], dtype=np.float64)
    return BaseFace(image, lm)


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


def expression_landmarks(base: np.ndarray, amounts: dict[str, float]) -> np.ndarray:
    """The 68 points with `amounts` applied (upright, before the head pose)."""
    hw = float(base[16, 0] - base[0, 0])
    lm = base.copy()
    for name, a in amounts.items():
        if a:
            lm += EXPRESSIONS[name](base, float(a), hw)
    return lm


def posed(points: np.ndarray, centre: np.ndarray, pose: Pose) -> np.ndarray:
    """Apply the head pose about `centre` (roll clockwise on screen for roll > 0)."""
    r = math.radians(pose.roll)
    rot = np.array([[math.cos(r), -math.sin(r)], [math.sin(r), math.cos(r)]])
    return centre + pose.scale * (points - centre) @ rot.T + (pose.tx, pose.ty)


class Warper:
    """Piecewise-affine warp of the base image along a fixed triangle mesh."""

    def __init__(self, face: BaseFace) -> None:
        from scipy.spatial import Delaunay

        self.face = face
        h, w = face.image.shape[:2]
        self.centre = face.landmarks.mean(axis=0)
        self.ring = _ring(face.landmarks)
        self.border = _border(w, h)
        self.src = np.vstack([face.landmarks, self.ring, self.border])
        self.triangles = Delaunay(self.src).simplices
        yy, xx = np.mgrid[0:h, 0:w]
        self._xx = xx.astype(np.float32)
        self._yy = yy.astype(np.float32)

    def mesh(self, landmarks: np.ndarray, pose: Pose) -> np.ndarray:
        moving = posed(np.vstack([landmarks, self.ring]), self.centre, pose)
        return np.vstack([moving, self.border])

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
        return cv2.remap(self.face.image, map_x, map_y, cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REFLECT)  # fmt: skip


def render_frames(
    script: Script, noise: float = 0.0, seed: int = 0
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(BGR image, true landmarks) per scripted frame; `noise` is the std of Gaussian camera
    noise in grey levels."""
    face = base_face()
    warper = Warper(face)
    rng = np.random.default_rng(seed + 1)
    for amounts, pose in zip(script.amounts, script.poses, strict=True):
        lm = expression_landmarks(face.landmarks, amounts)
        dst = warper.mesh(lm, pose)
        image = warper.warp(dst)
        if noise > 0:
            image = np.clip(image + rng.normal(0, noise, image.shape), 0, 255).astype(np.uint8)
        yield image, dst[:68]


def write_video(
    path: str | Path, scenario: str = "calib-test", seed: int = 0, noise: float = 0.0
) -> dict[str, Any]:
    """Write the scenario's video to `path` (FFV1 in Matroska: lossless) and its ground truth
    beside it as <path without suffix>.truth.json. Returns the ground truth."""
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; expected one of {', '.join(SCENARIOS)}")
    path = Path(path)
    script = SCENARIOS[scenario](seed)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), FPS, SIZE)
    if not writer.isOpened():
        raise OSError(f"{path}: OpenCV cannot write an FFV1 video here")
    frames = []
    try:
        for i, (image, lm) in enumerate(render_frames(script, noise, seed)):
            writer.write(image)
            frames.append({
                "frame": i,
                "t": round(i / FPS, 6),
                "amounts": {k: round(v, 6) for k, v in script.amounts[i].items()},
                "pose": script.poses[i].to_json(),
                "landmarks": np.round(lm, 3).tolist(),
            })  # fmt: skip
    finally:
        writer.release()
    truth = {
        "kind": "facear-synth-truth",
        "schema": 1,
        "scenario": scenario,
        "seed": seed,
        "noise": noise,
        "fps": FPS,
        "size": list(SIZE),
        "video": path.name,
        "shapes": list(EXPRESSIONS),
        "takes": {k: list(v) for k, v in script.takes.items()},
        "frames": frames,
    }
    from device.atomicio import write_atomic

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


GENERATOR_VERSION = 1  # bump when the generator's output changes, to refresh caches


def cached_video(
    scenario: str = "calib-test", seed: int = 0, noise: float = 0.0, folder: Path | None = None
) -> Path:
    """The scenario's video, generated once into `folder` (default: $XDG_CACHE_HOME/facear)."""
    if folder is None:
        import os

        folder = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "facear"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"synth-v{GENERATOR_VERSION}-{scenario}-s{seed}-n{noise:g}.mkv"
    if not truth_path(path).is_file():  # the truth is written last: its presence means done
        write_video(path, scenario, seed, noise)
    return path
