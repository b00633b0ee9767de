"""The default profile as it ships (the mesh backend, BlazeFace) on the synthetic video: what
the mesh follows of a 2-D warp, and what the out-of-the-box config is."""

import pytest

from device import config
from device.cmd_accuracy import measure
from device.factory import build_pipeline
from device.profiles import MeshDefaultProfile
from device.sources import VideoFile


@pytest.fixture(scope="module")
def mesh_result(calib_test_video):
    return {s["shape"]: s for s in measure(config.load(None), calib_test_video)["shapes"]}


def test_the_default_config_is_the_mesh_with_blazeface_and_the_seed_keeps_the_papers():
    t = config.load(None)["tracking"]
    assert (t["profile"], t["landmarks"], t["detector"]) == ("default", "mesh", "blazeface")
    t = config.load(None, {"tracking.profile": "seed"})["tracking"]
    assert (t["landmarks"], t["detector"]) == ("dlib", "lbp")
    t = config.load(None, {"tracking.landmarks": "dlib"})["tracking"]
    assert t["detector"] == "lbp"  # dlib keeps the detector it had


def test_the_mesh_follows_the_jaw_the_blinks_and_the_brows_of_the_warp(mesh_result):
    """The warp's smile is not followed: the astronaut already smiles in her photo, and the
    warp lifts one corner a little more, which the mesh (trained on real faces) barely moves
    with (docs/mesh-features.md); the real clips are where smiles are measured."""
    for shape, least in (("jawOpen", 0.9), ("eyeBlinkLeft", 0.9), ("eyeBlinkRight", 0.9),
                         ("browOuterUpLeft", 0.7), ("browOuterUpRight", 0.7)):  # fmt: skip
        s = mesh_result[shape]
        assert s["spearman_driven"] >= least, s
        assert s["crosstalk"] <= 0.1, s


def test_the_default_pipeline_tracks_with_the_mesh_and_weights_every_shape(calib_test_video):
    pipeline = build_pipeline(config.load(None))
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

    from device import mesh_features
    from device.bench_landmarks import default_faces_dir, load_faces
    from device.sources import as_frame

    folder = default_faces_dir()
    require(folder is not None and (folder / "landmarks.json").is_file(),
            "no faces folder (../shared/devdata/faces; or set FACEAR_FACES)")  # fmt: skip
    tracker = build_pipeline(config.load(None)).tracker
    pitches = []
    for _, image, _ in load_faces(folder)[1::2]:  # the report half
        tracker.reset()
        frame = as_frame(image, 0.0, 0)
        obs = tracker.track(frame.gray, frame.color)
        if obs is not None and obs.mesh is not None:
            pitches.append(mesh_features.solve_pose(obs.mesh.points).angles[0])
    assert len(pitches) >= 50
    assert abs(np.mean(pitches)) < 2.0, np.mean(pitches)
