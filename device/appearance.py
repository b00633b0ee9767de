"""Measurements taken from the image itself where landmarks alone are weak.

dlib's 68-point fit barely follows a closing eyelid (its shape prior keeps the eye open), so
the default profile measures how open an eye is from the eye's appearance: the grey-level
contrast (std / mean) of a small patch aligned with the eye's corners. An open eye shows
dark iris and bright sclera; a closed one shows only lid skin. The patch follows the corners,
so it is invariant to where the face is, its size and its roll.
"""

import cv2
import numpy as np

PATCH = (32, 16)  # width, height in samples
PATCH_WIDTH = 1.2  # in eye widths (corner to corner)
PATCH_HEIGHT = 0.5


def eye_contrast(gray: np.ndarray, landmarks: np.ndarray, outer: int, inner: int) -> float:
    """Contrast of the eye between corners `outer` and `inner`; falls as the eye closes."""
    p = landmarks[outer].astype(np.float64)
    q = landmarks[inner].astype(np.float64)
    v = q - p
    width = float(np.hypot(*v))
    if width < 2:
        return 0.0
    u = v / width
    n = np.array([-u[1], u[0]])
    mid = (p + q) / 2
    half_w, half_h = u * width * PATCH_WIDTH / 2, n * width * PATCH_HEIGHT / 2
    src = np.array([mid - half_w - half_h, mid + half_w - half_h, mid - half_w + half_h],
                   dtype=np.float32)  # fmt: skip
    dst = np.array([[0, 0], [PATCH[0], 0], [0, PATCH[1]]], dtype=np.float32)
    patch = cv2.warpAffine(gray, cv2.getAffineTransform(src, dst), PATCH, flags=cv2.INTER_LINEAR)
    mean = float(patch.mean())
    return float(patch.std()) / mean if mean > 0 else 0.0


def eye_contrasts(gray: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """[subject's left eye (image right, 45-42), subject's right eye (36-39)]."""
    return np.array([eye_contrast(gray, landmarks, 45, 42), eye_contrast(gray, landmarks, 36, 39)])
