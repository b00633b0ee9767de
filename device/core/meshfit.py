"""What the `mesh` landmark backend measures on one frame, beside the 68 iBUG points every
profile reads: MediaPipe Face Mesh's 468 points and the Iris model's eye contours and irises.
Pure data; device/mesh.py fits it, device/mesh_features.py (the default profile) reads it.

Eye order everywhere: index 0 is the subject's LEFT eye (the image's right on a
non-mirrored camera, iBUG points 42-47), index 1 the subject's RIGHT eye (36-41), as ARKit's
eyeBlinkLeft is the subject's own left eye.
"""

from dataclasses import dataclass

import numpy as np

N_MESH_POINTS = 468
N_EYE_CONTOUR = 71  # the Iris model's eye-region points (eyelids first, then brow and extras)
N_IRIS = 5  # iris centre, then four points on its rim


@dataclass(frozen=True)
class MeshFit:
    # (468, 3) float32: x, y in input-image pixels; z in the same pixel scale, relative to the
    # face's centre, smaller = nearer the camera (MediaPipe's convention)
    points: np.ndarray
    # (2, 71, 2) float32 image pixels: the Iris model's eye contour per eye, or None when the
    # iris model did not run on this frame
    eyes: np.ndarray | None
    # (2, 5, 2) float32 image pixels: iris centre and rim per eye, or None as `eyes`
    irises: np.ndarray | None
    # the face mesh's face-presence score, 0..1
    score: float
