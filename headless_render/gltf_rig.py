"""A rig from glTF 2.0 (.gltf with its buffers, or .glb) morph targets.

Avatar tools export ARKit-named blendshapes this way: each mesh's targets are named by
`mesh.extras.targetNames` (or `primitive.extras.targetNames`). Every mesh of the default
scene is merged into one rig with its node transform applied (skinned meshes in their bind
pose); the rig's targets are the union of the names, so a head, eyes and teeth that share
names move together. Names are mapped to ARKit names (headless_render.names); the ones no
mapping knows are kept under their own names and reported. Sparse accessors, strided
buffer views, normalised integer attributes, COLOR_0 and the materials' baseColorFactor are
read; textures are not (notes say so).
"""

from __future__ import annotations

import base64
import json
import struct
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .names import map_names
from .rig import Rig, RigError, vertex_normals

_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16,
              5125: np.uint32, 5126: np.float32}  # fmt: skip
_NORM_DIV = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_GLB_MAGIC, _CHUNK_JSON, _CHUNK_BIN = 0x46546C67, 0x4E4F534A, 0x004E4942


class _Doc:
    def __init__(self, path: Path) -> None:
        self.path = path
        self.bin: bytes | None = None
        try:
            raw = path.read_bytes()
        except OSError as e:
            raise RigError(f"{path}: cannot read ({e.strerror})") from None
        if raw[:4] == b"glTF":
            self.json = self._glb(raw)
        else:
            try:
                self.json = json.loads(raw.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as e:
                raise RigError(f"{path}: not glTF JSON ({e})") from None
        version = str(self.json.get("asset", {}).get("version", ""))
        if not version.startswith("2"):
            raise RigError(f"{path}: glTF version {version or '?'}; only 2.0 is read")
        self._buffers: dict[int, bytes] = {}

    def _glb(self, raw: bytes) -> dict[str, Any]:
        if len(raw) < 20:
            raise RigError(f"{self.path}: truncated GLB")
        magic, version, length = struct.unpack_from("<III", raw, 0)
        if magic != _GLB_MAGIC or version != 2:
            raise RigError(f"{self.path}: GLB version {version}; only 2 is read")
        off, doc = 12, None
        while off + 8 <= min(length, len(raw)):
            clen, ctype = struct.unpack_from("<II", raw, off)
            data = raw[off + 8 : off + 8 + clen]
            if len(data) < clen:
                raise RigError(f"{self.path}: truncated GLB chunk")
            if ctype == _CHUNK_JSON and doc is None:
                doc = json.loads(data.decode("utf-8"))
            elif ctype == _CHUNK_BIN and self.bin is None:
                self.bin = data
            off += 8 + clen
        if doc is None:
            raise RigError(f"{self.path}: GLB without a JSON chunk")
        return doc

    def buffer(self, index: int) -> bytes:
        if index in self._buffers:
            return self._buffers[index]
        buf = self.json["buffers"][index]
        uri = buf.get("uri")
        if uri is None:
            if self.bin is None:
                raise RigError(f"{self.path}: buffer {index} has no data")
            data = self.bin
        elif uri.startswith("data:"):
            data = base64.b64decode(uri.split(",", 1)[1])
        else:
            from urllib.parse import unquote  # noqa: PLC0415

            p = self.path.parent / unquote(uri)
            try:
                data = p.read_bytes()
            except OSError as e:
                raise RigError(f"{self.path}: buffer {p.name}: {e.strerror}") from None
        self._buffers[index] = data
        return data

    def _view(self, view_index: int, offset: int, count: int, ctype: int, width: int) -> np.ndarray:
        view = self.json["bufferViews"][view_index]
        data = self.buffer(view["buffer"])
        dtype = np.dtype(_COMPONENT[ctype]).newbyteorder("<")
        elem = dtype.itemsize * width
        stride = view.get("byteStride") or elem
        start = view.get("byteOffset", 0) + offset
        if count == 0:
            return np.zeros((0, width), dtype)
        end = start + stride * (count - 1) + elem
        if end > len(data):
            raise RigError(f"{self.path}: an accessor runs past its buffer")
        if stride == elem:
            arr = np.frombuffer(data, dtype, count * width, start).reshape(count, width)
        else:
            rows = np.lib.stride_tricks.as_strided(
                np.frombuffer(data, np.uint8, end - start, start), (count, elem), (stride, 1)
            )
            arr = np.ascontiguousarray(rows).view(dtype).reshape(count, width)
        return arr

    def accessor(self, index: int) -> np.ndarray:
        acc = self.json["accessors"][index]
        ctype, width, count = acc["componentType"], _WIDTH[acc["type"]], acc["count"]
        if "bufferView" in acc:
            arr = self._view(acc["bufferView"], acc.get("byteOffset", 0), count, ctype, width)
            arr = arr.astype(np.float64)
        else:
            arr = np.zeros((count, width))
        sparse = acc.get("sparse")
        if sparse:
            n = sparse["count"]
            si, sv = sparse["indices"], sparse["values"]
            idx = self._view(si["bufferView"], si.get("byteOffset", 0), n, si["componentType"], 1)[
                :, 0
            ].astype(np.int64)
            vals = self._view(sv["bufferView"], sv.get("byteOffset", 0), n, ctype, width)
            arr = arr.copy()
            arr[idx] = vals.astype(np.float64)
        if acc.get("normalized") and ctype in _NORM_DIV:
            arr = np.maximum(arr / _NORM_DIV[ctype], -1.0)
        return arr


def _node_matrix(node: dict[str, Any]) -> np.ndarray:
    if "matrix" in node:
        return np.array(node["matrix"], np.float64).reshape(4, 4).T
    t = np.array(node.get("translation", [0, 0, 0]), np.float64)
    x, y, z, w = node.get("rotation", [0, 0, 0, 1])
    s = np.array(node.get("scale", [1, 1, 1]), np.float64)
    r = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip
    m = np.eye(4)
    m[:3, :3] = r * s[None, :]
    m[:3, 3] = t
    return m


def _world_matrices(doc: dict[str, Any]) -> dict[int, np.ndarray]:
    nodes = doc.get("nodes", [])
    world: dict[int, np.ndarray] = {}

    def visit(i: int, parent: np.ndarray, depth: int) -> None:
        if i in world or depth > 256:
            return
        world[i] = parent @ _node_matrix(nodes[i])
        for c in nodes[i].get("children", []):
            visit(c, world[i], depth + 1)

    scenes = doc.get("scenes")
    if scenes:
        roots = scenes[doc.get("scene", 0)].get("nodes", [])
    else:
        children = {c for n in nodes for c in n.get("children", [])}
        roots = [i for i in range(len(nodes)) if i not in children]
    for r in roots:
        visit(r, np.eye(4), 0)
    return world


def _skin_matrices(
    d: _Doc, node: dict[str, Any], world: dict[int, np.ndarray]
) -> np.ndarray | None:
    skin = d.json["skins"][node["skin"]]
    joints = skin["joints"]
    if "inverseBindMatrices" in skin:
        ibm = d.accessor(skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    else:
        ibm = np.tile(np.eye(4), (len(joints), 1, 1))
    return np.stack([world.get(j, np.eye(4)) @ ibm[k] for k, j in enumerate(joints)])


def _triangles(prim: dict[str, Any], indices: np.ndarray | None, count: int) -> np.ndarray:
    mode = prim.get("mode", 4)
    idx = np.arange(count) if indices is None else indices.astype(np.int64)
    if mode == 4:
        return idx[: len(idx) // 3 * 3].reshape(-1, 3)
    if mode == 5:  # strip
        t = np.stack([idx[:-2], idx[1:-1], idx[2:]], 1)
        t[1::2] = t[1::2][:, [1, 0, 2]]
        return t
    if mode == 6:  # fan
        return np.stack([np.full(len(idx) - 2, idx[0]), idx[1:-1], idx[2:]], 1)
    return np.zeros((0, 3), np.int64)


def load_gltf(path: str | Path, name_map: Mapping[str, str] | None = None) -> Rig:
    path = Path(path)
    d = _Doc(path)
    doc = d.json
    world = _world_matrices(doc)
    meshes = doc.get("meshes", [])
    if not meshes:
        raise RigError(f"{path}: no meshes")
    instances = [
        (world[i], n) for i, n in enumerate(doc.get("nodes", [])) if "mesh" in n and i in world
    ]
    if not instances:  # meshes not placed in a scene: take each once
        instances = [(np.eye(4), {"mesh": i}) for i in range(len(meshes))]
    notes: list[str] = []
    pos_l, nrm_l, col_l, tri_l = [], [], [], []
    per_target: list[tuple[int, int, np.ndarray, np.ndarray | None]] = []  # name idx, offset
    source_order: list[str] = []
    have_normals = True
    n_total = 0
    materials = doc.get("materials", [])
    for m, node in instances:
        mesh = meshes[node["mesh"]]
        names = (mesh.get("extras") or {}).get("targetNames")
        for prim in mesh.get("primitives", []):
            attrs = prim.get("attributes", {})
            if "POSITION" not in attrs:
                continue
            p = d.accessor(attrs["POSITION"])[:, :3]
            count = len(p)
            ind = d.accessor(prim["indices"])[:, 0] if "indices" in prim else None
            tri = _triangles(prim, ind, count)
            if len(tri) == 0:
                notes.append(
                    f"mesh {mesh.get('name', node['mesh'])}: primitive mode "
                    f"{prim.get('mode')} is not triangles, skipped"
                )
                continue
            if "skin" in node and "JOINTS_0" in attrs and "WEIGHTS_0" in attrs:
                mats = _skin_matrices(d, node, world)
                joints = d.accessor(attrs["JOINTS_0"]).astype(np.int64)
                weights = d.accessor(attrs["WEIGHTS_0"])
                vm = np.einsum("vj,vjab->vab", weights, mats[joints])
            else:
                vm = np.broadcast_to(m, (count, 4, 4))
            lin = vm[:, :3, :3]
            pw = np.einsum("vab,vb->va", lin, p) + vm[:, :3, 3]
            inv_t = np.linalg.inv(lin).transpose(0, 2, 1) if count else lin
            if "NORMAL" in attrs:
                nn = np.einsum("vab,vb->va", inv_t, d.accessor(attrs["NORMAL"])[:, :3])
                nn /= np.maximum(np.linalg.norm(nn, axis=1, keepdims=True), 1e-12)
            else:
                have_normals = False
                nn = np.zeros_like(pw)
            colour = np.ones((count, 3))
            if "material" in prim and prim["material"] < len(materials):
                pbr = materials[prim["material"]].get("pbrMetallicRoughness", {})
                colour *= np.array(pbr.get("baseColorFactor", [1, 1, 1, 1])[:3])
                if "baseColorTexture" in pbr:
                    notes.append("textures are not applied (base colour factor only)")
            if "COLOR_0" in attrs:
                colour *= d.accessor(attrs["COLOR_0"])[:, :3]
            pos_l.append(pw)
            nrm_l.append(nn)
            col_l.append(colour)
            tri_l.append(tri + n_total)
            pnames = names or (prim.get("extras") or {}).get("targetNames")
            for ti, target in enumerate(prim.get("targets", [])):
                tname = pnames[ti] if pnames and ti < len(pnames) else f"target{ti}"
                if tname not in source_order:
                    source_order.append(tname)
                dp = (
                    d.accessor(target["POSITION"])[:, :3]
                    if "POSITION" in target
                    else (np.zeros_like(p))
                )
                dn = d.accessor(target["NORMAL"])[:, :3] if "NORMAL" in target else None
                dpw = np.einsum("vab,vb->va", lin, dp)
                dnw = np.einsum("vab,vb->va", inv_t, dn) if dn is not None else None
                per_target.append((source_order.index(tname), n_total, dpw, dnw))
            n_total += count
    if n_total == 0:
        raise RigError(f"{path}: no triangle meshes with positions")
    positions = np.concatenate(pos_l)
    faces = np.concatenate(tri_l)
    k = len(source_order)
    deltas = np.zeros((k, n_total, 3))
    ndeltas = np.zeros((k, n_total, 3))
    have_target_normals = all(dn is not None for *_, dn in per_target)
    for ti, off, dp, dn in per_target:
        deltas[ti, off : off + len(dp)] = dp
        if dn is not None:
            ndeltas[ti, off : off + len(dn)] = dn
    normals = np.concatenate(nrm_l) if have_normals else None
    if normals is not None and not have_target_normals:
        geo0 = vertex_normals(positions, faces)
        ndeltas = np.stack([vertex_normals(positions + dd, faces) - geo0 for dd in deltas]) \
            if k else ndeltas  # fmt: skip
    mapped, unknown = map_names(source_order, name_map)
    dupes = {n for n in mapped if mapped.count(n) > 1}
    if dupes:
        raise RigError(
            f"{path}: several targets map to {', '.join(sorted(dupes))}; fix the name mapping"
        )
    if any(n.startswith("target") for n in source_order) and not any(
        (m_.get("extras") or {}).get("targetNames") for m_ in meshes
    ):
        notes.append("no targetNames in the mesh extras: targets are named target0, ...")
    return Rig(
        name=path.stem,
        positions=positions.astype(np.float32),
        faces=faces.astype(np.uint32),
        shape_names=mapped,
        deltas=deltas.astype(np.float32),
        colors=np.concatenate(col_l).astype(np.float32),
        normals=None if normals is None else normals.astype(np.float32),
        normal_deltas=None if normals is None or not k else ndeltas.astype(np.float32),
        source_names=list(source_order),
        unknown_names=unknown,
        notes=sorted(set(notes)),
    )


# -- writing (tests, and exporting the built-in face) -----------------------------------------


def save_glb(
    rig: Rig, path: str | Path, sparse: bool = False, names: list[str] | None = None
) -> None:
    """Write `rig` as a GLB with one mesh: its targets as morph targets named in
    mesh.extras.targetNames (`names` overrides the rig's). `sparse` stores each target as a
    sparse accessor of its non-zero vertices."""
    blob = bytearray()
    views: list[dict[str, Any]] = []
    accessors: list[dict[str, Any]] = []

    def add_view(data: bytes, target: int | None = None) -> int:
        while len(blob) % 4:
            blob.append(0)
        view: dict[str, Any] = {"buffer": 0, "byteOffset": len(blob), "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        blob.extend(data)
        views.append(view)
        return len(views) - 1

    def add_acc(
        arr: np.ndarray, ctype: int, kind: str, minmax: bool = False, target: int | None = 34962
    ) -> int:
        arr = np.ascontiguousarray(arr)
        acc: dict[str, Any] = {
            "bufferView": add_view(arr.tobytes(), target),
            "componentType": ctype,
            "count": len(arr),
            "type": kind,
        }
        if minmax:
            acc["min"] = arr.min(0).tolist()
            acc["max"] = arr.max(0).tolist()
        accessors.append(acc)
        return len(accessors) - 1

    n = rig.vertex_count
    pos = rig.positions.astype(np.float32)
    attrs = {
        "POSITION": add_acc(pos, 5126, "VEC3", minmax=True),
        "NORMAL": add_acc(rig.normals.astype(np.float32), 5126, "VEC3"),
        "COLOR_0": add_acc(np.clip(rig.colors, 0, 1).astype(np.float32), 5126, "VEC3"),
    }
    indices = add_acc(rig.faces.astype(np.uint32).ravel(), 5125, "SCALAR", target=34963)
    targets = []
    for d, dn in zip(rig.deltas, rig.normal_deltas, strict=True):
        d = d.astype(np.float32)
        if sparse:
            nz = np.flatnonzero(np.any(d != 0, axis=1) | np.any(dn != 0, axis=1)).astype(np.uint32)
            entry = {}
            for key, arr in (("POSITION", d), ("NORMAL", dn.astype(np.float32))):
                acc = {
                    "componentType": 5126,
                    "count": n,
                    "type": "VEC3",
                    "sparse": {
                        "count": int(len(nz)),
                        "indices": {"bufferView": add_view(nz.tobytes()), "componentType": 5125},
                        "values": {"bufferView": add_view(np.ascontiguousarray(arr[nz]).tobytes())},
                    },
                }
                if key == "POSITION":
                    acc["min"] = d.min(0).tolist()
                    acc["max"] = d.max(0).tolist()
                if len(nz) == 0:
                    del acc["sparse"]
                    acc["bufferView"] = add_view(np.zeros((n, 3), np.float32).tobytes())
                accessors.append(acc)
                entry[key] = len(accessors) - 1
            targets.append(entry)
        else:
            targets.append(
                {
                    "POSITION": add_acc(d, 5126, "VEC3", minmax=True),
                    "NORMAL": add_acc(dn.astype(np.float32), 5126, "VEC3"),
                }
            )
    doc = {
        "asset": {"version": "2.0", "generator": "facear headless_render"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": rig.name}],
        "meshes": [
            {
                "name": rig.name,
                "primitives": [
                    {"attributes": attrs, "indices": indices, "mode": 4, "targets": targets}
                ],
                "weights": [0.0] * len(targets),
                "extras": {"targetNames": list(names or rig.shape_names)},
            }
        ],
        "buffers": [{"byteLength": len(blob)}],
        "bufferViews": views,
        "accessors": accessors,
    }
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    while len(blob) % 4:
        blob.append(0)
    total = 12 + 8 + len(js) + 8 + len(blob)
    out = struct.pack("<III", _GLB_MAGIC, 2, total)
    out += struct.pack("<II", len(js), _CHUNK_JSON) + js
    out += struct.pack("<II", len(blob), _CHUNK_BIN) + bytes(blob)
    Path(path).write_bytes(out)
