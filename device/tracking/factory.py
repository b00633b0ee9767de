"""Builds the pipeline's parts from a validated config."""

from device.config import Config
from device.core.calibration import Calibration
from device.core.profiles import make_profile
from device.tracking.detect import LBP_TO_HOG, make_detector
from device.tracking.landmarks import MeshLandmarker, Supersampled, make_landmarker
from device.tracking.pipeline import Pipeline
from device.tracking.tracker import DetectEveryFrame, FaceTracker, LandmarkTracker, MeshTracker


def build_pipeline(
    cfg: Config, calibration: Calibration | None = None, stills: bool = False
) -> Pipeline:
    """The pipeline `cfg` describes; `stills`: its frames are unrelated photos (Pipeline)."""
    t = cfg["tracking"]
    detector = make_detector(t["detector"], t["lbp_cascade"], t["scale_factor"],
                             t["blazeface_range"], t["mesh_models"])  # fmt: skip
    landmarker = make_landmarker(t["landmarks"], t["dlib_model"], t["lbf_model"],
                                 t["mesh_models"])  # fmt: skip
    c = cfg["calibration"]
    settings = {
        "smoothing": t["smoothing"],
        "min_cutoff": t["one_euro_min_cutoff"],
        "beta": t["one_euro_beta"],
        "d_cutoff": t["one_euro_d_cutoff"],
        "pose_min_cutoff": t["pose_min_cutoff"],
        "pose_beta": t["pose_beta"],
        "horizontal_fov": cfg["camera"]["horizontal_fov"] or None,
        "neutral_samples": c["neutral_samples"],
        "percentile": c["percentile"],
    }
    profile = make_profile(t["profile"], t["mirror"], settings, t["landmarks"])
    tracker: FaceTracker
    if t["profile"] == "seed":
        # the paper's LBP detector, its box mapped to the HOG box dlib's model was trained on
        box_map = LBP_TO_HOG if t["detector"] == "lbp" and t["landmarks"] == "dlib" else None
        tracker = DetectEveryFrame(detector, landmarker, box_map)
    elif isinstance(landmarker, MeshLandmarker):
        tracker = MeshTracker(detector, landmarker, t["redetect_every"], t["detect_width"])
    else:
        tracker = LandmarkTracker(detector, Supersampled(landmarker, t["landmark_face_px"]),
                                  t["redetect_every"], t["detect_width"])  # fmt: skip
    return Pipeline(tracker, profile, t["landmarks"], calibration, stills)
