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
# in eye widths (corner to corner); a margin of skin around the eye makes the contrast depend
# less on where the corners land and on the image's sharpness (a turned head is softer)
PATCH_WIDTH = 1.4
PATCH_HEIGHT = 0.6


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


# dlib's shape prior holds the brows near the eyes (on the synthetic video the fitted brows
# follow a raise by 25-50 % and saturate half-way), so the default profile moves each group
# of brow points onto the brow's dark line, found in a strip of the image across the group.
BROW_GROUPS = ((17, 18, 19), (20, 21), (22, 23), (24, 25, 26))
BROW_UP, BROW_DOWN = 0.07, 0.04  # search range from the fitted points, jaw widths
BROW_ROWS, BROW_COLS = 33, 8  # samples across and along the strip


def brow_offset(gray: np.ndarray, landmarks: np.ndarray, group: tuple[int, ...]) -> float:
    """How far (jaw widths, > 0 upwards in the face's frame) the brow's darkest line lies
    from the mean of the fitted points `group`: the nearest local minimum of the strip's
    row means to the fitted points, to a fraction of a sample (parabola through it)."""
    jaw = landmarks[16].astype(np.float64) - landmarks[0]
    width = float(np.hypot(*jaw))
    if width < 8:
        return 0.0
    along = jaw / width
    down = np.array([-along[1], along[0]])
    pts = landmarks[list(group)].astype(np.float64)
    mid = pts.mean(axis=0)
    half = max(0.03 * width, float(np.ptp(pts @ along)) / 2)
    top, bottom = mid - down * BROW_UP * width, mid + down * BROW_DOWN * width
    src = np.array([top - along * half, top + along * half, bottom - along * half], np.float32)
    dst = np.array([[0, 0], [BROW_COLS, 0], [0, BROW_ROWS - 1]], dtype=np.float32)
    strip = cv2.warpAffine(gray, cv2.getAffineTransform(src, dst), (BROW_COLS, BROW_ROWS),
                           flags=cv2.INTER_LINEAR)  # fmt: skip
    rows = np.convolve(strip.mean(axis=1), (0.25, 0.5, 0.25), mode="same")[1:-1]
    dips = np.nonzero((rows[1:-1] < rows[:-2]) & (rows[1:-1] <= rows[2:]))[0] + 1
    if not len(dips):
        return 0.0
    step = (BROW_UP + BROW_DOWN) / (BROW_ROWS - 1)
    centre = BROW_UP / step - 1  # the fitted points' row in `rows`
    i = int(dips[np.argmin(np.abs(dips - centre))])
    a, b, c = rows[i - 1], rows[i], rows[i + 1]
    curve = a - 2 * b + c
    sub = 0.5 * (a - c) / curve if curve > 0 else 0.0
    return float((centre - (i + sub)) * step)


def refine_brows(gray: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """`landmarks` with each brow group moved (along the face's vertical) onto the brow."""
    out = landmarks.astype(np.float64).copy()
    jaw = out[16] - out[0]
    up = np.array([jaw[1], -jaw[0]])  # jaw widths -> pixels, pointing up in the face's frame
    for group in BROW_GROUPS:
        out[list(group)] += brow_offset(gray, landmarks, group) * up
    return out
