"""The annotated development faces (../shared/devdata/faces: landmarks.json beside the
images, {"faces": {file name: [[x, y] x 68]}}), read by `facear bench landmarks` and the
synthetic generator's multi-person mode."""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np

from device.core.errors import InputError

NO_FACES = "no folder given (--faces DIR or $FACEAR_FACES) and ../shared/devdata/faces is absent"
SHARED_FACES = Path(__file__).resolve().parents[2] / "shared" / "devdata" / "faces"


def default_faces_dir() -> Path | None:
    """$FACEAR_FACES where set, else ../shared/devdata/faces beside the repository where
    present."""
    env = os.environ.get("FACEAR_FACES")
    if env:
        return Path(env)
    return SHARED_FACES if (SHARED_FACES / "landmarks.json").is_file() else None


def load_faces(folder: Path) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, image (BGR, or grey for a grey file), (68, 2) truth) per annotated face,
    sorted by name."""
    index = folder / "landmarks.json"
    try:
        faces = json.loads(index.read_text())["faces"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise InputError(f"{index}: not a readable landmarks.json ({e})") from None
    out = []
    for name in sorted(faces):
        image = cv2.imread(str(folder / name), cv2.IMREAD_ANYCOLOR)
        truth = np.asarray(faces[name], dtype=np.float64)
        if image is None or truth.shape != (68, 2):
            raise InputError(f"{folder / name}: unreadable image or not 68 points in {index}")
        out.append((name, image, truth))
    return out
