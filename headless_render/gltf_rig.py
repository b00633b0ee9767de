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

import json
import struct
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .blendshapes import Rig, RigError, vertex_normals
from .names import map_names
from .rigfiles import (
    MAX_JSON,
    MAX_VALUES,
    MAX_VERTICES,
    check_finite,
    decode_data_uri,
    file_size,
    finite_number,
    read_regular,
    resolve_relative,
)

_COMPONENT = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
_NORM_DIV = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_GLB_MAGIC, _CHUNK_JSON, _CHUNK_BIN = 0x46546C67, 0x4E4F534A, 0x004E4942


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


class _Doc:
    """The glTF JSON and its buffers, with every index, count and size checked before it
    is used: a malformed file is a RigError naming what is wrong, never a traceback."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.bin: bytes | None = None
        raw = read_regular(path)
        if raw[:4] == b"glTF":
            doc = self._glb(raw)
        else:
            if len(raw) > MAX_JSON:
                raise RigError(f"{path}: {len(raw)} bytes of glTF JSON; at most {MAX_JSON}")
            doc = self._json(raw, "not glTF JSON")
        if not isinstance(doc, dict):
            raise RigError(f"{path}: not glTF JSON (the top level must be an object)")
        self.json = doc
        asset = doc.get("asset")
        version = str(asset.get("version", "")) if isinstance(asset, dict) else ""
        if not version.startswith("2"):
            raise RigError(f"{path}: glTF version {version or '?'}; only 2.0 is read")
        self._buffers: dict[int, bytes] = {}

    def _json(self, raw: bytes, what: str) -> Any:
        try:
            return json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise RigError(f"{self.path}: {what} ({e})") from None
        except RecursionError:
            raise RigError(f"{self.path}: {what} (nested too deeply)") from None

    def _glb(self, raw: bytes) -> Any:
        if len(raw) < 20:
            raise RigError(f"{self.path}: truncated GLB ({len(raw)} bytes)")
        magic, version, length = struct.unpack_from("<III", raw, 0)
        if magic != _GLB_MAGIC or version != 2:
            raise RigError(f"{self.path}: GLB version {version}; only 2 is read")
        if length > len(raw):
            raise RigError(
                f"{self.path}: truncated GLB (its header says {length} bytes, the "
                f"file has {len(raw)})"
            )
        off, doc = 12, None
        while off + 8 <= length:
            clen, ctype = struct.unpack_from("<II", raw, off)
            if off + 8 + clen > length:
                raise RigError(
                    f"{self.path}: truncated GLB chunk at byte {off} ({clen} bytes declared)"
                )
            data = raw[off + 8 : off + 8 + clen]
            if off == 12 and ctype != _CHUNK_JSON:
                raise RigError(f"{self.path}: GLB whose first chunk is not JSON")
            if ctype == _CHUNK_JSON and doc is None:
                if clen > MAX_JSON:
                    raise RigError(
                        f"{self.path}: a GLB JSON chunk of {clen} bytes; at most {MAX_JSON}"
                    )
                doc = self._json(data, "bad GLB JSON chunk")
            elif ctype == _CHUNK_BIN and self.bin is None:
                self.bin = data
            off += 8 + clen
        if doc is None:
            raise RigError(f"{self.path}: GLB without a JSON chunk")
        return doc

    # -- checked access -------------------------------------------------------------------
    def item(self, kind: str, index: Any, where: str) -> dict[str, Any]:
        """self.json[kind][index], an object, or RigError naming the reference."""
        found = self.json.get(kind)
        items = found if isinstance(found, list) else []
        n = len(items)
        if not _is_int(index) or not 0 <= index < n:
            raise RigError(
                f"{self.path}: {where} refers to {kind}[{index!r}], which does not "
                f"exist (the file has {n})"
            )
        entry = items[index]
        if not isinstance(entry, dict):
            raise RigError(f"{self.path}: {kind}[{index}] is not an object")
        return entry

    def integer(
        self,
        obj: dict[str, Any],
        key: str,
        where: str,
        default: int | None = None,
        maximum: int | None = None,
    ) -> int:
        v = obj.get(key, default)
        if v is None:
            raise RigError(f"{self.path}: {where}.{key} is missing")
        if not _is_int(v) or v < 0 or (maximum is not None and v > maximum):
            top = f" and at most {maximum}" if maximum is not None else ""
            raise RigError(f"{self.path}: {where}.{key} = {v!r}: expected an integer >= 0{top}")
        return v

    def buffer(self, index: int, where: str) -> bytes:
        if index in self._buffers:
            return self._buffers[index]
        buf = self.item("buffers", index, where)
        name = f"buffers[{index}]"
        declared = self.integer(buf, "byteLength", name)
        uri = buf.get("uri")
        if uri is None:
            if self.bin is None:
                raise RigError(f"{self.path}: {name} has no data (no uri and no GLB BIN chunk)")
            data = self.bin
        elif not isinstance(uri, str):
            raise RigError(f"{self.path}: {name}.uri is not a string")
        elif uri.startswith("data:"):
            data = decode_data_uri(uri, f"{self.path}: {name}")
        else:
            file = resolve_relative(self.path.parent, uri, f"{self.path}: {name}")
            size = file_size(file, f"{self.path}: {name}")
            if size < declared:
                raise RigError(
                    f"{self.path}: {name} declares {declared} bytes, but {file.name} has {size}"
                )
            data = read_regular(file, what=f"{self.path}: {name}")
        if len(data) < declared:
            raise RigError(f"{self.path}: {name} declares {declared} bytes, but has {len(data)}")
        self._buffers[index] = data
        return data

    def _view(
        self, view_index: Any, offset: int, count: int, ctype: int, width: int, where: str
    ) -> np.ndarray:
        view = self.item("bufferViews", view_index, where)
        vname = f"bufferViews[{view_index}]"
        data = self.buffer(self.integer(view, "buffer", vname), vname)
        view_start = self.integer(view, "byteOffset", vname, 0)
        view_len = self.integer(view, "byteLength", vname)
        if view_start + view_len > len(data):
            raise RigError(f"{self.path}: {vname} runs past the end of its buffer")
        dtype = np.dtype(_COMPONENT[ctype]).newbyteorder("<")
        elem = dtype.itemsize * width
        stride = self.integer(view, "byteStride", vname, 0, maximum=252) or elem
        if stride < elem:
            raise RigError(
                f"{self.path}: {vname}.byteStride = {stride} is less than the "
                f"{elem} bytes of one element ({where})"
            )
        if count == 0:
            return np.zeros((0, width), dtype)
        start = view_start + offset
        end = start + stride * (count - 1) + elem
        if end > view_start + view_len:
            raise RigError(
                f"{self.path}: {where} runs past the end of {vname} ({count} "
                f"elements of {elem} bytes)"
            )
        if stride == elem:
            return np.frombuffer(data, dtype, count * width, start).reshape(count, width)
        rows = np.lib.stride_tricks.as_strided(
            np.frombuffer(data, np.uint8, end - start, start), (count, elem), (stride, 1)
        )
        return np.ascontiguousarray(rows).view(dtype).reshape(count, width)

    def accessor(self, index: Any, where: str, kind: str | None = None) -> np.ndarray:
        acc = self.item("accessors", index, where)
        name = f"accessors[{index}]"
        ctype = acc.get("componentType")
        if ctype not in _COMPONENT:
            raise RigError(
                f"{self.path}: {name}.componentType = {ctype!r}: expected one of "
                f"{', '.join(map(str, _COMPONENT))}"
            )
        akind = acc.get("type")
        if akind not in _WIDTH:
            raise RigError(
                f"{self.path}: {name}.type = {akind!r}: expected one of {', '.join(_WIDTH)}"
            )
        if kind is not None and akind != kind:
            raise RigError(f"{self.path}: {where} must be a {kind} accessor, {name} is {akind}")
        width = _WIDTH[akind]
        count = self.integer(acc, "count", name, maximum=MAX_VALUES // width)
        if "bufferView" in acc:
            offset = self.integer(acc, "byteOffset", name, 0)
            arr = self._view(acc["bufferView"], offset, count, ctype, width, name)
            arr = arr.astype(np.float64)
        else:
            arr = np.zeros((count, width))
        sparse = acc.get("sparse")
        if sparse:
            arr = self._sparse(arr, sparse, name, ctype, width)
        if acc.get("normalized") and ctype in _NORM_DIV:
            arr = np.maximum(arr / _NORM_DIV[ctype], -1.0)
        return arr

    def _sparse(
        self, arr: np.ndarray, sparse: Any, name: str, ctype: int, width: int
    ) -> np.ndarray:
        where = f"{name}.sparse"
        if not isinstance(sparse, dict):
            raise RigError(f"{self.path}: {where} is not an object")
        n = self.integer(sparse, "count", where, maximum=len(arr))
        si, sv = sparse.get("indices"), sparse.get("values")
        if not isinstance(si, dict) or not isinstance(sv, dict):
            raise RigError(f"{self.path}: {where} needs indices and values objects")
        ictype = si.get("componentType")
        if ictype not in (5121, 5123, 5125):
            raise RigError(
                f"{self.path}: {where}.indices.componentType = {ictype!r}: "
                "expected 5121, 5123 or 5125"
            )
        idx = self._view(
            si.get("bufferView"),
            self.integer(si, "byteOffset", where, 0),
            n,
            ictype,
            1,
            f"{where}.indices",
        )[:, 0].astype(np.int64)
        if n and idx.max() >= len(arr):
            raise RigError(f"{self.path}: {where} changes element {int(idx.max())} of {len(arr)}")
        vals = self._view(
            sv.get("bufferView"),
            self.integer(sv, "byteOffset", where, 0),
            n,
            ctype,
            width,
            f"{where}.values",
        )
        arr = arr.copy()
        arr[idx] = vals.astype(np.float64)
        return arr


def _numbers(
    d: _Doc, node: dict[str, Any], key: str, n: int, default: list[float], where: str
) -> list[float]:
    v = node.get(key, default)
    if not isinstance(v, list) or len(v) != n or not all(finite_number(x) for x in v):
        raise RigError(f"{d.path}: {where}.{key} must be {n} finite numbers")
    return v


def _node_matrix(d: _Doc, node: dict[str, Any], where: str) -> np.ndarray:
    if "matrix" in node:
        return np.array(_numbers(d, node, "matrix", 16, [], where), np.float64).reshape(4, 4).T
    t = np.array(_numbers(d, node, "translation", 3, [0, 0, 0], where), np.float64)
    x, y, z, w = _numbers(d, node, "rotation", 4, [0, 0, 0, 1], where)
    s = np.array(_numbers(d, node, "scale", 3, [1, 1, 1], where), np.float64)
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    m = np.eye(4)
    m[:3, :3] = r * s[None, :]
    m[:3, 3] = t
    return m


def _children(d: _Doc, node: dict[str, Any], where: str) -> list[int]:
    kids = node.get("children", [])
    if not isinstance(kids, list):
        raise RigError(f"{d.path}: {where}.children is not a list")
    for c in kids:
        d.item("nodes", c, f"{where}.children")
    return kids


def _world_matrices(d: _Doc) -> dict[int, np.ndarray]:
    doc = d.json
    nodes = doc.get("nodes", [])
    if not isinstance(nodes, list):
        raise RigError(f"{d.path}: nodes is not a list")
    world: dict[int, np.ndarray] = {}
    # depth first without recursion: (node, parent matrix); a node is placed once
    scenes = doc.get("scenes")
    if scenes:
        scene = d.item("scenes", doc.get("scene", 0), "scene")
        roots = scene.get("nodes", [])
        if not isinstance(roots, list):
            raise RigError(f"{d.path}: scenes[{doc.get('scene', 0)}].nodes is not a list")
    else:
        kids = {
            c
            for i, n in enumerate(nodes)
            for c in _children(d, d.item("nodes", i, "nodes"), f"nodes[{i}]")
        }
        roots = [i for i in range(len(nodes)) if i not in kids]
    stack = [(r, np.eye(4)) for r in reversed(roots)]
    while stack:
        i, parent = stack.pop()
        node = d.item("nodes", i, "a scene")
        if i in world:
            continue
        world[i] = parent @ _node_matrix(d, node, f"nodes[{i}]")
        stack += [(c, world[i]) for c in reversed(_children(d, node, f"nodes[{i}]"))]
    return world


def _skin_matrices(
    d: _Doc, node: dict[str, Any], world: dict[int, np.ndarray], where: str
) -> np.ndarray:
    skin = d.item("skins", node["skin"], f"{where}.skin")
    joints = skin.get("joints")
    if not isinstance(joints, list) or not joints or not all(_is_int(j) for j in joints):
        raise RigError(f"{d.path}: skins[{node['skin']}].joints must be a list of node indices")
    if "inverseBindMatrices" in skin:
        ibm = d.accessor(skin["inverseBindMatrices"], "inverseBindMatrices", "MAT4")
        if len(ibm) < len(joints):
            raise RigError(
                f"{d.path}: skins[{node['skin']}] has {len(joints)} joints but "
                f"{len(ibm)} inverse bind matrices"
            )
        ibm = ibm.reshape(-1, 4, 4).transpose(0, 2, 1)
    else:
        ibm = np.tile(np.eye(4), (len(joints), 1, 1))
    return np.stack([world.get(j, np.eye(4)) @ ibm[k] for k, j in enumerate(joints)])


def _triangles(
    d: _Doc, prim: dict[str, Any], indices: np.ndarray | None, count: int, where: str
) -> np.ndarray:
    mode = prim.get("mode", 4)
    idx = np.arange(count) if indices is None else indices.astype(np.int64)
    if len(idx) and (idx.min() < 0 or idx.max() >= count):
        raise RigError(f"{d.path}: {where}: an index refers to vertex {int(idx.max())} of {count}")
    if mode == 4:
        return idx[: len(idx) // 3 * 3].reshape(-1, 3)
    if len(idx) < 3:
        return np.zeros((0, 3), np.int64)
    if mode == 5:  # strip
        t = np.stack([idx[:-2], idx[1:-1], idx[2:]], 1)
        t[1::2] = t[1::2][:, [1, 0, 2]]
        return t
    if mode == 6:  # fan
        return np.stack([np.full(len(idx) - 2, idx[0]), idx[1:-1], idx[2:]], 1)
    return np.zeros((0, 3), np.int64)


_MALFORMED = (
    KeyError,
    IndexError,
    TypeError,
    ValueError,
    AttributeError,
    OverflowError,
    struct.error,
    np.linalg.LinAlgError,
)


def load_gltf(path: str | Path, name_map: Mapping[str, str] | None = None) -> Rig:
    """The rig in a .gltf or .glb file; RigError ("FILE: what is wrong") for anything
    malformed, out of range or over the limits of headless_render.rigfiles."""
    path = Path(path)
    try:
        return _load(path, name_map)
    except RigError:
        raise
    except _MALFORMED as e:  # what the checks above did not name: still no traceback
        what = f"missing property {e}" if isinstance(e, KeyError) else f"{type(e).__name__}: {e}"
        raise RigError(f"{path}: malformed glTF ({what})") from None


class _Parts:
    """What the primitives add up to, with the rig's size limits checked as it grows."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.pos: list[np.ndarray] = []
        self.nrm: list[np.ndarray] = []
        self.col: list[np.ndarray] = []
        self.tri: list[np.ndarray] = []
        self.targets: list[tuple[int, int, np.ndarray, np.ndarray | None]] = []
        self.names: list[str] = []
        self.n = 0
        self.target_values = 0
        self.have_normals = True

    def grow(self, count: int) -> None:
        if self.n + count > MAX_VERTICES:
            raise RigError(f"{self.path}: more than {MAX_VERTICES} vertices")

    def add_target(self, name: str, dp: np.ndarray, dn: np.ndarray | None) -> None:
        if name not in self.names:
            self.names.append(name)
        self.target_values += len(dp)
        if len(self.names) * (self.n + len(dp)) > MAX_VALUES or self.target_values > MAX_VALUES:
            raise RigError(f"{self.path}: targets x vertices over {MAX_VALUES}: too big a rig")
        self.targets.append((self.names.index(name), self.n, dp, dn))


def _load(path: Path, name_map: Mapping[str, str] | None) -> Rig:
    d = _Doc(path)
    doc = d.json
    world = _world_matrices(d)
    meshes = doc.get("meshes", [])
    if not isinstance(meshes, list) or not meshes:
        raise RigError(f"{path}: no meshes")
    instances = [
        (world[i], d.item("nodes", i, "a scene"), f"nodes[{i}]")
        for i in sorted(world)
        if "mesh" in doc["nodes"][i]
    ]
    if not instances:  # meshes not placed in a scene: take each once
        instances = [(np.eye(4), {"mesh": i}, f"meshes[{i}]") for i in range(len(meshes))]
    notes: list[str] = []
    parts = _Parts(path)
    for m, node, where in instances:
        mesh = d.item("meshes", node["mesh"], f"{where}.mesh")
        names = _target_names(d, mesh, f"meshes[{node['mesh']}]")
        prims = mesh.get("primitives", [])
        if not isinstance(prims, list):
            raise RigError(f"{path}: meshes[{node['mesh']}].primitives is not a list")
        for pi, prim in enumerate(prims):
            pwhere = f"meshes[{node['mesh']}].primitives[{pi}]"
            if not isinstance(prim, dict):
                raise RigError(f"{path}: {pwhere} is not an object")
            _primitive(d, parts, notes, m, node, world, prim, names, pwhere, mesh)
    if parts.n == 0:
        raise RigError(f"{path}: no triangle meshes with positions")
    return _assemble(path, parts, notes, meshes, name_map)


def _target_names(d: _Doc, obj: dict[str, Any], where: str) -> list[str] | None:
    extras = obj.get("extras")
    names = extras.get("targetNames") if isinstance(extras, dict) else None
    if names is None:
        return None
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise RigError(f"{d.path}: {where}.extras.targetNames must be a list of strings")
    return names


def _attribute(
    d: _Doc, attrs: dict[str, Any], key: str, count: int, where: str, kind: str | None = None
) -> np.ndarray:
    arr = d.accessor(attrs[key], f"{where}.{key}", kind)
    if len(arr) != count:
        raise RigError(f"{d.path}: {where}.{key} has {len(arr)} elements, POSITION {count}")
    return arr


def _primitive(
    d: _Doc,
    parts: _Parts,
    notes: list[str],
    m: np.ndarray,
    node: dict[str, Any],
    world: dict[int, np.ndarray],
    prim: dict[str, Any],
    names: list[str] | None,
    where: str,
    mesh: dict[str, Any],
) -> None:
    attrs = prim.get("attributes", {})
    if not isinstance(attrs, dict) or "POSITION" not in attrs:
        return
    p = d.accessor(attrs["POSITION"], f"{where}.POSITION", "VEC3")
    count = len(p)
    parts.grow(count)
    ind = None
    if "indices" in prim:
        ind = d.accessor(prim["indices"], f"{where}.indices", "SCALAR")[:, 0]
    tri = _triangles(d, prim, ind, count, where)
    if len(tri) == 0:
        notes.append(f"{where}: primitive mode {prim.get('mode')} is not triangles, skipped")
        return
    if "skin" in node and "JOINTS_0" in attrs and "WEIGHTS_0" in attrs:
        mats = _skin_matrices(d, node, world, where)
        joints = _attribute(d, attrs, "JOINTS_0", count, where).astype(np.int64)
        weights = _attribute(d, attrs, "WEIGHTS_0", count, where)
        if joints.shape != weights.shape:
            raise RigError(f"{d.path}: {where}: JOINTS_0 and WEIGHTS_0 differ in shape")
        if joints.size and (joints.min() < 0 or joints.max() >= len(mats)):
            raise RigError(
                f"{d.path}: {where}: JOINTS_0 refers to joint {int(joints.max())} of {len(mats)}"
            )
        vm = np.einsum("vj,vjab->vab", weights, mats[joints])
    else:
        vm = np.broadcast_to(m, (count, 4, 4))
    lin = vm[:, :3, :3]
    pw = np.einsum("vab,vb->va", lin, p) + vm[:, :3, 3]
    try:
        inv_t = np.linalg.inv(lin).transpose(0, 2, 1) if count else lin
    except np.linalg.LinAlgError:
        raise RigError(
            f"{d.path}: {where}: its node's transform is singular (a zero scale?)"
        ) from None
    if "NORMAL" in attrs:
        nn = np.einsum("vab,vb->va", inv_t, _attribute(d, attrs, "NORMAL", count, where, "VEC3"))
        nn /= np.maximum(np.linalg.norm(nn, axis=1, keepdims=True), 1e-12)
    else:
        parts.have_normals = False
        nn = np.zeros_like(pw)
    colour = np.ones((count, 3))
    materials = d.json.get("materials", [])
    mi = prim.get("material")
    if mi is not None and isinstance(materials, list) and _is_int(mi) and 0 <= mi < len(materials):
        mat = d.item("materials", mi, f"{where}.material")
        pbr = mat.get("pbrMetallicRoughness", {})
        if isinstance(pbr, dict):
            colour *= np.array(
                _numbers(d, pbr, "baseColorFactor", 4, [1, 1, 1, 1], f"materials[{mi}]")[:3]
            )
            if "baseColorTexture" in pbr:
                notes.append("textures are not applied (base colour factor only)")
    if "COLOR_0" in attrs:
        c = _attribute(d, attrs, "COLOR_0", count, where)
        if c.shape[1] not in (3, 4):
            raise RigError(f"{d.path}: {where}.COLOR_0 must be VEC3 or VEC4")
        colour *= c[:, :3]
    targets = prim.get("targets", [])
    if not isinstance(targets, list):
        raise RigError(f"{d.path}: {where}.targets is not a list")
    pnames = names or _target_names(d, prim, where)
    for ti, target in enumerate(targets):
        twhere = f"{where}.targets[{ti}]"
        if not isinstance(target, dict):
            raise RigError(f"{d.path}: {twhere} is not an object")
        tname = pnames[ti] if pnames and ti < len(pnames) else f"target{ti}"
        dp = (
            _attribute(d, target, "POSITION", count, twhere, "VEC3")
            if "POSITION" in target
            else np.zeros_like(p)
        )
        dn = _attribute(d, target, "NORMAL", count, twhere, "VEC3") if "NORMAL" in target else None
        dpw = np.einsum("vab,vb->va", lin, dp)
        dnw = np.einsum("vab,vb->va", inv_t, dn) if dn is not None else None
        parts.add_target(tname, dpw, dnw)
    parts.pos.append(pw)
    parts.nrm.append(nn)
    parts.col.append(colour)
    parts.tri.append(tri + parts.n)
    parts.n += count


def _assemble(
    path: Path,
    parts: _Parts,
    notes: list[str],
    meshes: list[Any],
    name_map: Mapping[str, str] | None,
) -> Rig:
    positions = np.concatenate(parts.pos)
    faces = np.concatenate(parts.tri)
    n_total = parts.n
    source_order = parts.names
    k = len(source_order)
    deltas = np.zeros((k, n_total, 3))
    ndeltas = np.zeros((k, n_total, 3))
    have_target_normals = all(dn is not None for *_, dn in parts.targets)
    for ti, off, dp, dn in parts.targets:
        deltas[ti, off : off + len(dp)] = dp
        if dn is not None:
            ndeltas[ti, off : off + len(dn)] = dn
    check_finite(str(path), positions, deltas, source_order)
    normals = np.concatenate(parts.nrm) if parts.have_normals else None
    if normals is not None and not np.isfinite(normals).all():
        normals = None  # computed from the faces instead
    if normals is not None and not have_target_normals and k:
        geo0 = vertex_normals(positions, faces)
        ndeltas = np.stack([vertex_normals(positions + dd, faces) - geo0 for dd in deltas])
    if normals is not None and not np.isfinite(ndeltas).all():
        normals = None  # the normals and their deltas computed from the faces instead
    mapped, unknown = map_names(source_order, name_map)
    dupes = {n for n in mapped if mapped.count(n) > 1}
    if dupes:
        raise RigError(
            f"{path}: several targets map to {', '.join(sorted(dupes))}; fix the name mapping"
        )
    if any(n.startswith("target") for n in source_order) and not any(
        isinstance(m_, dict)
        and isinstance(m_.get("extras"), dict)
        and m_["extras"].get("targetNames")
        for m_ in meshes
    ):
        notes.append("no targetNames in the mesh extras: targets are named target0, ...")
    return Rig(
        name=path.stem,
        positions=positions.astype(np.float32),
        faces=faces.astype(np.uint32),
        shape_names=mapped,
        deltas=deltas.astype(np.float32),
        colors=np.concatenate(parts.col).astype(np.float32),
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
    assert rig.normals is not None and rig.colors is not None and rig.normal_deltas is not None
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
