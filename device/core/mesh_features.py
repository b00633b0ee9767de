"""The default profile's features on the `mesh` backend (device/meshfit.py): MediaPipe Face
Mesh's 468 points with depth and the Iris model's eyelids and irises. Pure functions.

The head pose is a 3-D similarity (scale, rotation, translation) of the canonical mesh
(device/mesh_model.py) onto the fitted mesh, solved on points that no expression moves. Every
feature is then measured on the mesh taken back into the canonical frame (face widths, x to
the image's right, y down, z away from the camera), so roll, yaw and pitch alike leave it
where it was: the mesh's own depth makes pitch as honest as the other two axes. The head
angles come from that pose refined with the depth weighted more (head_pose).

Indices are MediaPipe's. The subject's left is the image's right on a non-mirrored camera
(mesh 263/362/291/300..., iris-model eye 0); "Left"/"Right" in shape names are the subject's,
as ARKit's. docs/mesh-features.md lists every feature and all 52 ARKit shapes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from device.core.face3d import euler_degrees, ray_rotation, rotation_matrix
from device.core.mesh_model import CANONICAL_MESH, LEVEL_PITCH, NEUTRAL_FEATURES
from device.core.meshfit import N_MESH_POINTS, MeshFit

# Forehead, nose bridge and tip, cheekbones, temples and the eye corners: the points that
# follow the skull, not the expression.
RIGID_POINTS = (
    6, 168, 197, 195, 5, 4, 1, 10, 151, 9, 8, 234, 454, 127, 356, 93, 323, 116, 345, 117, 346,
    33, 263, 133, 362,
)  # fmt: skip

# The Iris model's eye contour: 0 the outer corner, 1-7 the lower lid, 8 the inner corner,
# 9-15 the upper lid back towards the outer corner (both eyes, after the model's mirroring).
OUTER, INNER = 0, 8
LOWER_LID = tuple(range(1, 8))
UPPER_LID = tuple(range(9, 16))
LID_MIDDLE_LOWER = (3, 4, 5)
LID_MIDDLE_UPPER = (11, 12, 13)
# The mesh's own eyelids, for when the iris model did not run: (upper, lower, inner, outer)
MESH_EYES = ((386, 374, 362, 263), (159, 145, 133, 33))


@dataclass(frozen=True)
class MeshPose:
    scale: float  # image pixels per canonical unit (face width)
    rotation: np.ndarray  # 3x3, canonical -> camera
    translation: np.ndarray  # (3,) image pixels

    @property
    def angles(self) -> tuple[float, float, float]:
        """(pitch, yaw, roll) in degrees, the conventions of device/face3d.py, from level
        (LEVEL_PITCH: how the derive people face a camera on average) rather than from the
        canonical mesh's forehead -> chin upright, the frame the features are measured in.
        Against the line of sight: the mesh is weak-perspective, as if the camera looked
        straight at the face (camera_angles turns them into the camera's frame)."""
        return euler_degrees(self.rotation @ _LEVEL.T)

    def camera_angles(self, image_size: tuple[int, int], focal: float) -> tuple[float, ...]:
        """`angles` in the camera's frame: a head facing along the camera's axis reads 0, 0,
        0 anywhere in the picture (a pinhole of `focal` pixels, centred in the image)."""
        offset = self.translation[:2] - np.array(image_size, np.float64) / 2
        return euler_degrees(ray_rotation(offset, focal) @ self.rotation @ _LEVEL.T)

    def frontalise(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) image-space points back in the canonical frame."""
        frontal: np.ndarray = ((points - self.translation) @ self.rotation) / self.scale
        return frontal


def _centred(model: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The model's RIGID_POINTS about their mean, the mean, and their sum of squares."""
    a = np.asarray(model, np.float64)[_RIGID]
    ma = a.mean(axis=0)
    a0 = a - ma
    return a0, ma, float((a0**2).sum())


_RIGID = np.array(RIGID_POINTS)
_LEVEL = rotation_matrix(LEVEL_PITCH, 0.0, 0.0)  # the level head, in the canonical frame
_CANONICAL_CENTRED = _centred(CANONICAL_MESH)  # solved against on every frame


def solve_pose(points: np.ndarray, model: np.ndarray = CANONICAL_MESH) -> MeshPose:
    """The similarity s R model + t closest to `points` on RIGID_POINTS (Umeyama's method)."""
    a0, ma, a0_sq = _CANONICAL_CENTRED if model is CANONICAL_MESH else _centred(model)
    b = np.asarray(points)[_RIGID].astype(np.float64)
    mb = b.mean(axis=0)
    u, sv, vt = np.linalg.svd((b - mb).T @ a0)
    d = np.array([1.0, 1.0, float(np.sign(np.linalg.det(u @ vt)))])
    rot = (u * d) @ vt  # u diag(d) vt
    scale = float(sv @ d / a0_sq)  # trace(diag(sv) diag(d)) / |a0|^2
    if not scale > 0:
        raise ValueError("degenerate mesh: no head pose")
    return MeshPose(scale, rot, mb - scale * rot @ ma)


def head_pose(points: np.ndarray, pose: MeshPose, model: np.ndarray = CANONICAL_MESH) -> MeshPose:
    """The pose the head angles are read from: `pose` (solve_pose's) turned about the
    camera's x axis (a nod) by the Gauss-Newton steps that fit RIGID_POINTS with the depth
    residuals weighted DEPTH_WEIGHT times the image ones. The mesh's depth follows a nod more
    fully than its image positions, which keep nearer a frontal face: with equal weights the
    derive people's +/-20 degree pitch sweeps read 0.78 of their pitch (docs/accuracy.md).
    Yaw and roll keep solve_pose's (refined too, they followed the peer less), and so do the
    features: measured in the refined frame they moved more under head motion."""
    a = _CANONICAL_RIGID if model is CANONICAL_MESH else np.asarray(model, np.float64)[_RIGID]
    b = np.asarray(points)[_RIGID].astype(np.float64)
    rot, scale, shift = pose.rotation, pose.scale, pose.translation
    for _ in range(POSE_STEPS):
        q = a @ rot.T  # the model's points turned
        residual = (scale * q + shift - b) * _POSE_WEIGHT
        # the weighted Jacobian: a nod w about x, d(s R a)/dw = -s [q]x e_x (no x part); the
        # scale, q; the shift, the identity (the same in every step: copied in)
        jac = _SHIFT_JACOBIAN.copy()
        jac[:, 1, 0] = q[:, 2] * -scale
        jac[:, 2, 0] = -q[:, 1] * -scale * DEPTH_WEIGHT
        jac[:, :, 1] = q * _POSE_WEIGHT
        j = jac.reshape(-1, 5)
        step = np.linalg.solve(j.T @ j, -j.T @ residual.ravel())
        rot = _nod(float(step[0])) @ rot
        scale, shift = scale + float(step[1]), shift + step[2:]
    return MeshPose(scale, rot, shift)


def _nod(angle: float) -> np.ndarray:
    """The rotation by `angle` radians about the camera's x axis."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


# The depth residuals' weight in head_pose: on the derive people's sweeps, before smoothing
# (relative mean absolute error, degrees, pitch / roll; yaw stays 2.38): 1: 2.93 / 0.34,
# 2: 2.00 / 0.38, 3: 1.83 / 0.40, 4: 1.85 / 0.41.
DEPTH_WEIGHT = 3.0
POSE_STEPS = 2  # from solve_pose's start: within 0.01 degrees of where the angles settle
_POSE_WEIGHT = np.array([1.0, 1.0, DEPTH_WEIGHT])
_CANONICAL_RIGID = np.asarray(CANONICAL_MESH, np.float64)[_RIGID]
# head_pose's weighted Jacobian with its shift columns (the weighted identity) filled in
_SHIFT_JACOBIAN = np.zeros((len(RIGID_POINTS), 3, 5))
_SHIFT_JACOBIAN[:, :, 2:] = np.diag(_POSE_WEIGHT)


@dataclass(frozen=True)
class FrontalFace:
    """One frame's mesh in the canonical frame, with its eyes (index 0 the subject's left)."""

    mesh: np.ndarray  # (468, 3)
    lids: np.ndarray  # (2, 16, 2): eye contour (see INNER, LOWER_LID, ...), x and y
    iris: np.ndarray | None  # (2, 2): iris centres, x and y; None without the iris model


def frontal_face(fit: MeshFit, pose: MeshPose) -> FrontalFace:
    mesh = pose.frontalise(fit.points)
    if fit.eyes is None or fit.irises is None:
        return FrontalFace(mesh, _mesh_lids(mesh), None)
    # the iris model's points are 2-D: they are taken to lie at the depth of the mesh's eye
    # around them, in the head's frame; per eye its 16 lid points, then the iris centre
    depth = mesh[_MESH_EYES, 2].mean(axis=1)
    eyes = np.concatenate([fit.eyes[:, :16], fit.irises[:, :1]], axis=1)
    lifted = _lift(eyes, depth[:, None, None], pose)
    return FrontalFace(mesh, lifted[:, :16], lifted[:, 16])


_MESH_EYES = np.array(MESH_EYES)


def _lift(points: np.ndarray, depth: np.ndarray | float, pose: MeshPose) -> np.ndarray:
    """Image points (..., 2) back into the head's frame, on the plane z = `depth` there
    (broadcast against them): the x, y that the pose projects onto them (weak perspective,
    as MediaPipe's mesh is)."""
    s, rot, t = pose.scale, pose.rotation, pose.translation
    rhs = np.asarray(points, np.float64) - t[:2] - s * rot[:2, 2] * depth
    return np.linalg.solve(s * rot[:2, :2], rhs.reshape(-1, 2).T).T.reshape(rhs.shape)


def _mesh_lids(mesh: np.ndarray) -> np.ndarray:
    """A 16-point contour from the mesh's eyelid centres and corners (no iris model)."""
    lids = []
    for upper, lower, inner, outer in MESH_EYES:
        c = np.empty((16, 2))
        c[INNER], c[OUTER] = mesh[inner, :2], mesh[outer, :2]
        c[list(LOWER_LID)] = mesh[lower, :2]
        c[list(UPPER_LID)] = mesh[upper, :2]
        lids.append(c)
    return np.array(lids)


# The lengths below also measure many faces at once, stacked along a last axis (how
# `_linear_form` reads their weights): hence means along the first axis, and `Length`.
Length = Any  # a float, or an array of floats for stacked faces


def _y(f: FrontalFace, *idx: int) -> Length:
    return f.mesh[list(idx), 1].mean(axis=0)


def _x(f: FrontalFace, *idx: int) -> Length:
    return f.mesh[list(idx), 0].mean(axis=0)


def _z(f: FrontalFace, *idx: int) -> Length:
    return f.mesh[list(idx), 2].mean(axis=0)


def _midline(f: FrontalFace) -> Length:
    return _x(f, 168, 6, 197, 195, 5, 4)


def _mouth_y(f: FrontalFace) -> Length:
    return _y(f, 0, 17, 13, 14)


def _mouth_x(f: FrontalFace) -> Length:
    return _x(f, 0, 17, 13, 14)


def _eye_line(f: FrontalFace) -> Length:
    return _y(f, 33, 133, 362, 263)


# The eyes' features below are lengths that `measure` divides by the eye's width
# (MeshFeature.eye): an eye's opening is about a third of its width, whoever's eye it is.


def _aperture(f: FrontalFace, eye: int) -> Length:
    """Lid to lid across the eye's middle: about a third of the eye's width open, 0 shut."""
    c = f.lids[eye]
    return c[list(LID_MIDDLE_LOWER), 1].mean(axis=0) - c[list(LID_MIDDLE_UPPER), 1].mean(axis=0)


def _lower_lid(f: FrontalFace, eye: int) -> Length:
    """The lower lid raised towards the corners' line."""
    c = f.lids[eye]
    return (c[INNER, 1] + c[OUTER, 1]) / 2 - c[list(LID_MIDDLE_LOWER), 1].mean(axis=0)


def _gaze(f: FrontalFace, eye: int, axis: int) -> Length:
    """The iris centre from the eye's centre (its corners across, its lids up and down)."""
    c = f.lids[eye]
    centre = (c[INNER, axis] + c[OUTER, axis]) / 2 if axis == 0 else c[:, 1].mean(axis=0)
    iris = f.iris[eye, axis] if f.iris is not None else centre
    return iris - centre


@dataclass(frozen=True)
class MeshFeature:
    name: str
    measure: Callable[[FrontalFace], Length]
    positive: str | None  # ARKit shape driven by an increase
    negative: str | None  # ARKit shape driven by a decrease
    extent_pos: float  # default distance from neutral to a full expression
    extent_neg: float
    doc: str
    eye: int | None = None  # measured in this eye's widths (0 the subject's left)
    gaze: bool = False  # needs the iris model (0 without it)


# Default extents (what a calibration take replaces): a blink shuts the lids' opening, which
# is 0.25 of the eye's width on the median of the 60 derive faces; the others are geometric
# estimates of a full expression in face widths. docs/mesh-features.md says why the synthetic
# warps' pulls (scripts/derive_mesh_extents.py) are not used.
FEATURES: tuple[MeshFeature, ...] = (
    MeshFeature("lip_gap", lambda f: _y(f, 14, 87, 317) - _y(f, 13, 82, 312), "jawOpen", None,
                0.12, 0.0, "inner lips apart (13, 82, 312 to 14, 87, 317), the seed's jaw pair"),
    MeshFeature("jaw_side", lambda f: _x(f, 152, 148, 377) - _midline(f), "jawLeft", "jawRight",
                0.04, 0.04, "chin (152, 148, 377) beside the nose's midline"),
    MeshFeature("jaw_forward", lambda f: _z(f, 234, 454) - _z(f, 152, 148, 377), "jawForward",
                None, 0.03, 0.0, "chin brought towards the camera against the temples' depth"),
    MeshFeature("lip_close", lambda f: _y(f, 152) - _y(f, 14), "mouthClose", None, 0.04, 0.0,
                "inner lower lip (14) raised towards the nose, relative to the chin (152)"),
    MeshFeature("lip_forward", lambda f: _z(f, 61, 291) - _z(f, 0, 17, 13, 14), "mouthFunnel",
                None, 0.03, 0.0, "lips' centre pushed out past the corners (depth)"),
    MeshFeature("mouth_width", lambda f: -(_x(f, 291) - _x(f, 61)), "mouthPucker", None, 0.07,
                0.0, "mouth corners (61, 291) drawing together, negated width"),
    MeshFeature("mouth_shift", lambda f: _x(f, 0, 13) - _midline(f), "mouthLeft", "mouthRight",
                0.03, 0.03, "upper lip centre (0, 13) beside the nose's midline"),
    MeshFeature("corner_lift_left", lambda f: _mouth_y(f) - _y(f, 291, 308, 409, 375),
                "mouthSmileLeft", "mouthFrownLeft", 0.035, 0.025,
                "corner 291 with 308, 409, 375 above the mouth's centre (0, 17, 13, 14)"),
    MeshFeature("corner_lift_right", lambda f: _mouth_y(f) - _y(f, 61, 78, 185, 146),
                "mouthSmileRight", "mouthFrownRight", 0.035, 0.025,
                "corner 61 with 78, 185, 146 above the mouth's centre"),
    MeshFeature("corner_out_left", lambda f: _x(f, 291) - _mouth_x(f), "mouthStretchLeft", None,
                0.04, 0.0, "mouth corner 291 out from the mouth's centre"),
    MeshFeature("corner_out_right", lambda f: _mouth_x(f) - _x(f, 61), "mouthStretchRight",
                None, 0.04, 0.0, "mouth corner 61 out from the mouth's centre"),
    MeshFeature("lip_thin_left",
                lambda f: -((_y(f, 310) - _y(f, 270)) + (_y(f, 321) - _y(f, 318))),
                "mouthPressLeft", None, 0.015, 0.0,
                "lips pressed thin beside corner 291: 270-310 plus 318-321, negated"),
    MeshFeature("lip_thin_right",
                lambda f: -((_y(f, 80) - _y(f, 40)) + (_y(f, 91) - _y(f, 88))),
                "mouthPressRight", None, 0.015, 0.0,
                "lips pressed thin beside corner 61: 40-80 plus 88-91, negated"),
    MeshFeature("upper_lip", lambda f: _y(f, 13, 82, 312) - _y(f, 0, 37, 267),
                "mouthShrugUpper", "mouthRollUpper", 0.012, 0.02,
                "upper lip's red (0, 37, 267 to 13, 82, 312): everted wider, rolled in thinner"),
    MeshFeature("lower_lip", lambda f: _y(f, 17, 84, 314) - _y(f, 14, 87, 317),
                "mouthShrugLower", "mouthRollLower", 0.015, 0.025,
                "lower lip's red (14, 87, 317 to 17, 84, 314): everted wider, rolled in thinner"),
    MeshFeature("lip_down_left", lambda f: _y(f, 317, 402, 318) - _y(f, 14),
                "mouthLowerDownLeft", None, 0.02, 0.0,
                "lower lip beside the centre (317, 402, 318) below its centre (14)"),
    MeshFeature("lip_down_right", lambda f: _y(f, 87, 178, 88) - _y(f, 14), "mouthLowerDownRight",
                None, 0.02, 0.0, "lower lip beside the centre (87, 178, 88) below its centre (14)"),
    MeshFeature("lip_up_left", lambda f: _y(f, 13) - _y(f, 312, 311, 310), "mouthUpperUpLeft",
                None, 0.02, 0.0, "upper lip beside the centre (312, 311, 310) above its centre"),
    MeshFeature("lip_up_right", lambda f: _y(f, 13) - _y(f, 82, 81, 80), "mouthUpperUpRight",
                None, 0.02, 0.0, "upper lip beside the centre (82, 81, 80) above its centre"),
    MeshFeature("eye_open_left", lambda f: _aperture(f, 0), "eyeWideLeft", "eyeBlinkLeft", 0.1,
                0.25, "lids apart across the eye's middle, in eye widths (iris model)", eye=0),
    MeshFeature("eye_open_right", lambda f: _aperture(f, 1), "eyeWideRight", "eyeBlinkRight", 0.1,
                0.25, "lids apart across the eye's middle, in eye widths (iris model)", eye=1),
    MeshFeature("lower_lid_left", lambda f: _lower_lid(f, 0), "eyeSquintLeft", None, 0.05, 0.0,
                "lower lid raised towards the corners' line, in eye widths", eye=0),
    MeshFeature("lower_lid_right", lambda f: _lower_lid(f, 1), "eyeSquintRight", None, 0.05, 0.0,
                "lower lid raised towards the corners' line, in eye widths", eye=1),
    MeshFeature("gaze_x_left", lambda f: _gaze(f, 0, 0), "eyeLookOutLeft", "eyeLookInLeft", 0.15,
                0.15, "left iris towards the image's right (outwards)", eye=0, gaze=True),
    MeshFeature("gaze_x_right", lambda f: _gaze(f, 1, 0), "eyeLookInRight", "eyeLookOutRight",
                0.15, 0.15, "right iris towards the image's right (inwards)", eye=1, gaze=True),
    MeshFeature("gaze_y_left", lambda f: _gaze(f, 0, 1), "eyeLookDownLeft", "eyeLookUpLeft",
                0.08, 0.08, "left iris below the eye's centre line", eye=0, gaze=True),
    MeshFeature("gaze_y_right", lambda f: _gaze(f, 1, 1), "eyeLookDownRight", "eyeLookUpRight",
                0.08, 0.08, "right iris below the eye's centre line", eye=1, gaze=True),
    MeshFeature("cheek_left", lambda f: _eye_line(f) - _y(f, 280, 346, 347), "cheekSquintLeft",
                None, 0.02, 0.0, "cheek (280, 346, 347) raised towards the eyes' line"),
    MeshFeature("cheek_right", lambda f: _eye_line(f) - _y(f, 50, 117, 118), "cheekSquintRight",
                None, 0.02, 0.0, "cheek (50, 117, 118) raised towards the eyes' line"),
    MeshFeature("cheek_width", lambda f: _x(f, 425, 411, 427) - _x(f, 205, 187, 207), "cheekPuff",
                None, 0.04, 0.0, "cheeks beside the mouth (205, 187, 207 / 425, 411, 427) apart"),
    MeshFeature("sneer_left", lambda f: _y(f, 1, 4) - _y(f, 294, 327, 278), "noseSneerLeft", None,
                0.02, 0.0, "nose wing (294, 327, 278) raised against the nose tip (1, 4)"),
    MeshFeature("sneer_right", lambda f: _y(f, 1, 4) - _y(f, 64, 98, 48), "noseSneerRight", None,
                0.02, 0.0, "nose wing (64, 98, 48) raised against the nose tip (1, 4)"),
    MeshFeature("brow_inner", lambda f: _eye_line(f) - _y(f, 107, 336, 55, 285, 66, 296),
                "browInnerUp", None, 0.04, 0.0,
                "inner brows (107, 66, 55 / 336, 296, 285) above the eyes' corners"),
    MeshFeature("brow_outer_left", lambda f: _eye_line(f) - _y(f, 300, 276, 293, 283),
                "browOuterUpLeft", None, 0.05, 0.0,
                "outer brow (300, 276, 293, 283) above the eyes' corners"),
    MeshFeature("brow_outer_right", lambda f: _eye_line(f) - _y(f, 70, 46, 63, 53),
                "browOuterUpRight", None, 0.05, 0.0,
                "outer brow (70, 46, 63, 53) above the eyes' corners"),
    MeshFeature("brow_left", lambda f: _eye_line(f) - _y(f, 336, 296, 334, 293, 300, 285, 295,
                                                          282, 283, 276),
                None, "browDownLeft", 0.0, 0.025,
                "whole left brow above the eyes' corners, lowered"),
    MeshFeature("brow_right", lambda f: _eye_line(f) - _y(f, 107, 66, 105, 63, 70, 55, 65, 52,
                                                           53, 46),
                None, "browDownRight", 0.0, 0.025,
                "whole right brow above the eyes' corners, lowered"),
)  # fmt: skip

FEATURE_NAMES: tuple[str, ...] = tuple(f.name for f in FEATURES)
SHAPES: tuple[str, ...] = tuple(
    s for f in FEATURES for s in (f.positive, f.negative) if s is not None
)

# ARKit shapes this backend does not compute, and why (docs/mesh-features.md).
NOT_COMPUTED: dict[str, str] = {
    "mouthDimpleLeft": "a dimple is a fold in the cheek's skin: the mesh's vertices do not "
    "show it apart from a stretch of the corner",
    "mouthDimpleRight": "as mouthDimpleLeft",
    "tongueOut": "the face mesh has no tongue",
}


N_INPUTS = N_MESH_POINTS * 3 + 2 * 16 * 2 + 2 * 2  # mesh x, y, z; lids x, y; irises x, y


def _inputs(face: FrontalFace) -> np.ndarray:
    iris = face.iris if face.iris is not None else np.full((2, 2), np.nan)
    return np.concatenate([face.mesh.ravel(), face.lids.ravel(), iris.ravel()])


def _stacked(inputs: np.ndarray) -> FrontalFace:
    """The faces whose inputs are the columns of `inputs` (N_INPUTS, n), stacked."""
    n = inputs.shape[1]
    mesh = inputs[: N_MESH_POINTS * 3].reshape(N_MESH_POINTS, 3, n)
    lids = inputs[N_MESH_POINTS * 3 : N_MESH_POINTS * 3 + 64].reshape(2, 16, 2, n)
    return FrontalFace(mesh, lids, inputs[-4:].reshape(2, 2, n))


def _linear_form() -> np.ndarray:
    """Every feature's lengths are sums of coordinates with fixed weights: read once by
    measuring the unit inputs (all at once, stacked), they make `measure` one product."""
    units = _stacked(np.eye(N_INPUTS))
    return np.array([f.measure(units) for f in FEATURES])


_COEFFICIENTS = _linear_form()
# Each feature's eye (-1 for the rest of the face): a region whose features move together
EYE_OF_FEATURE = np.array([-1 if f.eye is None else f.eye for f in FEATURES])
_GAZE = np.array([f.gaze for f in FEATURES])
_OF_AN_EYE = EYE_OF_FEATURE >= 0
_EYE_INDEX = np.maximum(EYE_OF_FEATURE, 0)  # an eye's width to divide by (any, for the rest)


def measure(face: FrontalFace) -> np.ndarray:
    """Every feature of one frontal face, in FEATURES order."""
    x = np.nan_to_num(_inputs(face), copy=False)  # _inputs' array is its own
    values = _COEFFICIENTS @ x
    widths = np.linalg.norm(face.lids[:, OUTER] - face.lids[:, INNER], axis=1)
    values = np.where(_OF_AN_EYE, values / widths[_EYE_INDEX], values)
    return np.where(_GAZE, 0.0, values) if face.iris is None else values


def default_extents() -> tuple[np.ndarray, np.ndarray]:
    return (np.array([f.extent_neg for f in FEATURES]), np.array([f.extent_pos for f in FEATURES]))


def default_neutral() -> np.ndarray:
    """The typical face's features (the median over the derive faces, device/mesh_model.py):
    the neutral before any calibration, until the face's own rest is known
    (default_profile.AutoNeutral), and for a still photo."""
    return np.array([NEUTRAL_FEATURES[name] for name in FEATURE_NAMES])
