"""The default profile as it ships (the mesh backend, BlazeFace) on the synthetic video: what
the mesh follows of a 2-D warp, and what the out-of-the-box config is."""

import pytest

from device.cli.cmd_accuracy import measure
from device.core import mesh_features
from device.core.default_profile import MeshDefaultProfile
from device.service import config
from device.service.config import pipeline_for
from device.tracking.sources import VideoFile


@pytest.fixture(scope="module")
def mesh_result(calib_test_video):
    return {s["shape"]: s for s in measure(config.load(None), calib_test_video)["shapes"]}


def test_the_default_config_is_the_mesh_with_blazeface_and_the_seed_keeps_the_papers():
    t = config.load(None).tracking
    assert (t.profile, t.landmarks, t.detector) == ("default", "mesh", "blazeface")
    t = config.load(None, {"tracking.profile": "seed"}).tracking
    assert (t.landmarks, t.detector) == ("dlib", "lbp")
    t = config.load(None, {"tracking.landmarks": "dlib"}).tracking
    assert t.detector == "lbp"  # dlib keeps the detector it had


def test_the_mesh_follows_the_jaw_the_blinks_and_the_brows_of_the_warp(mesh_result):
    """The warp's smile is not followed: the astronaut already smiles in her photo, and the
    warp lifts one corner a little more, which the mesh (trained on real faces) barely moves
    with (docs/mesh-features.md); the real clips are where smiles are measured."""
    for shape, least in (
        ("jawOpen", 0.9),
        ("eyeBlinkLeft", 0.9),
        ("eyeBlinkRight", 0.9),
        ("browOuterUpLeft", 0.7),
        ("browOuterUpRight", 0.7),
    ):
        s = mesh_result[shape]
        assert s["spearman_driven"] >= least, s
        assert s["crosstalk"] <= 0.1, s


def test_the_default_pipeline_tracks_with_the_mesh_and_weights_every_shape(calib_test_video):
    cfg = config.load(None)
    pipeline = pipeline_for(cfg)
    assert isinstance(pipeline.profile, MeshDefaultProfile)
    camera = VideoFile(calib_test_video)
    results = [pipeline.process(f) for _, f in zip(range(40), camera.frames(), strict=False)]
    camera.close()
    assert all(r.face and r.observation.mesh is not None for r in results)
    assert len(results[-1].weights) == 49
    assert sum(r.observation.detected for r in results) <= 2  # detect once, then track
    at_rest = [max(r.weights.values()) for r in results[8:20]]  # the video's first frames
    assert max(at_rest) < 0.25, at_rest


def test_photos_not_used_to_derive_the_mesh_read_level_on_average():
    """The canonical mesh's level is the derive photos' mean pitch; the other half of the
    photos (other people) must read level on average too, not a few degrees nose-down as
    forehead -> chin upright read them (-4.8)."""
    import numpy as np
    from helpers import require

    from device.core import mesh_features
    from device.tracking.sources import as_frame
    from hw_sim.faces import default_faces_dir, load_faces

    folder = default_faces_dir()
    require(
        folder is not None and (folder / "landmarks.json").is_file(),
        "no faces folder (../shared/devdata/faces; or set FACEAR_FACES)",
    )
    cfg = config.load(None)
    tracker = pipeline_for(cfg).tracker
    pitches = []
    for _, image, _ in load_faces(folder)[1::2]:  # the report half
        tracker.reset()
        frame = as_frame(image, 0.0, 0)
        obs = tracker.track(frame.gray, frame.color)
        if obs is not None and obs.mesh is not None:
            pose = mesh_features.solve_pose(obs.mesh.points)
            pitches.append(mesh_features.head_pose(obs.mesh.points, pose).angles[0])
    assert len(pitches) >= 50
    assert abs(np.mean(pitches)) < 2.0, np.mean(pitches)


def test_a_turn_reads_the_same_from_any_rest_the_person_was_calibrated_at():
    """A person who rests turned (a camera off to one side) and then turns 20 degrees about
    the camera's vertical reads a yaw of 20 and nothing else, however they rested; taking
    the rest's angles off each angle would read pitch and roll that did not happen."""
    from device.core.calibration import Calibration
    from device.core.default_profile import relative_rotation
    from device.core.face3d import euler_degrees, rotation_matrix

    rest = (8.0, -25.0, 6.0)
    turned = euler_degrees(rotation_matrix(0.0, 20.0, 0.0) @ rotation_matrix(*rest))
    reference = dict(zip(("pitch", "yaw", "roll"), rest, strict=True))
    cal = Calibration("default", "mesh", {}, {}, reference, samples=1)
    assert relative_rotation(turned, cal) == pytest.approx((0.0, 20.0, 0.0), abs=1e-9)
    naive = [a - b for a, b in zip(turned, rest, strict=True)]
    assert max(abs(naive[0]), abs(naive[2])) > 1.0


def test_calibrated_rotation_is_from_the_rest_and_rotation_camera_carries_on(calib_test_video):
    """Uncalibrated, `rotation` is the head against the camera; once the take completes it is
    the turn from the take's rest (which then reads 0, 0, 0), and `rotation_camera` goes on
    as it was: calibrating does not move the head against the camera."""
    import numpy as np

    def run(calibration=None, take=None):
        cfg = config.load(None)
        pipeline = pipeline_for(cfg, calibration)
        if take:
            pipeline.start_calibration(take)
        camera = VideoFile(calib_test_video)
        results = [pipeline.process(f) for _, f in zip(range(70), camera.frames(), strict=False)]
        camera.close()
        return results, pipeline.calibration

    taking, calibration = run(take=40)
    before = [r for r in taking if not r.calibrated]
    assert 30 < len(before) < 70
    assert all(r.rotation == r.rotation_camera for r in before)
    again, _ = run(calibration)
    assert [r.rotation_camera for r in again] == [r.rotation_camera for r in taking]
    rest = np.median([r.rotation for r in again[:40] if r.rotation is not None], axis=0)
    assert np.abs(rest).max() < 0.5, rest
    ref = calibration.rotation_reference
    assert max(abs(v) for v in ref.values()) > 0.5  # the camera angles' rest is not 0 here


def test_the_cameras_field_of_view_sets_how_much_an_off_centre_head_is_seen_from_the_side():
    """camera.horizontal_fov: the same image of a head at the frame's edge is a head facing
    the camera's axis under a wide lens, and one turned a little away from it under a narrow
    one (it is seen less from the side); 0 (not known) reads it against the line of sight."""
    import numpy as np
    from test_mesh_features import canonical_eyes, posed

    from device.core.face3d import DEFAULT_HORIZONTAL_FOV

    eyes, irises = canonical_eyes(mesh_features.CANONICAL_MESH)
    fit = posed(mesh_features.CANONICAL_MESH, eyes, irises, yaw=15.0, at=(560, 240, 0))
    gray = np.zeros((480, 640), np.uint8)

    def yaw(fov):
        cfg = config.load(None, {"camera.horizontal_fov": fov})
        profile = pipeline_for(cfg).profile
        return float(profile.measure(0.0, np.zeros((68, 2)), gray, fit, still=True).rotation[1])

    assert yaw(0.0) == pytest.approx(15.0, abs=0.01)
    assert yaw(DEFAULT_HORIZONTAL_FOV) == pytest.approx(15.0 - 20.56, abs=0.01)  # atan(240/640)
    assert yaw(90.0) == pytest.approx(15.0 - 36.87, abs=0.01)  # atan(240 / 320): focal 320
    assert yaw(30.0) == pytest.approx(15.0 - 11.36, abs=0.01)  # atan(240 / 1194)
