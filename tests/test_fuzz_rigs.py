"""Property-based fuzzing of the rig loaders (issue 14): OBJ folders, glTF JSON and GLB
containers. Each input loads as a Rig with finite vertices or is a RigError naming the
file (what `facear render` prints as "rig: FILE: ..." with exit 2), and nothing else,
within 2 s of CPU time and 500 MB. `make fuzz` runs many more examples."""

import base64
import contextlib
import copy
import json
import struct
import tempfile
from pathlib import Path

import numpy as np
import pytest
from fuzz_budget import Budget  # noqa: E402
from hypothesis import example, given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from headless_render.blendshapes import RigError  # noqa: E402
from headless_render.rig import load_rig  # noqa: E402

budget = Budget()


@pytest.fixture(scope="module", autouse=True)
def report():
    yield
    print("\n" + budget.table())


def check_rig(name: str, files: dict[str, bytes], rig_name: str | None = None) -> None:
    """Write `files` in a fresh folder and load the rig (the folder, or `rig_name` in it)."""
    with tempfile.TemporaryDirectory() as tmp, budget.example(name) as box:
        folder = Path(tmp)
        for fname, data in files.items():
            (folder / fname).write_bytes(data)
        target = folder / rig_name if rig_name else folder
        try:
            rig = load_rig(target)
        except RigError as e:
            assert str(target) in str(e) or str(folder) in str(e), str(e)
            box["outcome"] = "RigError"
            return
        assert np.isfinite(rig.positions).all() and np.isfinite(rig.deltas).all()
        assert rig.faces.size == 0 or int(rig.faces.max()) < rig.vertex_count
        box["outcome"] = "loaded"


# -- OBJ ------------------------------------------------------------------------------------

_floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-5, 5).map(str),
    st.sampled_from(["nan", "inf", "-inf", "1e999", "x", "", "1,5"]),
)
_ints = st.one_of(st.integers(-6, 8), st.integers(-(10**30), 10**30)).map(str)
_obj_lines = st.one_of(
    st.lists(_floats, min_size=0, max_size=5).map(lambda xs: "v " + " ".join(xs)),
    st.lists(
        st.one_of(_ints, _ints.map(lambda i: f"{i}/1/1"), st.text(max_size=3)), max_size=6
    ).map(lambda xs: "f " + " ".join(xs)),
    st.text(max_size=10).map(lambda t: "usemtl " + t),
    st.sampled_from(["mtllib m.mtl", "mtllib ../x.mtl", "mtllib /dev/zero", "# c", "vn 0 0 1"]),
    st.text(max_size=20),
)
# a valid quad first (so that many inputs load), then lines that may break it
_QUAD = ["v 0 0 0", "v 1 0 0", "v 0 1 0", "v 1 1 0", "f 1 2 3", "f 3 2 4"]
_obj = st.tuples(
    st.integers(0, len(_QUAD)), st.lists(_obj_lines, max_size=20), st.integers(0, 30)
).map(lambda t: "\n".join(_QUAD[: t[0]] + t[1][: t[2]] + _QUAD[t[0] :]).encode("utf-8", "replace"))


@given(_obj, st.one_of(st.none(), _obj))
def test_obj_folders(neutral, target):
    files = {"neutral.obj": neutral}
    if target is not None:
        files["jawOpen.obj"] = target
    files["m.mtl"] = b"newmtl skin\nKd 0.8 0.5 nan\n"
    check_rig("OBJ folder", files)


@given(st.binary(max_size=4000))
def test_obj_any_bytes(data):
    check_rig("OBJ: any bytes", {"neutral.obj": data})


# -- glTF JSON: a valid rig with parts replaced -----------------------------------------------


def _base() -> tuple[dict, bytes]:
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], np.float32).tobytes()
    delta = np.array([[0, 0, 0.5]] * 4, np.float32).tobytes()
    idx = np.array([0, 1, 2, 2, 1, 3], np.uint16).tobytes()
    blob = pos + delta + idx
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "children": [1]}, {"mesh": 0, "translation": [1, 0, 0]}],
        "meshes": [
            {
                "primitives": [
                    {"attributes": {"POSITION": 0}, "indices": 2, "targets": [{"POSITION": 1}]}
                ],
                "extras": {"targetNames": ["jawOpen"]},
            }
        ],
        "buffers": [{"byteLength": len(blob)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 48},
            {"buffer": 0, "byteOffset": 48, "byteLength": 48},
            {"buffer": 0, "byteOffset": 96, "byteLength": 12},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3"},
            {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5123, "count": 6, "type": "SCALAR"},
        ],
    }
    return doc, blob


BASE, BLOB = _base()


def _paths(obj, prefix=()) -> list[tuple]:
    out = [prefix]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _paths(v, (*prefix, i))
    return out


PATHS = _paths(BASE)[1:]
_json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-3, 10)
    | st.integers(-(2**63), 2**64)
    | st.floats()
    | st.sampled_from([5120, 5121, 5123, 5125, 5126, 9999, "VEC3", "SCALAR", "MAT4", "VEC5"])
    | st.text(max_size=6),
    lambda kids: (
        st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=6), kids, max_size=3)
    ),
    max_leaves=8,
)


def _replace(doc: dict, path: tuple, value) -> None:
    obj = doc
    for k in path[:-1]:
        obj = obj[k]
    if value == "<delete>":
        del obj[path[-1]]
    else:
        obj[path[-1]] = value


@given(
    st.lists(
        st.tuples(st.sampled_from(PATHS), st.one_of(_json_values, st.just("<delete>"))),
        min_size=1,
        max_size=4,
    ),
    st.sampled_from(["embedded", "bin file", "glb"]),
)
# found by the fuzzer: finite as a 64-bit float, Inf as the 32-bit one the rig is drawn with
@example([(("nodes", 1, "translation", 0), 3.4028235677973366e38)], "embedded")
def test_gltf_documents(changes, where):
    doc = copy.deepcopy(BASE)
    for path, value in changes:
        with contextlib.suppress(KeyError, IndexError, TypeError):
            _replace(doc, path, value)  # (an earlier change may have removed the place)
    files = {}
    if where == "glb":
        files["rig.glb"] = glb(doc, BLOB)
        check_rig("glTF JSON mutated (in a GLB)", files, "rig.glb")
        return
    if (
        isinstance(doc.get("buffers"), list)
        and doc["buffers"]
        and isinstance(doc["buffers"][0], dict)
    ):
        if where == "embedded":
            doc["buffers"][0]["uri"] = "data:;base64," + base64.b64encode(BLOB).decode()
        else:
            doc["buffers"][0]["uri"] = "b.bin"
            files["b.bin"] = BLOB
    files["rig.gltf"] = json.dumps(doc).encode()
    check_rig(f"glTF JSON mutated ({where})", files, "rig.gltf")


def glb(doc, blob: bytes) -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    blob = blob + b"\0" * (-len(blob) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js + struct.pack("<II", len(blob), 0x4E4942)
    body += blob
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body


GOOD_GLB = glb(BASE, BLOB)
_u32 = st.sampled_from([0, 1, 3, 2**31, 2**32 - 1, 0x4E4F534A])


@given(
    st.lists(st.tuples(st.integers(0, len(GOOD_GLB) - 1), st.integers(0, 255)), max_size=8),
    st.one_of(st.none(), st.integers(0, len(GOOD_GLB))),
    st.lists(st.tuples(st.sampled_from([0, 4, 8, 12, 16]), _u32), max_size=2),
)
def test_glb_containers(flips, cut, fields):
    data = bytearray(GOOD_GLB)
    for pos, byte in flips:
        data[pos] = byte
    for off, value in fields:
        struct.pack_into("<I", data, off, value)
    if cut is not None:
        del data[cut:]
    check_rig("GLB bytes flipped / cut", {"rig.glb": bytes(data)}, "rig.glb")


@given(st.binary(max_size=4000), st.sampled_from(["rig.gltf", "rig.glb"]))
def test_gltf_any_bytes(data, name):
    check_rig("glTF/GLB: any bytes", {name: data}, name)
