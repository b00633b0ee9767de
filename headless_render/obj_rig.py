"""A rig from a folder of Wavefront OBJ files with one topology: neutral.obj plus one file
per target, named after the ARKit name (jawOpen.obj) or the seed's names
(left_brow_raise.obj, jaw_open.obj, ...), as the seed's Mery rig was.

Only `v` and `f` lines matter (polygons are fanned into triangles; texture and normal
indices are ignored); the targets' faces are not read again, their vertex count must match
the neutral's. Materials: `usemtl` with the `Kd` colours of the neutral's .mtl, if any.
"""

from __future__ import annotations

import math
import os
from array import array
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from device.core.arkit import ARKIT_TO_SEED

from .blendshapes import DEFAULT_SKIN, Rig, RigError
from .names import map_names
from .rigfiles import MAX_VALUES, MAX_VERTICES, check_finite, read_regular, resolve_relative

NEUTRAL_NAMES = ("neutral.obj", "Neutral.obj", "base.obj", "Basis.obj")


def read_obj(
    path: Path, faces: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, list[str]]:
    """(positions (N, 3), triangles (M, 3), per-triangle material index or None, material
    names). RigError ("FILE:LINE: what is wrong") for anything it cannot use."""
    verts = array("d")
    tris = array("q")
    tri_mat = array("i")
    mats: list[str] = []
    current = -1
    text = read_regular(path).decode("utf-8", errors="replace")
    for lineno, line in enumerate(text.splitlines(), 1):
        if line.startswith("v "):
            parts = line.split()
            try:
                verts.extend((float(parts[1]), float(parts[2]), float(parts[3])))
            except (IndexError, ValueError):
                raise RigError(f"{path}:{lineno}: bad vertex line {line[:80]!r}") from None
            if len(verts) > 3 * MAX_VERTICES:
                raise RigError(f"{path}:{lineno}: more than {MAX_VERTICES} vertices")
        elif faces and line.startswith("f "):
            _face(path, lineno, line, len(verts) // 3, tris)
            tri_mat.extend([current] * (len(tris) // 3 - len(tri_mat)))
            if len(tris) > MAX_VALUES:
                raise RigError(f"{path}:{lineno}: more than {MAX_VALUES // 3} triangles")
        elif faces and line.startswith("usemtl"):
            name = line.split(maxsplit=1)[1].strip() if len(line.split()) > 1 else ""
            if name not in mats:
                mats.append(name)
            current = mats.index(name)
    with np.errstate(over="ignore"):  # beyond float32 becomes inf, refused just below
        pos = np.frombuffer(verts, np.float64).astype(np.float32).reshape(-1, 3)
    check_finite(str(path), pos, np.zeros((0, len(pos), 3)), [])
    tri = np.frombuffer(tris, np.int64).reshape(-1, 3)
    if faces and len(tri) and (tri.min() < 0 or tri.max() >= len(pos)):
        raise RigError(f"{path}: a face refers to a vertex that does not exist")
    return pos, tri, (np.frombuffer(tri_mat, np.int32).copy() if mats else None), mats


def _face(path: Path, lineno: int, line: str, n: int, tris: array) -> None:
    try:
        idx = [int(tok.split("/")[0]) for tok in line.split()[1:]]
    except ValueError:
        raise RigError(f"{path}:{lineno}: bad face line {line[:80]!r}") from None
    if len(idx) < 3:
        raise RigError(f"{path}:{lineno}: a face needs 3 vertices")
    idx = [i - 1 if i > 0 else n + i for i in idx]
    if min(idx) < 0 or max(idx) >= n:
        raise RigError(f"{path}:{lineno}: a face refers to a vertex that does not exist")
    for k in range(1, len(idx) - 1):
        tris.extend((idx[0], idx[k], idx[k + 1]))


def _mtl_colours(folder: Path, neutral: Path) -> dict[str, tuple[float, float, float]]:
    colours: dict[str, tuple[float, float, float]] = {}
    lines = read_regular(neutral).decode("utf-8", errors="replace").splitlines()
    for line in lines:
        if line.startswith("mtllib") and len(line.split()) > 1:
            mtl = resolve_relative(folder, line.split(maxsplit=1)[1].strip(), f"{neutral}: mtllib")
            if not mtl.exists():
                continue
            name = None
            for m in read_regular(mtl).decode("utf-8", errors="replace").splitlines():
                m = m.strip()
                if m.startswith("newmtl") and len(m.split()) > 1:
                    name = m.split(maxsplit=1)[1].strip()
                elif m.startswith("Kd") and name is not None:
                    try:
                        r, g, b = (float(v) for v in m.split()[1:4])
                    except ValueError:
                        continue
                    if all(math.isfinite(v) and v >= 0 for v in (r, g, b)):
                        colours[name] = (r**2.2, g**2.2, b**2.2)  # sRGB-ish to linear
    return colours


def load_obj_folder(
    folder: str | Path, name_map: Mapping[str, str] | None = None, neutral: str | None = None
) -> Rig:
    folder = Path(folder)
    if neutral is None:
        for cand in NEUTRAL_NAMES:
            if os.path.lexists(folder / cand):  # a FIFO or device here is refused by name
                neutral = cand
                break
    if neutral is None or not os.path.lexists(folder / neutral):
        raise RigError(
            f"{folder}: no neutral.obj (an OBJ rig is a folder with neutral.obj "
            "and one OBJ per target)"
        )
    npath = folder / neutral
    base, tris, tri_mat, mats = read_obj(npath)
    if len(base) == 0 or len(tris) == 0:
        raise RigError(f"{npath}: no vertices or no faces")
    targets = sorted(
        p for p in folder.glob("*.obj") if p.name != neutral and p.name not in NEUTRAL_NAMES
    )
    source = [p.stem for p in targets]
    deltas = []
    if len(targets) * len(base) > MAX_VALUES:
        raise RigError(
            f"{folder}: {len(targets)} targets x {len(base)} vertices: over "
            f"{MAX_VALUES}, too big a rig"
        )
    for p in targets:
        pos, *_ = read_obj(p, faces=False)
        if len(pos) != len(base):
            raise RigError(
                f"{p}: {len(pos)} vertices, but {npath.name} has {len(base)}: "
                "every target must have the neutral's topology"
            )
        deltas.append(pos - base)
    names, unknown = map_names(source, name_map)
    seen: dict[str, str] = {}
    for src, name in zip(source, names, strict=True):
        if name in seen:
            raise RigError(f"{folder}: {seen[name]}.obj and {src}.obj both give {name}")
        seen[name] = src
    colours = np.tile(np.array(DEFAULT_SKIN, np.float32), (len(base), 1))
    notes = []
    if tri_mat is not None:
        table = _mtl_colours(folder, npath)
        for mi, mname in enumerate(mats):
            if mname in table:
                used = np.unique(tris[tri_mat == mi])
                colours[used] = table[mname]
        if not table:
            notes.append("materials named but no .mtl colours found: default skin colour")
    return Rig(
        name=folder.name,
        positions=base,
        faces=tris,
        shape_names=names,
        deltas=np.stack(deltas) if deltas else np.zeros((0, len(base), 3), np.float32),
        colors=colours,
        source_names=source,
        unknown_names=unknown,
        notes=notes,
    )


def save_obj_folder(rig: Rig, folder: str | Path, seed_names: bool = False) -> list[Path]:
    """Write `rig` as neutral.obj plus one OBJ per target (for tests and for editing the
    built-in face in a modelling tool). Returns the files written."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    faces = "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in rig.faces.tolist())
    written = []

    def write(path: Path, pos: np.ndarray, with_faces: bool) -> None:
        lines = "".join(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in pos.tolist())
        path.write_text(f"# {rig.name}\n" + lines + (faces if with_faces else ""))
        written.append(path)

    write(folder / "neutral.obj", rig.positions, True)
    for name, d in zip(rig.shape_names, rig.deltas, strict=True):
        stem = ARKIT_TO_SEED.get(name, name) if seed_names else name
        write(folder / f"{stem}.obj", rig.positions + d, True)
    return written
