"""A synthetic expressive-face video with known ground truth, built on a real photograph.

The photo is scikit-image's astronaut (public domain). Its 68 landmarks are found once with
dlib; then each frame moves them to script expressions and a head pose, and the photo is warped
piecewise-affinely (a triangle mesh over the landmarks, a ring around the head that moves with
it, and the fixed image border) so the face follows. Expressions move whole anatomical regions
(opening the jaw drops the chin, the jaw line and both lower lips; a smile lifts the corner and
its neighbours), not only the points the seed's pairs read, so the accuracy checks are not
circular. The photo's own expression is the zero point.

Output: a VP8 video in Matroska (lossy, ~12 MB a minute at 640x480; `lossless=True`: FFV1,
which OpenCV reads back exactly, ~600 MB a minute) and a JSON ground truth with, per frame,
the true landmark positions, the true amount of each expression and the pose. Everything is
deterministic from `seed`.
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
PERSON_SEED = 7  # the synthetic person's face depths
FPS = 30.0
CROP = (7, 0, 427, 320)  # x, y, w, h of the astronaut photo: 4:3 around the face

# Point weights of each expression's displacement, as index -> share of the full movement.
# Whatever moves the lower lip's centre vertically moves the mouth corners by half as much,
# as a real lower lip drags the corners.
JAW_LINE = {2: 0.05, 3: 0.2, 4: 0.4, 5: 0.65, 6: 0.85, 7: 0.95, 8: 1.0, 9: 0.95, 10: 0.85,
            11: 0.65, 12: 0.4, 13: 0.2, 14: 0.05}  # fmt: skip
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
SEED_EXPRESSIONS = (
    "jawOpen", "mouthSmileLeft", "mouthSmileRight", "browOuterUpLeft", "browOuterUpRight",
    "eyeBlinkLeft", "eyeBlinkRight",
)  # fmt: skip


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

    def turn(self, frames: int, **peaks: float) -> None:
        """One full sine period of head motion with a neutral face: each keyword (a Pose
        field) swings to +peak and -peak; scale swings around 1."""
        for i in range(frames):
            ph = math.sin(2 * math.pi * i / frames)
            fields = {k: (1.0 + v * ph if k == "scale" else v * ph) for k, v in peaks.items()}
            self.amounts.append({})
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


def script_motion(seed: int = 0) -> Script:
    """A neutral face under pure head motion: roll, yaw and pitch to +/-20 degrees, then
    translation and scale; each its own take."""
    s = Script()
    s.hold(15)
    s.take("neutral", 0)
    for name, peaks in (("roll", {"roll": 20.0}), ("yaw", {"yaw": 20.0}),
                        ("pitch", {"pitch": 20.0}),
                        ("translation", {"tx": 30.0, "ty": 15.0, "scale": 0.12})):  # fmt: skip
        start = len(s.amounts)
        s.turn(90, **peaks)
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


def person_depths(seed: int = PERSON_SEED) -> np.ndarray:
    """Per-point depth (head widths behind the nose tip) of the synthetic person: the
    tracker's mean-face depths perturbed point by point, so the tracker's 3-D model is close
    to, not the same as, the truth."""
    from device.face3d import MEAN_FACE

    rng = np.random.default_rng(seed)
    z = MEAN_FACE[:, 2]
    return z * (1 + 0.15 * rng.standard_normal(len(z))) + 0.02 * rng.standard_normal(len(z))


def posed(
    points: np.ndarray, depths: np.ndarray, centre: np.ndarray, pose: Pose, hw: float
) -> np.ndarray:
    """Turn the head in 3-D (depths in head widths behind the nose tip) about an axis through
    `centre` half a head width behind the nose tip, seen by a pinhole camera with a focal
    length of one image width (the photo is taken to be that camera's view of the frontal
    head, so the frontal pose leaves it as it is), then scale and translate."""
    from device.face3d import rotation_matrix

    focal = float(SIZE[0])
    z = depths[:, None] * hw
    xyz = np.hstack([(points - centre) * (focal + z) / focal, z])  # back-projected photo
    pivot = np.array([0.0, 0.0, 0.5 * hw])
    turned = (xyz - pivot) @ rotation_matrix(pose.pitch, pose.yaw, pose.roll).T + pivot
    moved = focal * turned[:, :2] / (focal + turned[:, 2:3])
    return centre + pose.scale * moved + (pose.tx, pose.ty)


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
        # the ring lies around the head at about the depth of the ears
        self.depths = np.concatenate([person_depths(), np.full(len(self.ring), 0.5)])
        self.triangles = Delaunay(self.src).simplices
        yy, xx = np.mgrid[0:h, 0:w]
        self._xx = xx.astype(np.float32)
        self._yy = yy.astype(np.float32)

    def mesh(self, landmarks: np.ndarray, pose: Pose) -> np.ndarray:
        moving = posed(np.vstack([landmarks, self.ring]), self.depths, self.centre, pose,
                       self.face.head_width)  # fmt: skip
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


# the codecs, by their FourCC: VP8 by default (small; coding error ~2.5 grey levels on
# average), FFV1 where exact pixels matter
LOSSY_CODEC, LOSSLESS_CODEC = "VP80", "FFV1"


def write_video(
    path: str | Path,
    scenario: str = "calib-test",
    seed: int = 0,
    noise: float = 0.0,
    lossless: bool = False,
) -> dict[str, Any]:
    """Write the scenario's video to `path` (Matroska: VP8, or FFV1 with `lossless`) and its
    ground truth beside it as <path without suffix>.truth.json, with progress on stderr.
    Returns the ground truth."""
    from device.progress import Progress

    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; expected one of {', '.join(SCENARIOS)}")
    path = Path(path)
    script = SCENARIOS[scenario](seed)
    codec = LOSSLESS_CODEC if lossless else LOSSY_CODEC
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*codec), FPS, SIZE)
    if not writer.isOpened():
        raise OSError(f"{path}: OpenCV cannot write a {codec} video here")
    frames = []
    progress = Progress(f"synth {scenario}", len(script.amounts))
    try:
        for i, (image, lm) in enumerate(render_frames(script, noise, seed)):
            progress.update(i + 1)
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
        progress.done()
    truth = {
        "kind": "facear-synth-truth",
        "schema": 1,
        "scenario": scenario,
        "seed": seed,
        "noise": noise,
        "codec": codec,
        "fps": FPS,
        "size": list(SIZE),
        "video": path.name,
        "shapes": [k for k in EXPRESSIONS if any(a.get(k) for a in script.amounts)],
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


GENERATOR_VERSION = 5  # bump when the generator's output changes, to refresh caches


CACHE_LIMIT_BYTES = 200_000_000  # the cache keeps the most recently used videos under this


def cache_dir() -> Path:
    """$XDG_CACHE_HOME/facear (default ~/.cache/facear); `facear cache --clean` empties it."""
    import os

    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "facear"


def cached_video(
    scenario: str = "calib-test",
    seed: int = 0,
    noise: float = 0.0,
    folder: Path | None = None,
    lossless: bool = False,
) -> Path:
    """The scenario's video, generated once into `folder` (default: cache_dir()). Videos of
    older generator versions are removed, and the least recently used ones while the folder
    holds more than CACHE_LIMIT_BYTES."""
    folder = cache_dir() if folder is None else folder
    folder.mkdir(parents=True, exist_ok=True)
    codec = "ffv1" if lossless else "vp8"
    path = folder / f"synth-v{GENERATOR_VERSION}-{scenario}-s{seed}-n{noise:g}-{codec}.mkv"
    if truth_path(path).is_file():  # the truth is written last: its presence means done
        path.touch()  # recently used
        return path
    write_video(path, scenario, seed, noise, lossless)
    prune_cache(folder, keep=path)
    return path


def prune_cache(folder: Path, keep: Path, limit: int = CACHE_LIMIT_BYTES) -> list[Path]:
    """Remove stale videos (another generator version or naming) and then the least recently
    used ones until the folder's videos fit `limit`; never `keep`. Returns what was removed."""
    current = f"synth-v{GENERATOR_VERSION}-"
    videos = sorted(folder.glob("synth-*.mkv"), key=lambda p: p.stat().st_mtime)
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
        if total <= limit:
            break
        if video != keep:
            total -= video.stat().st_size
            remove(video)
    return removed
