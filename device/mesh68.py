"""The 68 iBUG points from a MeshFit: which Face Mesh vertices (and Iris eyelid points) stand
for each, so that everything reading 68 points (the seed profile, calibration files, `facear
track`'s "landmarks") works with the `mesh` backend. docs/mesh-landmarks.md gives the table
and why each choice; `facear bench landmarks` measures it.

Each iBUG point is the mean of one or more mesh vertices. The eyelids' vertices are first
replaced by the Iris model's eyelid contour where it ran (as MediaPipe's own graph refines
them), as it follows closing lids further than the mesh does.
"""

import numpy as np

from .meshfit import MeshFit

# The Iris model's first 16 contour points per eye and the mesh vertices they refine: the
# lower lid from the outer corner to the inner one, then the upper lid (outer to inner,
# without the corners). Eye 0 = the subject's left eye, as in MeshFit.
EYELID_VERTICES = (
    (263, 249, 390, 373, 374, 380, 381, 382, 362, 466, 388, 387, 386, 385, 384, 398),
    (33, 7, 163, 144, 145, 153, 154, 155, 133, 246, 161, 160, 159, 158, 157, 173),
)

# iBUG point -> the mesh vertices whose mean it is (0-based iBUG order; the subject's right
# side is the image's left on a non-mirrored camera).
IBUG_FROM_MESH: tuple[tuple[int, ...], ...] = (
    # 0-16 jaw line, the subject's right ear -> chin (8) -> left ear
    (127,), (234,), (93,), (132,), (58,), (172,), (150,), (176,), (152,),
    (400,), (379,), (397,), (288,), (361,), (323,), (454,), (356,),
    # 17-21 right brow (outer -> inner), 22-26 left brow (inner -> outer)
    (70,), (63,), (105,), (66,), (107,),
    (336,), (296,), (334,), (293,), (300,),
    # 27-30 nose bridge -> tip, 31-35 the nostrils' lower edge (right -> left)
    (168,), (197,), (5,), (4,), (98,), (97,), (2,), (326,), (327,),
    # 36-41 right eye: outer corner, upper lid x2, inner corner, lower lid x2
    (33,), (160,), (158,), (133,), (153,), (144,),
    # 42-47 left eye: inner corner, upper lid x2, outer corner, lower lid x2
    (362,), (385,), (387,), (263,), (373,), (380,),
    # 48-59 outer lips: right corner, upper lip -> left corner, lower lip back
    (61,), (40,), (37,), (0,), (267,), (270,), (291,), (321,), (314,), (17,), (84,), (91,),
    # 60-67 inner lips: right corner, upper -> left corner, lower back
    (78,), (81,), (13,), (311,), (308,), (402,), (14,), (178,),
)  # fmt: skip
assert len(IBUG_FROM_MESH) == 68


def refined_points(fit: MeshFit) -> np.ndarray:
    """The mesh's (468, 2) image points with the eyelid vertices moved to the Iris model's
    eyelid contour, where it ran."""
    xy = np.array(fit.points[:, :2], dtype=np.float32)
    if fit.eyes is not None:
        for eye in (0, 1):
            xy[list(EYELID_VERTICES[eye])] = fit.eyes[eye, :16]
    return xy


def ibug68(fit: MeshFit) -> np.ndarray:
    """(68, 2) float32 iBUG points in image pixels."""
    xy = refined_points(fit)
    return np.array([xy[list(v)].mean(axis=0) for v in IBUG_FROM_MESH], dtype=np.float32)
