"""Builds the pipeline's parts from the [tracking] and [calibration] sections."""

from device.core.calibration import Calibration
from device.core.profiles import make_profile
from device.tracking.detect import LBP_TO_HOG, make_detector
from device.tracking.landmarks import MeshLandmarker, Supersampled, make_landmarker
from device.tracking.pipeline import Pipeline
from device.tracking.settings import CalibrationSettings, TrackingSettings, profile_settings
from device.tracking.tracker import DetectEveryFrame, FaceTracker, LandmarkTracker, MeshTracker


def build_pipeline(
    tracking: TrackingSettings,
    calibration_settings: CalibrationSettings,
    horizontal_fov: float = 0.0,
    calibration: Calibration | None = None,
    stills: bool = False,
) -> Pipeline:
    """The pipeline the (resolved) sections describe; `horizontal_fov`: the camera's
    (camera.horizontal_fov, 0 = not known); `stills`: its frames are unrelated photos
    (Pipeline)."""
    t = tracking
    detector = make_detector(
        t.detector, t.lbp_cascade, t.scale_factor, t.blazeface_range, t.mesh_models
    )
    landmarker = make_landmarker(t.landmarks, t.dlib_model, t.lbf_model, t.mesh_models)
    settings = profile_settings(t, calibration_settings, horizontal_fov)
    profile = make_profile(t.profile, t.mirror, settings, t.landmarks)
    tracker: FaceTracker
    if t.profile == "seed":
        # the paper's LBP detector, its box mapped to the HOG box dlib's model was trained on
        box_map = LBP_TO_HOG if t.detector == "lbp" and t.landmarks == "dlib" else None
        tracker = DetectEveryFrame(detector, landmarker, box_map)
    elif isinstance(landmarker, MeshLandmarker):
        tracker = MeshTracker(detector, landmarker, t.redetect_every, t.detect_width)
    else:
        tracker = LandmarkTracker(
            detector,
            Supersampled(landmarker, t.landmark_face_px),
            t.redetect_every,
            t.detect_width,
        )
    return Pipeline(tracker, profile, t.landmarks, calibration, stills)
