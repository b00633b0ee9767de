"""Load a rig: the built-in face, a folder of OBJ files or a .gltf/.glb file (the rig
itself and its CPU reference are in blendshapes)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from .blendshapes import Rig, RigError
from .gltf_rig import load_gltf
from .obj_rig import load_obj_folder
from .procedural import builtin_face

BUILTIN = "builtin"


def load_rig(spec: str | Path | None = None, name_map: Mapping[str, str] | None = None) -> Rig:
    """A rig from "builtin" (or None), a folder of OBJ files, or a .gltf/.glb file."""
    if spec is None or str(spec) in (BUILTIN, ""):
        return builtin_face()
    path = Path(spec)
    if not path.exists():
        raise RigError(
            f"{path}: no such file or folder (expected 'builtin', a folder of OBJ "
            "files or a .gltf/.glb file)"
        )
    if path.is_dir():
        return load_obj_folder(path, name_map)
    if path.suffix.lower() in (".gltf", ".glb"):
        return load_gltf(path, name_map)
    if path.suffix.lower() == ".obj":
        return load_obj_folder(path.parent, name_map, neutral=path.name)
    raise RigError(f"{path}: not a rig (expected a folder of OBJ files or a .gltf/.glb file)")
