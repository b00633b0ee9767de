"""Builds the pipeline's parts from a validated config."""

from .calibration import Calibration
from .config import Config
from .detect import make_detector
from .landmarks import make_landmarker
from .pipeline import Pipeline
from .profiles import make_profile
from .tracker import DetectEveryFrame


def build_pipeline(cfg: Config, calibration: Calibration | None = None) -> Pipeline:
    t = cfg["tracking"]
    detector = make_detector(t["detector"], t["lbp_cascade"], t["scale_factor"])
    landmarker = make_landmarker(t["landmarks"], t["dlib_model"], t["lbf_model"])
    profile = make_profile(t["profile"], t["mirror"])
    return Pipeline(DetectEveryFrame(detector, landmarker), profile, t["landmarks"], calibration)
