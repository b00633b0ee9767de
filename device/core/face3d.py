"""A generic 3-D 68-point face and head pose from 2-D landmarks (cv2.solvePnP).

The mean face is the project's own: x and y are the left-right symmetrised landmarks of a
frontal photograph (scikit-image's astronaut) with the mouth closed and the corners set
level, normalised so the jaw's width (point 0 to 16) is 1 and the nose tip (30) is the
origin; z is a hand-set anthropometric depth per point (head widths behind the nose tip).

Axes follow the camera's: x to the image's right, y down, z away from the camera. So a
frontal face has the identity rotation, and the angles we report are
- yaw > 0 when the nose turns toward the image's right,
- pitch > 0 nose up,
- roll > 0 when the head appears rotated clockwise on screen,
with R = Rz(roll) @ Ry(-yaw) @ Rx(-pitch).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

_XY = [
    (-0.5, -0.237), (-0.493, -0.109), (-0.474, 0.015), (-0.456, 0.142), (-0.412, 0.266),
    (-0.343, 0.372), (-0.241, 0.46), (-0.128, 0.536), (0.0, 0.562), (0.128, 0.536),
    (0.241, 0.46), (0.343, 0.372), (0.412, 0.266), (0.456, 0.142), (0.474, 0.015),
    (0.493, -0.109), (0.5, -0.237),
    (-0.431, -0.336), (-0.372, -0.401), (-0.285, -0.42), (-0.193, -0.412), (-0.109, -0.372),
    (0.109, -0.372), (0.193, -0.412), (0.285, -0.42), (0.372, -0.401), (0.431, -0.336),
    (0.0, -0.27), (0.0, -0.182), (0.0, -0.095), (0.0, 0.0),
    (-0.109, 0.044), (-0.058, 0.062), (0.0, 0.08), (0.058, 0.062), (0.109, 0.044),
    (-0.328, -0.266), (-0.27, -0.307), (-0.201, -0.303), (-0.139, -0.248), (-0.204, -0.241),
    (-0.274, -0.241),
    (0.139, -0.248), (0.201, -0.303), (0.27, -0.307), (0.328, -0.266), (0.274, -0.241),
    (0.204, -0.241),
    (-0.248, 0.16), (-0.157, 0.135), (-0.066, 0.135), (0.0, 0.146), (0.066, 0.135),
    (0.157, 0.135), (0.248, 0.16), (0.164, 0.19), (0.069, 0.225), (0.0, 0.235),
    (-0.069, 0.225), (-0.164, 0.19),
    (-0.215, 0.165), (-0.066, 0.175), (0.0, 0.182), (0.066, 0.175), (0.215, 0.165),
    (0.066, 0.185), (0.0, 0.188), (-0.066, 0.185),
]  # fmt: skip
_DEPTH = [
    0.60, 0.58, 0.54, 0.48, 0.40, 0.32, 0.24, 0.19, 0.17, 0.19, 0.24, 0.32, 0.40, 0.48, 0.54,
    0.58, 0.60,
    0.33, 0.25, 0.20, 0.17, 0.16, 0.16, 0.17, 0.20, 0.25, 0.33,
    0.20, 0.15, 0.08, 0.0, 0.17, 0.13, 0.11, 0.13, 0.17,
    0.30, 0.24, 0.24, 0.23, 0.25, 0.25, 0.23, 0.24, 0.24, 0.30, 0.25, 0.25,
    0.21, 0.16, 0.13, 0.12, 0.13, 0.16, 0.21, 0.17, 0.15, 0.14, 0.15, 0.17,
    0.19, 0.15, 0.14, 0.15, 0.19, 0.16, 0.15, 0.16,
]  # fmt: skip
MEAN_FACE = np.column_stack([np.array(_XY), np.array(_DEPTH)]).astype(np.float64)
assert MEAN_FACE.shape == (68, 3)

# Points that no expression moves much: the jaw at ear level and the nose. Opening the jaw
# or raising the brows does not move them, so the tracker's box is centred on them and a pose
# fitted to them is not tilted by expressions (the eye corners, below, move a little with the
# brows; the default profile adds them for what they fix on a turned head).
RIGID_POINTS = (0, 1, 15, 16, 27, 28, 29, 30, 31, 32, 33, 34, 35)
# The default profile solves two poses (default_profile.DefaultProfile.measure), both with the eye
# corners: on a turned head the eye line fixes roll and pitch better than the jaw alone. The
# head pose it reports, and the frame its brows and nose bridge are measured in, adds them to
# the rigid points. The frame of the eyes and the mouth, and of the eye patches, also drops
# the contour points 1 and 15, which slide along the silhouette as the head turns. On the
# synthetic video under 20 degrees of yaw, against the rigid points alone: the smiles moved
# 0.077 instead of 0.106, the blinks 0.094 instead of 0.121 (with appearance.MEDIAN); the brows
# want 1 and 15 (browDownRight's Spearman fell to 0.79 without them).
HEAD_POSE_POINTS = RIGID_POINTS + (36, 39, 42, 45)
EYE_LINE_POINTS = (0, 16, 27, 28, 29, 30, 31, 32, 33, 34, 35, 36, 39, 42, 45)
HEAD_WIDTH_MM = 140.0  # a typical jaw width at ear level, to report translation in mm


# The camera when its field of view is not known: a focal length of one image width, about
# 53 degrees across (a typical webcam's is 50-70).
DEFAULT_HORIZONTAL_FOV = 2 * math.degrees(math.atan(0.5))


def focal_length(width: float, horizontal_fov: float | None = None) -> float:
    """The pinhole focal length in pixels of an image `width` pixels wide taken across
    `horizontal_fov` degrees (None: DEFAULT_HORIZONTAL_FOV)."""
    fov = DEFAULT_HORIZONTAL_FOV if horizontal_fov is None else horizontal_fov
    return 0.5 * width / math.tan(math.radians(fov) / 2)


def ray_rotation(offset: np.ndarray, focal: float) -> np.ndarray:
    """The smallest rotation that turns the camera's axis onto the ray through an image point
    `offset` (x, y) pixels from the principal point: a weak-perspective pose, solved as if
    the camera looked straight at the face, is this rotation away from the camera's frame
    (a face off to one side is seen a little from that side)."""
    d = np.array([offset[0], offset[1], focal], np.float64)
    d /= np.linalg.norm(d)
    axis = np.array([-d[1], d[0], 0.0])  # z x d
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        return np.eye(3)
    k = np.cross(np.eye(3), axis / s)  # the cross-product matrix of the unit axis
    return np.eye(3) + s * k + (1 - float(d[2])) * (k @ k)  # Rodrigues: sin = s, cos = d_z


def rotation_matrix(pitch: float, yaw: float, roll: float) -> np.ndarray:
    """R from our angles in degrees (see the module's docstring for the conventions)."""
    p, y, r = (math.radians(v) for v in (-pitch, -yaw, roll))
    rx = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
    ry = np.array([[math.cos(y), 0, math.sin(y)], [0, 1, 0], [-math.sin(y), 0, math.cos(y)]])
    rz = np.array([[math.cos(r), -math.sin(r), 0], [math.sin(r), math.cos(r), 0], [0, 0, 1]])
    rotation: np.ndarray = rz @ ry @ rx
    return rotation


def euler_degrees(rot: np.ndarray) -> tuple[float, float, float]:
    """(pitch, yaw, roll) in degrees from R = Rz(roll) Ry(-yaw) Rx(-pitch)."""
    ry = math.asin(max(-1.0, min(1.0, -rot[2, 0])))
    rx = math.atan2(rot[2, 1], rot[2, 2])
    rz = math.atan2(rot[1, 0], rot[0, 0])
    return -math.degrees(rx), -math.degrees(ry), math.degrees(rz)


@dataclass(frozen=True)
class HeadPose:
    rotation: np.ndarray  # 3x3, model -> camera
    translation: np.ndarray  # (3,), model units (head widths) in the camera frame
    focal: float
    centre: tuple[float, float]

    @property
    def angles(self) -> tuple[float, float, float]:
        return euler_degrees(self.rotation)

    def project(self, points: np.ndarray) -> np.ndarray:
        cam = points @ self.rotation.T + self.translation
        pixels: np.ndarray = self.focal * cam[:, :2] / cam[:, 2:3] + np.array(self.centre)
        return pixels

    def frontalise(self, landmarks: np.ndarray, model: np.ndarray = MEAN_FACE) -> np.ndarray:
        """The landmarks in the head's own frame (x, y in head widths, frontal): each point's
        offset from where the mean face projects is mapped back through the local projection,
        taking the offset to lie in the face's own x-y plane. Turning or tilting the head then
        leaves these coordinates where they were; expressions move them."""
        cam = model @ self.rotation.T + self.translation
        offset = np.asarray(landmarks, np.float64) - self.project(model)
        scale = self.focal / cam[:, 2]  # pixels per model unit at each point's depth
        jac = self.rotation[:2, :2]  # image motion of a face-plane offset (weak perspective)
        local = np.linalg.solve(jac, (offset / scale[:, None]).T).T
        return model[:, :2] + local


class PoseEstimator:
    """solvePnP on `points` (RIGID_POINTS unless told) against the mean face, seeded with the
    previous pose so consecutive frames give consistent answers. The camera is a pinhole of
    `horizontal_fov` degrees across (None: DEFAULT_HORIZONTAL_FOV) centred in the image."""

    def __init__(
        self,
        model: np.ndarray = MEAN_FACE,
        points: tuple[int, ...] = RIGID_POINTS,
        horizontal_fov: float | None = None,
    ) -> None:
        self.model = model
        self.points = list(points)
        self.horizontal_fov = horizontal_fov
        self._rvec: np.ndarray | None = None
        self._tvec: np.ndarray | None = None

    def reset(self) -> None:
        self._rvec = self._tvec = None

    def estimate(self, landmarks: np.ndarray, image_size: tuple[int, int]) -> HeadPose:
        w, h = image_size
        focal = focal_length(w, self.horizontal_fov)
        centre = (w / 2.0, h / 2.0)
        cam = np.array([[focal, 0, centre[0]], [0, focal, centre[1]], [0, 0, 1]])
        obj = self.model[self.points]
        img = np.asarray(landmarks, np.float64)[self.points]
        if self._rvec is None:
            # start frontal at the distance the face's size implies
            width = float(np.ptp(img[:, 0])) or 1.0
            self._rvec = np.zeros((3, 1))
            c = img.mean(axis=0)
            z = focal / width
            self._tvec = np.array(
                [[(c[0] - centre[0]) * z / focal], [(c[1] - centre[1]) * z / focal], [z]]
            )
        ok, rvec, tvec = cv2.solvePnP(
            obj,
            img,
            cam,
            None,
            self._rvec,
            self._tvec,
            useExtrinsicGuess=True,
            flags=cv2.SOLVEPNP_ITERATIVE,
        )
        if not ok or tvec[2, 0] <= 0:
            self.reset()
            raise ValueError("head pose did not converge")
        self._rvec, self._tvec = rvec, tvec
        rot, _ = cv2.Rodrigues(rvec)
        return HeadPose(rot, tvec.ravel(), focal, centre)
