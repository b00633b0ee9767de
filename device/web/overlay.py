"""The camera view for the console: the camera's frame (in colour where the camera gives
colour) with the face box, the 68 landmarks and the head-pose axes drawn over it. Runs on an
HTTP client's thread, only while someone watches, never on the tracking loop."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from device.core.face3d import rotation_matrix

BOX = (80, 160, 255)  # RGB
POINTS = (0, 255, 120)
AXES = ((255, 60, 60), (60, 220, 60), (70, 140, 255))  # x right, y up, z out of the face
NOSE_TIP = 30
# the iBUG contours, drawn as lines so the fit's shape is readable at a glance
CONTOURS = (
    (range(0, 17), False), (range(17, 22), False), (range(22, 27), False),
    (range(27, 31), False), (range(31, 36), False), (range(36, 42), True),
    (range(42, 48), True), (range(48, 60), True), (range(60, 68), True),
)  # fmt: skip


@dataclass(frozen=True)
class CameraView:
    """What the tracking loop hands the console per frame: references, nothing drawn."""

    image: np.ndarray  # BGR, or grey where the frame has no colour
    box: tuple[int, int, int, int] | None  # x, y, w, h
    landmarks: np.ndarray | None  # (68, 2)
    rotation: tuple[float, float, float] | None  # pitch, yaw, roll (degrees)


def pose_axes(rotation: tuple[float, float, float], length: float) -> np.ndarray:
    """(3, 2) image offsets of the head's x (right), y (up) and z (out of the face) axes,
    orthographic: the axes turn as the head does."""
    r = rotation_matrix(*rotation)
    unit = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    return (unit @ r.T)[:, :2] * length


def draw(view: CameraView, max_width: int = 640) -> np.ndarray:
    """An RGB image of the view, scaled down to max_width."""
    code = cv2.COLOR_GRAY2RGB if view.image.ndim == 2 else cv2.COLOR_BGR2RGB
    rgb = cv2.cvtColor(view.image, code)
    scale = min(1.0, max_width / rgb.shape[1])
    if scale < 1.0:
        rgb = cv2.resize(rgb, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    thick = max(1, round(rgb.shape[1] / 320))
    if view.box is not None:
        x, y, w, h = (round(v * scale) for v in view.box)
        cv2.rectangle(rgb, (x, y), (x + w, y + h), BOX, thick)
    if view.landmarks is not None:
        pts = np.asarray(view.landmarks, np.float64) * scale
        for idx, closed in CONTOURS:
            line = np.round(pts[list(idx)]).astype(np.int32)
            cv2.polylines(rgb, [line], closed, POINTS, 1, cv2.LINE_AA)
        for x, y in np.round(pts).astype(int):
            cv2.circle(rgb, (int(x), int(y)), thick, POINTS, -1, cv2.LINE_AA)
        if view.rotation is not None:
            origin = pts[NOSE_TIP]
            length = 0.5 * float(np.ptp(pts[:, 0]))
            for offset, colour in zip(pose_axes(view.rotation, length), AXES, strict=True):
                tip = origin + offset
                cv2.arrowedLine(
                    rgb, _pt(origin), _pt(tip), colour, thick + 1, cv2.LINE_AA, tipLength=0.15
                )
    return rgb


def _pt(p: np.ndarray) -> tuple[int, int]:
    return int(round(p[0])), int(round(p[1]))
