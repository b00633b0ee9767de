"""The 68 iBUG points from a MeshFit: which Face Mesh vertices (and Iris eyelid points) stand
for each, so that everything reading 68 points (the seed profile, calibration files, `facear
track`'s "landmarks") works with the `mesh` backend. docs/mesh-landmarks.md gives the table
and why each choice; `facear bench landmarks` measures it.

Each iBUG point is the mean of one or more mesh vertices. The eyelids' vertices are first
replaced by the Iris model's eyelid contour where it ran (as MediaPipe's own graph refines
them), as it follows closing lids further than the mesh does.
"""

import numpy as np

from device.core.meshfit import N_MESH_POINTS, MeshFit

# The Iris model's first 16 contour points per eye and the mesh vertices they refine: the
# lower lid from the outer corner to the inner one, then the upper lid (outer to inner,
# without the corners). Eye 0 = the subject's left eye, as in MeshFit.
EYELID_VERTICES = (
    (263, 249, 390, 373, 374, 380, 381, 382, 362, 466, 388, 387, 386, 385, 384, 398),
    (33, 7, 163, 144, 145, 153, 154, 155, 133, 246, 161, 160, 159, 158, 157, 173),
)

# iBUG point -> the mesh vertices whose mean it is (0-based iBUG order; the subject's right
# side is the image's left on a non-mirrored camera). Anatomical vertices first; where the
# mean of two or three neighbours matched the annotation better on the first 60 development
# faces (after removing each face's shift, so the set's own offset is not learnt), they are
# averaged, each within its own part (an upper-lid point from upper-lid vertices only, a lip
# point from its own lip's contour): docs/mesh-landmarks.md.
IBUG_FROM_MESH: tuple[tuple[int, ...], ...] = (
    # 0-16 jaw line, the subject's right ear -> chin (8) -> left ear: iBUG's is the visible
    # outline, which on the lower jaw lies inside the mesh's face oval (172, 397 fall outside)
    (127,), (234,), (93, 132), (58, 132), (172,), (136,), (149, 150), (176,), (152,),
    (400,), (378, 379), (365,), (397,), (288, 361, 435), (361, 366), (366, 447, 454), (356,),
    # 17-21 right brow (outer -> inner), 22-26 left brow (inner -> outer): the upper edge,
    # the inner ends a little below it
    (70,), (63, 105), (66, 105), (66,), (55, 66, 107),
    (285, 296, 336), (296,), (334,), (293,), (300,),
    # 27-30 nose bridge -> tip, 31-35 the nostrils' lower edge (right -> left)
    (6, 168), (3, 6, 248), (5,), (1, 44, 275), (97, 240), (2, 60, 167), (2, 164), (326,),
    (326, 327),
    # 36-41 right eye: outer corner, upper lid x2, inner corner, lower lid x2 (eyelid vertices
    # are the Iris model's where it ran)
    (33,), (160,), (158,), (173,), (144, 155), (163,),
    # 42-47 left eye: inner corner, upper lid x2, outer corner, lower lid x2
    (398,), (385,), (387,), (263,), (390,), (374, 380),
    # 48-59 outer lips: right corner, upper lip -> left corner, lower lip back
    (61, 146), (37, 185), (0, 40, 267), (0,), (0, 269), (267, 270, 409), (291, 375),
    (321, 405), (314,), (17,), (84,), (181,),
    # 60-67 inner lips: right corner, upper -> left corner, lower back
    (62,), (82,), (13,), (311, 312), (291, 324), (317,), (14,), (87,),
)  # fmt: skip
assert len(IBUG_FROM_MESH) == 68

# iBUG's jaw line is the face's visible outline, which lies outside the mesh's face oval (the
# mesh's outermost ring of vertices): on the development faces the annotated jaw points sat
# 5-12% further from the mesh's centre than the vertices, and dlib's the same way. Each jaw
# point is moved out from the centroid of the mesh's points by this share of its distance:
# the least-squares fit on the first 60 faces, the two sides averaged (a face is symmetric;
# the sides differed by 0.01-0.03), jaw 0..8 (its mirror 16..8 alike).
JAW_SCALE_HALF = (0.08, 0.07, 0.06, 0.07, 0.09, 0.11, 0.11, 0.10, 0.11)
JAW_SCALE = JAW_SCALE_HALF + JAW_SCALE_HALF[-2::-1]


def refined_points(fit: MeshFit) -> np.ndarray:
    """The mesh's (468, 2) image points with the eyelid vertices moved to the Iris model's
    eyelid contour, where it ran."""
    xy = np.array(fit.points[:, :2], dtype=np.float32)
    if fit.eyes is not None:
        xy[_EYELIDS] = fit.eyes[:, :16].reshape(-1, 2)
    return xy


_EYELIDS = np.array(EYELID_VERTICES).ravel()  # both eyes' in one (eye 0's first)


def _averaging() -> np.ndarray:
    """IBUG_FROM_MESH as one (68, 468) matrix: each row averages its point's vertices."""
    m = np.zeros((len(IBUG_FROM_MESH), N_MESH_POINTS), np.float32)
    for row, vertices in enumerate(IBUG_FROM_MESH):
        m[row, list(vertices)] = 1.0 / len(vertices)
    return m


_AVERAGE = _averaging()
_JAW_SCALE = np.asarray(JAW_SCALE, np.float32)[:, None]


def ibug68(fit: MeshFit) -> np.ndarray:
    """(68, 2) float32 iBUG points in image pixels."""
    xy = refined_points(fit)
    points: np.ndarray = _AVERAGE @ xy
    points[:17] += _JAW_SCALE * (points[:17] - xy.mean(axis=0))
    return points
