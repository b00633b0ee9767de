"""A blendshape rig: one triangle mesh, its neutral shape b0 and K targets b_k as deltas
d_k = b_k - b0, and the CPU reference of what the GPU computes:

    f(w) = b0 + sum_k w_k d_k                       (positions)
    n(w) = normalize(n0 + sum_k w_k (n_k - n0))     (normals, n_k from each target's shape)
    then the head rotation R (pitch, yaw, roll) about the rig's pivot.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

# Materials (per-vertex index): shading parameters live in the renderer.
SKIN, LIPS, SCLERA, IRIS, PUPIL, TEETH, MOUTH, HAIR, BROW, TONGUE, LASH = range(11)
MATERIAL_NAMES = (
    "skin",
    "lips",
    "sclera",
    "iris",
    "pupil",
    "teeth",
    "mouth",
    "hair",
    "brow",
    "tongue",
    "lash",
)

DEFAULT_SKIN = (0.80, 0.58, 0.47)


class RigError(ValueError):
    """A rig file or folder that cannot be used (the message says why)."""


@dataclass
class Rig:
    name: str
    positions: np.ndarray  # (N, 3) float32, neutral b0
    faces: np.ndarray  # (M, 3) uint32
    shape_names: list[str]  # K names, ARKit where known
    deltas: np.ndarray  # (K, N, 3) float32, b_k - b0
    # colors, materials, normals, normal_deltas, pivot: None is filled in by __post_init__,
    # so none is None once made (users assert so, for mypy)
    colors: np.ndarray | None = None  # (N, 3) float32, linear RGB
    materials: np.ndarray | None = None  # (N,) float32 material index
    normals: np.ndarray | None = None  # (N, 3), computed when None
    normal_deltas: np.ndarray | None = None  # (K, N, 3), computed when None
    source_names: list[str] = field(default_factory=list)  # names as the file spells them
    unknown_names: list[str] = field(default_factory=list)  # source names with no ARKit name
    pivot: np.ndarray | None = None  # (3,) head rotation centre, default bbox centre
    notes: list[str] = field(default_factory=list)  # what a loader ignored, for the user
    view: tuple[np.ndarray, float] | None = None  # framing: centre, half height
    parts: dict[str, object] = field(default_factory=dict)  # named vertex ranges, if known

    def __post_init__(self) -> None:
        self.positions = np.ascontiguousarray(self.positions, np.float32).reshape(-1, 3)
        n = len(self.positions)
        self.faces = np.ascontiguousarray(self.faces, np.uint32).reshape(-1, 3)
        if len(self.faces) and int(self.faces.max()) >= n:
            raise RigError(f"{self.name}: a face refers to vertex {int(self.faces.max())} of {n}")
        self.deltas = np.ascontiguousarray(self.deltas, np.float32).reshape(-1, n, 3)
        if len(self.deltas) != len(self.shape_names):
            raise RigError(
                f"{self.name}: {len(self.shape_names)} names for {len(self.deltas)} targets"
            )
        if not self.source_names:
            self.source_names = list(self.shape_names)
        if self.colors is None:
            self.colors = np.tile(np.array(DEFAULT_SKIN, np.float32), (n, 1))
        self.colors = np.ascontiguousarray(self.colors, np.float32).reshape(n, 3)
        if self.materials is None:
            self.materials = np.zeros(n, np.float32)
        self.materials = np.ascontiguousarray(self.materials, np.float32).reshape(n)
        if self.normals is None:
            self.normals = vertex_normals(self.positions, self.faces)
        if self.normal_deltas is None:
            self.normal_deltas = (
                np.stack(
                    [
                        vertex_normals(self.positions + d, self.faces) - self.normals
                        for d in self.deltas
                    ]
                )
                if len(self.deltas)
                else np.zeros((0, n, 3), np.float32)
            )
        self.normals = np.ascontiguousarray(self.normals, np.float32)
        self.normal_deltas = np.ascontiguousarray(self.normal_deltas, np.float32)
        if self.pivot is None:
            lo, hi = self.positions.min(0), self.positions.max(0)
            self.pivot = ((lo + hi) / 2).astype(np.float32)

    @property
    def vertex_count(self) -> int:
        return len(self.positions)

    @property
    def index(self) -> dict[str, int]:
        return {name: i for i, name in enumerate(self.shape_names)}

    def weight_vector(self, weights: Mapping[str, float]) -> np.ndarray:
        """(K,) float32 weights in the rig's order; names the rig lacks are ignored."""
        w = np.zeros(len(self.shape_names), np.float32)
        idx = self.index
        for name, value in weights.items():
            i = idx.get(name)
            if i is not None:
                w[i] = value
        return w

    def missing(self, weights: Mapping[str, float]) -> list[str]:
        idx = self.index
        return [n for n in weights if n not in idx]

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.positions.min(0), self.positions.max(0)


def vertex_normals(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (unit length; (0, 0, 1) for unused vertices)."""
    p = np.asarray(positions, np.float64)
    f = np.asarray(faces, np.int64)
    n = np.zeros_like(p)
    if len(f):
        fn = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
        for j in range(3):
            for c in range(3):
                n[:, c] += np.bincount(f[:, j], weights=fn[:, c], minlength=len(p))
    length = np.linalg.norm(n, axis=1, keepdims=True)
    out = np.where(length > 1e-20, n / np.maximum(length, 1e-30), [0.0, 0.0, 1.0])
    return out.astype(np.float32)


def rotation_matrix(pitch: float, yaw: float, roll: float) -> np.ndarray:
    """The head rotation in degrees, with the tracker's signs: pitch > 0 nose up, yaw > 0
    nose toward the image's right (+x), roll > 0 the head appears turned clockwise.
    Rig axes: +x image right, +y up, +z toward the viewer. R = Ry(yaw) Rx(-pitch) Rz(-roll)."""
    p, y, r = (math.radians(v) for v in (pitch, yaw, roll))
    cx, sx = math.cos(-p), math.sin(-p)
    cy, sy = math.cos(y), math.sin(y)
    cz, sz = math.cos(-r), math.sin(-r)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return (ry @ rx @ rz).astype(np.float32)


def evaluate_cpu(
    rig: Rig,
    weights: Mapping[str, float] | np.ndarray,
    rotation: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> tuple[np.ndarray, np.ndarray]:
    """The numpy reference: (positions, normals), both (N, 3) float32, rotated."""
    w = rig.weight_vector(weights) if isinstance(weights, Mapping) else np.asarray(weights)
    w = w.astype(np.float64)
    assert rig.normals is not None and rig.normal_deltas is not None and rig.pivot is not None
    pos = rig.positions.astype(np.float64) + np.tensordot(w, rig.deltas, axes=1)
    nrm = rig.normals.astype(np.float64) + np.tensordot(w, rig.normal_deltas, axes=1)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    rot = rotation_matrix(*rotation).astype(np.float64)
    pivot = rig.pivot.astype(np.float64)
    pos = (pos - pivot) @ rot.T + pivot
    nrm = nrm @ rot.T
    return pos.astype(np.float32), nrm.astype(np.float32)
