#!/usr/bin/env python3
"""Derives device/core/mesh_model.py, the canonical face mesh and the typical face's features, from
the `derive` half of the development faces (../shared/devdata/faces, sorted by name, every
other one from the first; the other half is left for reporting): the mesh backend fitted to
each photo as a camera gives it (colour; BlazeFace, then Face Mesh and Iris), a generalised
Procrustes mean by 3-D similarity on mesh_features.RIGID_POINTS, turned upright, made
left-right symmetric and scaled to a face width of 1; then each feature's median over the
photos measured against that mesh, and their mean pitch against it (the head pose's level).
The photos stay in ../shared; only numbers are written.

    .venv/bin/python scripts/derive_mesh_model.py [--faces DIR] [--out device/core/mesh_model.py]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from device.core import mesh_features as mf  # noqa: E402
from device.core.face3d import euler_degrees  # noqa: E402
from device.core.meshfit import MeshFit  # noqa: E402
from device.service.config import load, pipeline_for  # noqa: E402
from device.tracking.sources import as_frame  # noqa: E402
from hw_sim.faces import default_faces_dir, load_faces  # noqa: E402

# Symmetric pairs (subject's right, left) that give the face's left-right axis
AXIS_PAIRS = ((33, 263), (133, 362), (61, 291), (234, 454), (70, 300))
FOREHEAD, CHIN, FACE_SIDES = 10, 152, (234, 454)
# where the generated part of device/core/mesh_model.py starts (its docstring stays)
NEUTRAL_START, MESH_START = "NEUTRAL_FEATURES: dict[str, float] = {", "CANONICAL_MESH = np.array(["


def fit_meshes(folder: Path) -> list[MeshFit]:
    """The mesh fit of each `derive` face (every other one by name, from the first)."""
    cfg = load(None, {"tracking.landmarks": "mesh", "tracking.detector": "blazeface"})
    tracker = pipeline_for(cfg).tracker
    faces = load_faces(folder)[0::2]
    meshes = []
    for i, (name, image, _) in enumerate(faces):
        tracker.reset()
        frame = as_frame(image, 0.0, 0)
        obs = tracker.track(frame.gray, frame.color)
        if obs is None or obs.mesh is None:
            print(f"derive: {name}: no face found, left out", file=sys.stderr)
            continue
        meshes.append(obs.mesh)
        if (i + 1) % 10 == 0:
            print(f"derive: {i + 1}/{len(faces)} faces fitted", file=sys.stderr)
    return meshes


def align(points: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """`points` moved onto `reference` by the similarity that best fits the rigid points."""
    pose = mf.solve_pose(reference, model=points)  # s R points + t ~ reference
    return pose.scale * points @ pose.rotation.T + pose.translation


def upright(mesh: np.ndarray) -> np.ndarray:
    """Turned so the face's left-right axis is x and forehead -> chin is y, centred on the
    rigid points, a face width (234 -> 454) of 1."""
    x = np.mean([mesh[b] - mesh[a] for a, b in AXIS_PAIRS], axis=0)
    x /= np.linalg.norm(x)
    y = mesh[CHIN] - mesh[FOREHEAD]
    y -= x * (y @ x)
    y /= np.linalg.norm(y)
    mesh = mesh @ np.stack([x, y, np.cross(x, y)]).T
    mesh -= mesh[list(mf.RIGID_POINTS)].mean(axis=0)
    return mesh / np.linalg.norm(mesh[FACE_SIDES[1]] - mesh[FACE_SIDES[0]])


def symmetric(mesh: np.ndarray) -> np.ndarray:
    """The mean of the mesh and its mirror image (each vertex paired with a reflected one,
    the pairing that moves them least in all: the mesh's topology is symmetric)."""
    from scipy.optimize import linear_sum_assignment

    mirrored = mesh * np.array([-1.0, 1.0, 1.0])
    cost = ((mesh[:, None, :] - mirrored[None, :, :]) ** 2).sum(axis=2)
    pair = linear_sum_assignment(cost)[1]
    if not (pair[pair] == np.arange(len(mesh))).all():
        raise SystemExit("derive: the mirror pairing of the mean mesh is not one to one")
    return (mesh + mirrored[pair]) / 2


def canonical(meshes: list[np.ndarray], rounds: int = 5) -> np.ndarray:
    reference = upright(meshes[0])
    for _ in range(rounds):
        reference = upright(np.mean([align(m, reference) for m in meshes], axis=0))
    return symmetric(reference)


def level_pitch(fits: list[MeshFit], poses: list[mf.MeshPose], mesh: np.ndarray) -> float:
    """The photos' mean pitch against the canonical mesh (forehead -> chin upright), as the
    head angles are read (mesh_features.head_pose): the pose's "level" is how these people
    face a camera on average, not a line drawn on one face (that line upright read them 5
    degrees nose-down; docs/mesh-features.md)."""
    heads = [mf.head_pose(f.points, p, mesh) for f, p in zip(fits, poses, strict=True)]
    return float(np.mean([euler_degrees(h.rotation)[0] for h in heads]))


def typical_features(fits: list[MeshFit], poses: list[mf.MeshPose]) -> dict[str, float]:
    """Each feature's median over the faces, measured against the canonical mesh: the
    neutral a face is read against before its own rest is known (a still photo)."""
    values = [mf.measure(mf.frontal_face(f, p)) for f, p in zip(fits, poses, strict=True)]
    return dict(zip(mf.FEATURE_NAMES, np.median(values, axis=0).tolist(), strict=True))


def write_module(
    mesh: np.ndarray, neutral: dict[str, float], pitch: float, out: Path, n_faces: int
) -> None:
    head = Path(out).read_text().split(NEUTRAL_START)[0].split(MESH_START)[0]
    names = "\n".join(f'    "{k}": {v:.5f},' for k, v in neutral.items())
    rows = "\n".join("    (" + ", ".join(f"{v:.4f}" for v in r) + ")," for r in mesh)
    out.write_text(
        f"{head}{NEUTRAL_START}\n{names}\n}}\n\nLEVEL_PITCH = {pitch:.2f}\n\n"
        f"{MESH_START}\n{rows}\n])  # fmt: skip\n"
    )
    print(f"derive: wrote {out} from {n_faces} faces", file=sys.stderr)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faces", type=Path, default=default_faces_dir())
    ap.add_argument("--out", type=Path, default=ROOT / "device" / "mesh_model.py")
    args = ap.parse_args()
    if args.faces is None:
        ap.error("no ../shared/devdata/faces beside the repository: give --faces DIR")
    fits = fit_meshes(args.faces)
    mesh = canonical([f.points.astype(np.float64) for f in fits])
    poses = [mf.solve_pose(f.points, mesh) for f in fits]  # each photo against the new mesh
    level = level_pitch(fits, poses, mesh)
    write_module(mesh, typical_features(fits, poses), level, args.out, len(fits))
    return 0


if __name__ == "__main__":
    sys.exit(main())
