"""Per-person calibration: collecting a take, the result, and its one JSON file format.

The same file serves `facear track`, `facear run` and the service. Shapes are keyed by the
profile's own shape names; `neutral` is optional (the seed profile has none). A file is
checked at load time against the profile that will use it (`Requirements`): one that parses
but does not fit is a CalibrationFileError, never a KeyError on the first frame.
"""

import json
import logging
import math
import os
import re
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from device.core.atomicio import write_atomic
from device.core.errors import CalibrationFileError

SCHEMA = 1
KIND = "facear-calibration"
ROTATION_KEYS = ("pitch", "yaw", "roll")
# A real file is a few kB and 3 levels deep; the limits stop a hostile one before json
# allocates it or recurses into it (RecursionError).
MAX_BYTES = 1 << 20
MAX_DEPTH = 32
# Landmark backends whose points a profile measures alike (the same 68 iBUG points): a
# calibration made with one fits the other with a warning. Any other backend (the mesh one
# measures the eyes on its own contours and irises) is its own family: its feature scales
# differ, so a calibration made with it fits only it.
LANDMARK_FAMILIES = {"dlib": "ibug68", "lbf": "ibug68"}
log = logging.getLogger("facear.calibration")


@dataclass(frozen=True)
class Requirements:
    """What the profile that will use a calibration needs of it (profiles.requirements)."""

    profile: str
    shapes: tuple[str, ...]
    neutral: bool  # every shape needs a "neutral" (the default profile's solver reads it)
    landmarks: str  # the landmark backend tracking runs with


@dataclass
class Calibration:
    profile: str
    landmarks: str
    lo: dict[str, float]
    hi: dict[str, float]
    rotation_reference: dict[str, float]
    samples: int
    neutral: dict[str, float] = field(default_factory=dict)
    mirror: bool = False
    created: str = field(default_factory=lambda: datetime.now(UTC).isoformat(timespec="seconds"))

    def arrays(self, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        return np.array([self.lo[n] for n in names]), np.array([self.hi[n] for n in names])

    def check(self, req: Requirements, where: str = "calibration") -> list[str]:
        """CalibrationFileError naming `where` unless this calibration fits the profile `req`
        describes; returns the warnings (another backend of the same landmark family)."""
        problem = self._misfit(req)
        if problem:
            raise CalibrationFileError(f"{where}: {problem}")
        if self.landmarks and self.landmarks != req.landmarks:
            return [
                f"{where}: made with the {self.landmarks} landmarks, tracking with "
                f"{req.landmarks}: the ranges may be a little off"
            ]
        return []

    def _misfit(self, req: Requirements) -> str | None:
        redo = "make a new take (facear calibrate, or track --calibrate-frames N)"
        if self.profile != req.profile:
            return (
                f'made with profile "{self.profile}", tracking uses profile '
                f'"{req.profile}" (other shapes and scales); {redo}'
            )
        missing = [n for n in req.shapes if n not in self.lo]
        if missing:
            return f"shapes missing for profile {req.profile}: {_names(missing)}; {redo}"
        if req.neutral:
            missing = [n for n in req.shapes if n not in self.neutral]
            if missing:
                return f'no "neutral" for shapes {_names(missing)} (profile {req.profile} needs it)'
        missing = [k for k in ROTATION_KEYS if k not in self.rotation_reference]
        if missing:
            return (
                f'"rotation_reference" needs {", ".join(ROTATION_KEYS)}; missing {_names(missing)}'
            )
        for n in req.shapes:
            lo, hi = self.lo[n], self.hi[n]
            if lo > hi or (n in self.neutral and not lo <= self.neutral[n] <= hi):
                return f'shape "{n}": needs min <= neutral <= max'
        if self.landmarks and _family(self.landmarks) != _family(req.landmarks):
            return (
                f"made with the {self.landmarks} landmark backend, tracking uses "
                f"{req.landmarks} (its features have other scales); {redo}"
            )
        return None

    def to_json(self) -> dict[str, Any]:
        shapes: dict[str, dict[str, float]] = {}
        for name in self.lo:
            entry = {"min": self.lo[name], "max": self.hi[name]}
            if name in self.neutral:
                entry["neutral"] = self.neutral[name]
            shapes[name] = entry
        return {
            "kind": KIND,
            "schema": SCHEMA,
            "profile": self.profile,
            "landmarks": self.landmarks,
            "mirror": self.mirror,
            "created": self.created,
            "samples": self.samples,
            "shapes": shapes,
            "rotation_reference": self.rotation_reference,
        }

    def save(self, path: str | os.PathLike[str]) -> None:
        text = json.dumps(self.to_json(), indent=2) + "\n"
        write_atomic(path, text.encode())

    @classmethod
    def from_json(cls, doc: Any, where: str = "calibration") -> "Calibration":
        def bad(what: str) -> CalibrationFileError:
            return CalibrationFileError(f"{where}: {what}")

        if not isinstance(doc, dict) or doc.get("kind") != KIND:
            raise bad(f'not a FaceAR calibration file (expected "kind": "{KIND}")')
        if doc.get("schema") != SCHEMA:
            raise bad(f"schema {doc.get('schema')!r} is not supported; expected {SCHEMA}")
        shapes = doc.get("shapes")
        if not isinstance(shapes, dict) or not shapes:
            raise bad('"shapes" must be an object of {"min": number, "max": number} entries')
        lo, hi, neutral = {}, {}, {}
        for name, entry in shapes.items():
            try:
                lo[name], hi[name] = _number(entry["min"]), _number(entry["max"])
                if "neutral" in entry:
                    neutral[name] = _number(entry["neutral"])
            except (TypeError, KeyError, ValueError):
                raise bad(f'shape "{name}" needs finite numbers "min" and "max"') from None
        try:
            rot = {k: _number(v) for k, v in doc.get("rotation_reference", {}).items()}
            return cls(
                profile=str(doc["profile"]),
                landmarks=str(doc.get("landmarks", "")),
                lo=lo,
                hi=hi,
                neutral=neutral,
                rotation_reference=rot,
                samples=int(doc.get("samples", 0)),
                mirror=bool(doc.get("mirror", False)),
                created=str(doc.get("created", "")),
            )
        except (TypeError, KeyError, ValueError, AttributeError, OverflowError) as e:
            raise bad(f"malformed field ({e})") from None

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> "Calibration":
        p = Path(path)
        try:
            with open(p, "rb") as f:
                data = f.read(MAX_BYTES + 1)
        except FileNotFoundError:
            raise CalibrationFileError(f"{p}: no such calibration file") from None
        except OSError as e:
            raise CalibrationFileError(f"{p}: cannot read calibration file ({e})") from None
        if len(data) > MAX_BYTES:
            raise CalibrationFileError(f"{p}: larger than {MAX_BYTES} bytes: not a calibration")
        if json_depth(data) > MAX_DEPTH:
            raise CalibrationFileError(f"{p}: nested deeper than {MAX_DEPTH} levels")
        try:
            doc = json.loads(data.decode())
        except UnicodeDecodeError as e:
            raise CalibrationFileError(f"{p}: cannot read calibration file ({e})") from None
        except (ValueError, RecursionError) as e:  # JSONDecodeError; an int of 5000 digits
            raise CalibrationFileError(
                f"{p}: corrupt or truncated calibration JSON ({e})"
            ) from None
        return cls.from_json(doc, where=str(p))


def json_depth(data: bytes) -> int:
    """How deep the arrays and objects of a JSON text nest (strings skipped; stops counting
    past MAX_DEPTH), without parsing it."""
    depth = deepest = 0
    for match in _JSON_TOKENS.finditer(data):
        token = match[0]
        if token in (b"[", b"{"):
            depth += 1
            deepest = max(deepest, depth)
            if deepest > MAX_DEPTH:
                break
        elif token in (b"]", b"}"):
            depth -= 1
    return deepest


_JSON_TOKENS = re.compile(rb'"(?:[^"\\]|\\.)*"|[\[\]{}]')


def load_calibration(
    path: str | os.PathLike[str], requirements: Requirements | None = None
) -> Calibration:
    """Load a calibration file: CalibrationFileError when it is corrupt, truncated, of
    another schema or (given the `requirements` of the profile that will use it) does not
    fit that profile; a warning when it fits with a caveat."""
    calibration = Calibration.load(path)
    if requirements is not None:
        for warning in calibration.check(requirements, where=str(path)):
            log.warning("%s", warning)
    return calibration


def stale_temp_files(path: str | os.PathLike[str]) -> list[Path]:
    """Temp files that write_atomic left beside `path` when it was killed mid-write."""
    p = Path(path)
    return sorted(p.parent.glob(f".{p.name}.*.tmp"))


def _family(backend: str) -> str:
    return LANDMARK_FAMILIES.get(backend, backend)


def _names(names: list[str]) -> str:
    return ", ".join(names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")


def _number(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ValueError(v)
    return float(v)


class CalibrationTake:
    """Collects smoothed feature samples until `needed` are in (or the take is ended early)."""

    def __init__(self, needed: int) -> None:
        if needed < 1:
            raise ValueError(f"a calibration take needs at least 1 sample, got {needed}")
        self.needed = needed
        self.features: list[np.ndarray] = []
        self.rotations: list[np.ndarray] = []

    def add(self, features: np.ndarray, rotation: np.ndarray) -> None:
        if not self.done:
            self.features.append(np.asarray(features, dtype=np.float64))
            self.rotations.append(np.asarray(rotation, dtype=np.float64))

    @property
    def collected(self) -> int:
        return len(self.features)

    @property
    def done(self) -> bool:
        return self.collected >= self.needed
