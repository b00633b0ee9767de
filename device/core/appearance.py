"""Measurements taken from the image itself where landmarks alone are weak.

dlib's 68-point fit barely follows a closing eyelid (its shape prior keeps the eye open), so
the default profile measures how open an eye is from the eye's appearance: the grey-level
contrast (std / mean) of a small patch over the eye: the mean face's eye region, projected
with the head pose. An open eye shows dark iris and bright sclera; a closed one shows only lid
skin. The patch follows the head, so it is invariant to where the face is, its size and its
roll, and covers the same part of the face when the head turns.
"""

import math

import cv2
import numpy as np

PATCH = (32, 16)  # width, height in samples
# in eye widths (corner to corner); a margin of skin around the eye makes the contrast depend
# less on where the corners land and on the image's sharpness (a turned head is softer)
PATCH_WIDTH = 1.4
PATCH_HEIGHT = 0.6
# The contrast is taken after a blur of about a sample: fine texture carries much of a sharp
# patch's std, and any resampling (a head turned by a fraction of a pixel) smooths it away;
# iris against sclera and lid survives the blur. On the synthetic video a half-pixel shift of
# the photo moved a blink by 0.18 of its range unblurred, 0.11 blurred.
BLUR = (5, 5)
# Before the blur, a median over 3 x 3 samples removes the catchlights: the light's reflection
# in the cornea is a speck a sample or two across, brighter than anything else in the patch,
# so it carries much of an open eye's std, and it flickers as the head turns, the gaze moves
# or the image is resampled, while a blink hardly changes it. Without it the contrast follows
# the iris, sclera and lid (on the synthetic video a full blink moves it 31 % further, and
# with face3d.EYE_LINE_POINTS 20 degrees of yaw moves the blinks 0.094, not 0.121). A 5 x 5
# median flattens the eye's own texture into patches that jump under resampling.
MEDIAN = 3


def _sample(
    gray: np.ndarray, origin: np.ndarray, col: np.ndarray, row: np.ndarray, size: tuple[int, int]
) -> np.ndarray:
    """`size` (w, h) samples of `gray`: sample (x, y) at origin + x * col + y * row (pixels).
    The matrix goes straight to warpAffine as its inverse map: building and inverting one
    from three point pairs cost more than the sampling, a dozen times a frame."""
    m = np.array([[col[0], row[0], origin[0]], [col[1], row[1], origin[1]]])
    return cv2.warpAffine(gray, m, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)


def _contrast(gray: np.ndarray, src: np.ndarray) -> float:
    """Contrast (std / mean) of the filtered PATCH whose top-left, top-right and bottom-left
    corners lie at `src` (3 x 2) in `gray`."""
    col, row = (src[1] - src[0]) / PATCH[0], (src[2] - src[0]) / PATCH[1]
    patch = cv2.medianBlur(_sample(gray, src[0], col, row, PATCH), MEDIAN)
    patch = cv2.GaussianBlur(patch.astype(np.float32), BLUR, 0)
    mean = float(patch.mean())
    return float(patch.std()) / mean if mean > 0 else 0.0


def eye_patch_model(model: np.ndarray) -> np.ndarray:
    """The eye patches as 3-D points of the face `model` (6 x 3: the corners at the patch's
    samples (0, 0), (w, 0) and (0, h) for the subject's left eye, then the right): along
    the line through the eye's corners (in depth too: the outer corner lies deeper) and
    straight down the face. Projected with the head pose they cover the same part of the
    face at any pose: a turned eye narrows but keeps its height, which a patch sized by the
    corners' projected distance would not."""
    out = []
    for outer, inner in ((45, 42), (36, 39)):
        p, q = model[outer], model[inner]
        along = (q - p) * PATCH_WIDTH / 2
        down = np.array([0.0, 1.0, 0.0]) * float(np.hypot(*(q - p)[:2])) * PATCH_HEIGHT / 2
        if along[0] < 0:  # the patch's rows then run up the face: turned half a turn
            down = -down
        mid = (p + q) / 2
        out += [mid - along - down, mid + along - down, mid - along + down]
    return np.array(out)


def eye_contrasts(gray: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """[subject's left eye, subject's right eye]: the contrast of the patches whose corners
    are `corners` (eye_patch_model's points, projected); it falls as the eye closes."""
    return np.array([_contrast(gray, corners[0:3]), _contrast(gray, corners[3:6])])


# dlib's shape prior holds the brows near the eyes (on the synthetic video the fitted brows
# follow a raise by 25-50 % and saturate half-way), so the default profile moves each group
# of brow points onto the brow's dark line, found in a strip of the image across the group.
BROW_GROUPS = ((17, 18, 19), (20, 21), (22, 23), (24, 25, 26))
BROW_UP, BROW_DOWN = 0.07, 0.055  # search range from the fitted points, jaw widths; a
# lowered brow (browDown, 0.06) lies up to 0.05 below where the fit leaves it
BROW_ROWS, BROW_COLS = 33, 8  # samples across and along the strip


FaceAxes = tuple[float, np.ndarray, np.ndarray]


def _face_axes(landmarks: np.ndarray) -> FaceAxes:
    """The jaw's width (|p16 - p0|, pixels) and the unit vectors along it and down the face."""
    x = float(landmarks[16, 0]) - float(landmarks[0, 0])
    y = float(landmarks[16, 1]) - float(landmarks[0, 1])
    width = math.hypot(x, y) or 1e-9
    return width, np.array([x / width, y / width]), np.array([-y / width, x / width])


def dark_line_offset(
    gray: np.ndarray, axes: FaceAxes, mid: np.ndarray, half: float, up: float, down: float
) -> float:
    """How far (jaw widths, > 0 upwards in the face's frame) a dark line across the face lies
    from `mid` (pixels): the nearest local minimum to `mid` of the row means of a strip
    `half` pixels either side of it, from `up` jaw widths above to `down` below, to a
    fraction of a row (a parabola through the minimum); 0 where there is none."""
    width, along, down_axis = axes
    if width < 8:
        return 0.0
    top = mid - down_axis * up * width
    row = down_axis * (up + down) * width / (BROW_ROWS - 1)
    strip = _sample(
        gray, top - along * half, along * 2 * half / BROW_COLS, row, (BROW_COLS, BROW_ROWS)
    )
    means = cv2.reduce(strip, 1, cv2.REDUCE_AVG, dtype=cv2.CV_64F).ravel()  # cheaper than numpy
    rows = np.convolve(means, (0.25, 0.5, 0.25), mode="same")[1:-1]
    dips = np.nonzero((rows[1:-1] < rows[:-2]) & (rows[1:-1] <= rows[2:]))[0] + 1
    if not len(dips):
        return 0.0
    step = (up + down) / (BROW_ROWS - 1)
    centre = up / step - 1  # `mid`'s row in `rows`
    i = int(dips[np.argmin(np.abs(dips - centre))])
    a, b, c = rows[i - 1 : i + 2].tolist()
    curve = a - 2 * b + c
    sub = 0.5 * (a - c) / curve if curve > 0 else 0.0
    return float((centre - (i + sub)) * step)


def brow_offset(gray: np.ndarray, axes: FaceAxes, pts: np.ndarray) -> float:
    """How far (jaw widths, > 0 upwards) the brow's darkest line lies from the mean of the
    fitted brow points `pts` (dark_line_offset across them)."""
    width, along, _ = axes
    half = max(0.03 * width, float(np.ptp(pts @ along)) / 2)
    return dark_line_offset(gray, axes, pts.mean(axis=0), half, BROW_UP, BROW_DOWN)


# The fit holds the cheek's contour where it was when a cheek bulges (cheekSquint), so the
# contour points the cheek features read are moved, along the jaw's line, onto the face's
# edge: the strongest step in grey level across the contour near the fitted point.
CHEEK_POINTS = ((2, 1), (14, 15))  # the point searched at, then the one moved with it
CHEEK_RANGE = 0.04  # search range either side of the fitted point, jaw widths
EDGE_SAMPLES = 33


def edge_offset(
    gray: np.ndarray,
    axes: FaceAxes,
    at: np.ndarray,
    vertical: bool = False,
    reach: float = CHEEK_RANGE,
) -> float:
    """How far (jaw widths, > 0 towards the image's right, or down the face if `vertical`)
    the strongest grey-level step across the face's axis lies from `at` (pixels), within
    `reach` jaw widths, to a fraction of a sample."""
    width, along, down = axes
    if width < 8:
        return 0.0
    if vertical:
        along, down = down, along
    p = np.asarray(at, np.float64)
    span, half = along * reach * width, down * 0.02 * width
    strip = _sample(
        gray,
        p - span - half,
        2 * span / (EDGE_SAMPLES - 1),
        2 * half / BROW_COLS,
        (EDGE_SAMPLES, BROW_COLS),
    )
    means = cv2.reduce(strip, 0, cv2.REDUCE_AVG, dtype=cv2.CV_64F).ravel()
    # the steps of the 3-tap smoothed profile, in one convolution
    step = np.abs(np.convolve(means, (0.25, 0.25, -0.25, -0.25), mode="valid"))
    i = int(np.argmax(step))
    sub = 0.0
    if 0 < i < len(step) - 1:
        a, b, c = step[i - 1 : i + 2].tolist()
        curve = a - 2 * b + c
        sub = 0.5 * (a - c) / curve if curve < 0 else 0.0
    # step[i] lies between samples i + 1 and i + 2 of the strip; its centre is sample 16
    return float((i + 1.5 + sub - (EDGE_SAMPLES - 1) / 2) * 2 * reach / (EDGE_SAMPLES - 1))


# The fit barely thins pressed lips; the upper lip's outer edge beside each corner is moved,
# down the face, onto the strongest step in grey level (lip against skin). The lower lip's
# edge is too faint on the synthetic face: the search there jumps to the teeth.
LIP_EDGE_POINTS = (49, 53)
LIP_RANGE = 0.02  # jaw widths


def refine_points(gray: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """A copy of `landmarks` with the points the fit holds back moved onto what the image
    shows: each brow group (up or down the face) onto the brow's dark line, the cheek
    contour points (along the jaw's line) onto the face's edge, the upper lip's outer points
    beside the corners (down the face) onto the lip's edge. None of them moves 0 or 16, so
    the face's axes are worked out once."""
    out = landmarks.astype(np.float64)
    axes = _face_axes(out)
    width, along, down = axes
    for group in BROW_GROUPS:
        idx = list(group)
        out[idx] -= brow_offset(gray, axes, out[idx]) * width * down  # > 0 is up the face
    for point, follower in CHEEK_POINTS:
        out[[point, follower]] += edge_offset(gray, axes, out[point]) * width * along
    for point in LIP_EDGE_POINTS:
        out[point] += edge_offset(gray, axes, out[point], True, LIP_RANGE) * width * down
    return out
