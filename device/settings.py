"""The config sections of the tracking pipeline. Outputs, rendering and the service declare
theirs in their own modules and are imported from here so the config knows every key."""

from .config import Key, section
from .detect import DETECTORS
from .landmarks import LANDMARKERS
from .profiles import PROFILES
from . import http_server as _http_settings  # noqa: F401  ([http])
from .outputs.sinks import settings as _render_settings  # noqa: F401  ([render])

section(
    "tracking",
    "Face detection, landmarks and the profile that turns them into weights.",
    (
        Key("profile", "default", "seed = the paper's algorithm exactly", choices=PROFILES),
        Key("detector", "lbp", "face detector (lbp is the seed's choice)", choices=DETECTORS),
        Key("landmarks", "dlib", "68-point landmark backend", choices=LANDMARKERS),
        Key("mirror", False, "true for a selfie-style mirrored camera (swaps Left/Right names)"),
        Key("scale_factor", 1.2, "cascade detector scale step", minimum=1.01, maximum=2.0),
        Key("dlib_model", None, "shape_predictor_68_face_landmarks.dat (default: the one\n"
            "face-recognition-models or Debian's libdlib-data ships)", optional=True),
        Key("lbf_model", None, "lbfmodel.yaml for --landmarks lbf (no registry ships one)",
            optional=True),
        Key("lbp_cascade", None, "LBP cascade XML (default: Debian opencv-data's frontal face)",
            optional=True),
    ),
)  # fmt: skip

section(
    "calibration",
    "Per-person calibration.",
    (Key("samples", 500, "smoothed samples in a calibration take (the seed uses 500)",
         minimum=1, maximum=100000),),
)  # fmt: skip
