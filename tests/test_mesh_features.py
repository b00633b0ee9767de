"""The default profile's mesh features: pose from the canonical mesh, features that head
motion leaves alone and expressions move, on the subject's own sides."""

import math

import numpy as np
import pytest

from device.core import mesh_features as mf
from device.core.arkit import ARKIT_NAMES
from device.core.calibration import CalibrationTake
from device.core.default_profile import MeshDefaultProfile
from device.core.face3d import ray_rotation, rotation_matrix
from device.core.mesh_model import CANONICAL_MESH, LEVEL_PITCH
from device.core.meshfit import MeshFit
from device.core.profiles import make_profile


def canonical_eyes(mesh: np.ndarray, aperture: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """An Iris-model-like contour (0 outer corner, 1-7 lower lid, 8 inner, 9-15 upper) and
    irises at the eyes' centres, for the canonical mesh's eyes."""
    eyes, irises = np.zeros((2, 71, 2)), np.zeros((2, 5, 2))
    for eye, (outer, inner) in enumerate(((263, 362), (33, 133))):
        a, b = mesh[outer, :2], mesh[inner, :2]
        width = float(np.linalg.norm(b - a))
        t = np.linspace(0, 1, 9)
        line = a + (b - a) * t[:, None]
        bump = np.sin(np.pi * t) * aperture * width / 2
        eyes[eye, :9] = line + np.column_stack([np.zeros(9), bump])  # lower lid: below
        eyes[eye, 9:16] = (line - np.column_stack([np.zeros(9), bump]))[7:0:-1]
        irises[eye, :] = (a + b) / 2
    return eyes, irises


def posed(
    mesh, eyes, irises, pitch=0.0, yaw=0.0, roll=0.0, scale=300.0, at=(320, 240, 0), level=True
):
    """The mesh, its eye contours and irises as a camera would see the head turned from level
    (mesh_model.LEVEL_PITCH; `level=False`: from the mesh's own upright), in weak perspective
    (MediaPipe's x, y, z in image pixels)."""
    rot = rotation_matrix(pitch, yaw, roll)
    if level:
        rot = rot @ rotation_matrix(LEVEL_PITCH, 0.0, 0.0)
    t = np.array(at, float)
    pts = scale * mesh @ rot.T + t
    z_eye = [mesh[list(eye), 2].mean() for eye in mf.MESH_EYES]

    def project(q, eye):
        q3 = np.column_stack([q, np.full(len(q), z_eye[eye])])
        return (scale * q3 @ rot.T + t)[:, :2]

    e = np.stack([project(eyes[k], k) for k in range(2)])
    i = np.stack([project(irises[k], k) for k in range(2)])
    return MeshFit(pts.astype(np.float32), e.astype(np.float32), i.astype(np.float32), 1.0)


def features(fit: MeshFit) -> dict[str, float]:
    face = mf.frontal_face(fit, mf.solve_pose(fit.points))
    return dict(zip(mf.FEATURE_NAMES, mf.measure(face).tolist(), strict=True))


@pytest.mark.parametrize("axis", ["pitch", "yaw", "roll"])
def test_the_pose_is_recovered_and_head_motion_leaves_the_features_alone(axis):
    eyes, irises = canonical_eyes(CANONICAL_MESH)
    rest = features(posed(CANONICAL_MESH, eyes, irises))
    for angle in (-20.0, -7.5, 12.0, 20.0):
        fit = posed(CANONICAL_MESH, eyes, irises, **{axis: angle})
        got = dict(zip(("pitch", "yaw", "roll"), mf.solve_pose(fit.points).angles, strict=True))
        assert got[axis] == pytest.approx(angle, abs=1e-3)
        assert all(abs(v) < 1e-3 for k, v in got.items() if k != axis)
        moved = features(fit)
        assert max(abs(moved[k] - rest[k]) for k in rest) < 1e-6


def test_a_pose_of_30_degrees_reads_30():
    """Hand-made: the nose tip (1) of a head turned 30 degrees to the image's right moves
    right by sin(30) = 0.5 of its depth in front of the rigid points' centre."""
    eyes, irises = canonical_eyes(CANONICAL_MESH)
    fit = posed(CANONICAL_MESH, eyes, irises, yaw=30.0, scale=1.0, at=(0, 0, 0), level=False)
    depth = -CANONICAL_MESH[1, 2]  # in front of the centre (z = 0 there)
    assert fit.points[1, 0] == pytest.approx(
        CANONICAL_MESH[1, 0] * math.cos(math.radians(30)) + 0.5 * depth, abs=1e-6
    )
    assert mf.solve_pose(fit.points).angles[1] == pytest.approx(30.0, abs=1e-3)


def pinhole_view(angles, at, focal=640.0, size=(640, 480)):
    """The canonical mesh turned by `angles` from level and placed `at` (x, y, z in face
    widths from the camera), seen by a pinhole camera as MediaPipe's mesh gives it: x, y the
    image of each point, z its depth along the line of sight to the face, scaled as x, y."""
    rot = rotation_matrix(*angles) @ rotation_matrix(LEVEL_PITCH, 0.0, 0.0)
    at = np.array(at, float)
    pts = CANONICAL_MESH @ rot.T + at
    xy = focal * pts[:, :2] / pts[:, 2:3] + np.array(size) / 2
    sight = ray_rotation(focal * at[:2] / at[2], focal)
    z = focal * ((pts - at) @ sight)[:, 2] / np.linalg.norm(at)
    return np.column_stack([xy, z])


@pytest.mark.parametrize("angles", [(0.0, 0.0, 0.0), (10.0, -20.0, 5.0)])
@pytest.mark.parametrize(
    "at", [(0.0, 0.0, 4.0), (1.2, 0.0, 4.0), (-1.0, -0.8, 4.0), (0.0, 1.0, 3.0)]
)
def test_a_head_off_to_one_side_reads_its_pose_against_the_camera_not_the_line_of_sight(angles, at):
    """The mesh is seen along the line of sight: a head that faces the camera's axis at the
    frame's edge shows its side (`angles` read up to 20 degrees of turn); in the camera's
    frame (what the profile reports) it reads the pose it has wherever it is, to the 1-1.5
    degrees that a close head's own perspective costs a weak-perspective fit."""
    pose = mf.solve_pose(pinhole_view(angles, at))
    assert pose.camera_angles((640, 480), 640.0) == pytest.approx(angles, abs=1.5)
    off_axis = math.degrees(math.atan(math.hypot(at[0], at[1]) / at[2]))
    seen = max(abs(a - b) for a, b in zip(pose.angles, angles, strict=True))
    assert seen == pytest.approx(off_axis, abs=0.3 * off_axis + 1.5)


def weights_after(change, name: str) -> dict[str, float]:
    """The features' change (in their shapes' names) when `change` edits the mesh/eyes."""
    mesh = CANONICAL_MESH.copy()
    eyes, irises = canonical_eyes(mesh)
    rest = features(posed(mesh, eyes, irises, yaw=10.0))
    change(mesh, eyes, irises)
    moved = features(posed(mesh, eyes, irises, yaw=10.0))
    out: dict[str, float] = {}
    for f in mf.FEATURES:
        d = (moved[f.name] - rest[f.name]) / max(f.extent_pos, f.extent_neg)
        if f.positive:
            out[f.positive] = max(0.0, d)
        if f.negative:
            out[f.negative] = max(0.0, -d)
    return out


def strongest(w: dict[str, float]) -> str:
    return max(w, key=w.__getitem__)


def test_the_subjects_left_mouth_corner_raised_is_mouth_smile_left():
    def smile_left(mesh, eyes, irises):  # 291 is on the image's right: the subject's left
        mesh[[291, 308, 409, 375], 1] -= 0.03

    w = weights_after(smile_left, "smile")
    assert strongest(w) == "mouthSmileLeft"
    assert w["mouthSmileRight"] == 0.0


def test_parted_lips_open_the_jaw_and_closed_lids_blink_that_eye():
    def open_mouth(mesh, eyes, irises):  # the corners drop half as far as the lower lip
        mesh[[14, 87, 317, 17, 84, 314, 152, 148, 377], 1] += 0.1
        mesh[[61, 78, 185, 146, 291, 308, 409, 375], 1] += 0.05

    assert strongest(weights_after(open_mouth, "jaw")) == "jawOpen"

    def shut_left(mesh, eyes, irises):
        closed, _ = canonical_eyes(mesh, aperture=0.0)
        eyes[0] = closed[0]

    w = weights_after(shut_left, "blink")
    # the lids' middle was 0.95 x 0.3 eye widths apart, the default extent 0.25: shut
    assert w["eyeBlinkLeft"] == pytest.approx(0.95 * 0.3 / 0.25, abs=0.01)
    assert w["eyeBlinkRight"] == 0.0


@pytest.mark.parametrize(
    "eye, dx, dy, shape",
    [
        (0, +1, 0, "eyeLookOutLeft"),  # the subject's left iris towards the image's right
        (0, -1, 0, "eyeLookInLeft"),
        (1, +1, 0, "eyeLookInRight"),  # the right iris towards the nose
        (1, -1, 0, "eyeLookOutRight"),
        (0, 0, -1, "eyeLookUpLeft"),
        (1, 0, +1, "eyeLookDownRight"),
    ],
)
def test_the_iris_moved_inside_the_eye_is_that_gaze(eye, dx, dy, shape):
    def look(mesh, eyes, irises):
        width = float(np.linalg.norm(eyes[eye, 0] - eyes[eye, 8]))
        irises[eye, :] += np.array([dx, dy]) * 0.12 * width

    w = weights_after(look, shape)
    assert strongest(w) == shape


def test_every_arkit_shape_is_computed_or_said_why_not():
    assert set(mf.SHAPES) | set(mf.NOT_COMPUTED) == set(ARKIT_NAMES)
    assert not set(mf.SHAPES) & set(mf.NOT_COMPUTED)
    assert len(set(mf.SHAPES)) == len(mf.SHAPES)


def test_the_typical_face_is_read_on_every_feature_and_is_a_face_at_rest():
    """The neutral a still photo is read against (derived from many faces) names every
    feature, no stale one, and is a face at rest: eyes open about a quarter of their width,
    lips nearly closed, mouth corners level with the mouth's centre."""
    from device.core.mesh_model import NEUTRAL_FEATURES

    assert list(NEUTRAL_FEATURES) == list(mf.FEATURE_NAMES)
    n = dict(zip(mf.FEATURE_NAMES, mf.default_neutral(), strict=True))
    assert 0.18 < n["eye_open_left"] < 0.35 and 0.18 < n["eye_open_right"] < 0.35
    assert 0.0 <= n["lip_gap"] < 0.3 * mf.FEATURES[0].extent_pos
    assert abs(n["corner_lift_left"]) < 0.01 and abs(n["corner_lift_right"]) < 0.01


def test_the_profile_on_the_mesh_weights_every_shape_and_calibrates():
    profile = make_profile("default", landmarks="mesh")
    assert isinstance(profile, MeshDefaultProfile)
    eyes, irises = canonical_eyes(CANONICAL_MESH)
    fit = posed(CANONICAL_MESH, eyes, irises)
    with pytest.raises(ValueError, match="mesh"):
        profile.measure(0.0, np.zeros((68, 2)), np.zeros((4, 4), np.uint8))
    take = CalibrationTake(40)
    for k in range(40):
        m = profile.measure(k / 30, np.zeros((68, 2)), np.zeros((4, 4), np.uint8), fit)
        if m.ready:
            take.add(m.features, m.rotation)
    cal = profile.calibrate(take, "mesh")
    assert set(cal.lo) == set(mf.FEATURE_NAMES)
    s = profile.solve(m, cal)
    assert set(s.weights) == set(mf.SHAPES)
    assert all(v == pytest.approx(0.0, abs=1e-6) for v in s.weights.values())  # at rest


def test_a_speech_take_rests_the_jaw_at_the_lips_shut_not_half_open():
    """A person who talks through the take has the lips apart most of it and shut now and
    then (the Obama clip: its median read as the jaw's rest clamped half its frames to 0).
    The jaw must read shut lips as closed and its median opening as open."""
    profile = make_profile("default", landmarks="mesh")
    eyes, irises = canonical_eyes(CANONICAL_MESH)

    def mouth(gap: float):
        mesh = CANONICAL_MESH.copy()
        mesh[[14, 87, 317, 17, 84, 314, 152, 148, 377], 1] += gap  # lower lip and chin drop
        return posed(mesh, eyes, irises)

    shut, talking, wide = mouth(0.0), mouth(0.06), mouth(0.12)
    take = CalibrationTake(200)
    for k in range(200):
        fit = shut if k % 30 >= 23 else wide if k % 30 in (10, 11) else talking
        m = profile.measure(k / 30, np.zeros((68, 2)), np.zeros((4, 4), np.uint8), fit)
        if m.ready:
            take.add(m.features, m.rotation)
    cal = profile.calibrate(take, "mesh")
    read = {}
    for start, (name, fit) in enumerate((("shut", shut), ("talking", talking))):
        for k in range(60):  # let the smoothing settle on this face
            m = profile.measure(
                10 * (start + 1) + k / 30, np.zeros((68, 2)), np.zeros((4, 4), np.uint8), fit
            )
        read[name] = profile.solve(m, cal).weights["jawOpen"]
    assert read["shut"] == pytest.approx(0.0, abs=0.05), read
    assert read["talking"] > 0.3, read


@pytest.mark.parametrize(
    "smiling_at",
    [
        lambda k: k < 40 or 150 <= k < 160,  # from the first frame, then let go (lp_d14)
        lambda k: k >= 80,  # at rest, then smiling for most of the take (lp_d0)
    ],
    ids=["starts-on-a-smile", "smiles-most-of-the-take"],
)
def test_a_take_that_is_not_mostly_at_rest_does_not_make_a_smile_neutral(smiling_at):
    """Real takes rarely follow the protocol: neither a smile held over the first samples nor
    one held for most of the take may become the neutral. The smile must still read as a
    smile, and the resting face as rest."""
    profile = make_profile("default", landmarks="mesh")
    eyes, irises = canonical_eyes(CANONICAL_MESH)
    smiling = CANONICAL_MESH.copy()
    smiling[[291, 308, 409, 375, 61, 78, 185, 146], 1] -= 0.03
    rest, smile = posed(CANONICAL_MESH, eyes, irises), posed(smiling, eyes, irises)
    take = CalibrationTake(200)
    for k in range(200):
        fit = smile if smiling_at(k) else rest
        m = profile.measure(k / 30, np.zeros((68, 2)), np.zeros((4, 4), np.uint8), fit)
        if m.ready:
            take.add(m.features, m.rotation)
    cal = profile.calibrate(take, "mesh")
    for start, fit, expected in ((10, rest, 0.0), (20, smile, 1.0)):
        for k in range(60):  # let the smoothing settle on this face
            t = start + k / 30
            m = profile.measure(t, np.zeros((68, 2)), np.zeros((4, 4), np.uint8), fit)
        w = profile.solve(m, cal).weights
        assert w["mouthSmileLeft"] == pytest.approx(expected, abs=0.05)
        assert w["mouthSmileRight"] == pytest.approx(expected, abs=0.05)
