"""Rigs: the built-in face, OBJ folders, glTF/GLB morph targets, and name mapping."""

import base64
import json
import struct

import numpy as np
import pytest

from device.core.arkit import ARKIT_NAMES, SEED_TO_ARKIT
from headless_render.blendshapes import Rig, RigError, evaluate_cpu
from headless_render.gltf_rig import load_gltf, save_glb
from headless_render.names import map_names, parse_table, parse_weights, to_arkit
from headless_render.obj_rig import load_obj_folder, save_obj_folder
from headless_render.procedural import builtin_face
from headless_render.rig import load_rig


def tetra(k: int = 2) -> Rig:
    """A tiny rig: a tetrahedron with k targets."""
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    deltas = np.zeros((k, 4, 3), np.float32)
    for i in range(k):
        deltas[i, i % 4, 1] = 0.5 + i
    return Rig("tetra", pos, faces, ["jawOpen", "eyeBlinkLeft", "Custom_Thing"][:k], deltas)


def test_builtin_face_has_every_arkit_shape():
    rig = builtin_face()
    assert rig.shape_names == list(ARKIT_NAMES)
    assert rig.unknown_names == []
    for seed in SEED_TO_ARKIT.values():
        d = rig.deltas[rig.index[seed]]
        assert np.linalg.norm(d, axis=1).max() > 0.02, seed
    # all 52 do something, and nothing moves absurdly far
    norms = np.linalg.norm(rig.deltas, axis=2).max(axis=1)
    assert (norms > 0.01).all(), [
        n for n, v in zip(rig.shape_names, norms, strict=True) if v <= 0.01
    ]
    assert norms.max() < 0.6
    assert {
        "skin",
        "eye+1",
        "eye-1",
        "lidU+1",
        "lidL-1",
        "brow+1",
        "teeth_upper",
        "teeth_lower",
        "tongue",
        "mouth",
        "neck",
        "ear+1",
    } <= set(rig.parts)
    assert load_rig("builtin") is rig and load_rig(None) is rig  # built once


def test_blink_closes_the_lid_over_the_eye():
    rig = builtin_face()
    eye = rig.parts["eye+1"]
    lid = rig.parts["lidU+1"]
    e = rig.positions[eye.start : eye.start + eye.count]
    centre = (e.max(0) + e.min(0)) / 2
    pos, _ = evaluate_cpu(rig, {"eyeBlinkLeft": 1.0})
    edge = pos[lid.start : lid.start + 41]  # the lid margin row
    mid = edge[20]
    assert mid[1] < centre[1]  # the margin went below the eye's centre
    # at half a blink the lid stays outside the eyeball (no poke-through)
    half, _ = evaluate_cpu(rig, {"eyeBlinkLeft": 0.5})
    r = np.linalg.norm(half[lid.start : lid.start + lid.count] - centre, axis=1)
    assert r.min() > (e.max(0) - e.min(0))[0] / 2 * 0.99


def test_obj_folder_round_trip_with_seed_names(tmp_path):
    rig = tetra(2)
    save_obj_folder(rig, tmp_path, seed_names=True)
    assert (tmp_path / "jaw_open.obj").exists()
    assert (tmp_path / "right_eye_closed.obj").exists()  # seed name of eyeBlinkLeft
    back = load_rig(tmp_path)
    assert sorted(back.shape_names) == ["eyeBlinkLeft", "jawOpen"]
    for name in back.shape_names:
        assert np.allclose(back.deltas[back.index[name]], rig.deltas[rig.index[name]])
    assert np.array_equal(back.faces, rig.faces)
    assert back.unknown_names == []


def test_obj_folder_with_mery_style_names_and_quads(tmp_path):
    (tmp_path / "neutral.obj").write_text(
        "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nusemtl lips\nf 1/1 2/1 3/1 4/1\n"
    )
    (tmp_path / "m.mtl").write_text("newmtl lips\nKd 0.8 0.2 0.2\n")
    for name, dy in (("left_brow_raise", 0.1), ("left_smile", 0.2), ("Wobble", 0.3)):
        (tmp_path / f"{name}.obj").write_text(f"v 0 0 0\nv 1 {dy} 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n")
    rig = load_obj_folder(tmp_path)
    assert len(rig.faces) == 2  # the quad fanned
    assert set(rig.shape_names) == {"browOuterUpRight", "mouthSmileRight", "Wobble"}
    assert rig.unknown_names == ["Wobble"]
    assert rig.colors[0][0] > rig.colors[0][1]  # the .mtl colour
    mapped = load_obj_folder(tmp_path, {"Wobble": "cheekPuff"})
    assert "cheekPuff" in mapped.shape_names and mapped.unknown_names == []


def test_obj_target_with_other_vertex_count_is_a_clear_error(tmp_path):
    save_obj_folder(tetra(1), tmp_path)
    (tmp_path / "jawOpen.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(RigError, match=r"jawOpen.obj: 3 vertices, but neutral.obj has 4"):
        load_obj_folder(tmp_path)


def test_obj_folder_without_neutral(tmp_path):
    (tmp_path / "jawOpen.obj").write_text("v 0 0 0\n")
    with pytest.raises(RigError, match="no neutral.obj"):
        load_rig(tmp_path)
    with pytest.raises(RigError, match="no such file"):
        load_rig(tmp_path / "missing")


@pytest.mark.parametrize("sparse", [False, True])
def test_glb_round_trip_of_the_builtin_face(tmp_path, sparse):
    rig = builtin_face()
    path = tmp_path / "face.glb"
    save_glb(rig, path, sparse=sparse)
    back = load_rig(path)
    assert back.shape_names == rig.shape_names
    assert back.vertex_count == rig.vertex_count
    assert np.allclose(back.deltas, rig.deltas, atol=1e-6)
    assert np.allclose(back.normal_deltas, rig.normal_deltas, atol=1e-6)
    assert np.array_equal(back.faces, rig.faces)


def test_glb_names_are_mapped_and_unknown_ones_reported(tmp_path):
    rig = tetra(3)
    path = tmp_path / "avatar.glb"
    save_glb(rig, path, names=["jawOpen", "eyeBlink_L", "Custom_Thing"])
    back = load_gltf(path)
    assert back.shape_names == ["jawOpen", "eyeBlinkLeft", "Custom_Thing"]
    assert back.unknown_names == ["Custom_Thing"]
    assert back.source_names == ["jawOpen", "eyeBlink_L", "Custom_Thing"]
    mapped = load_gltf(path, {"Custom_Thing": "tongueOut"})
    assert mapped.shape_names[2] == "tongueOut" and mapped.unknown_names == []
    pos, _ = evaluate_cpu(mapped, {"tongueOut": 1.0})
    assert np.allclose(pos[2], rig.positions[2] + rig.deltas[2, 2])


def _gltf_two_nodes() -> dict:
    """A hand-written .gltf: one mesh, used by two nodes (one translated and scaled, as a
    child), a strided interleaved vertex buffer, u16 indices, a sparse target."""
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    nrm = np.array([[0, 0, 1]] * 3, np.float32)
    inter = np.hstack([pos, nrm]).astype(np.float32).tobytes()  # stride 24
    idx = np.array([0, 1, 2, 0], np.uint16).tobytes()  # padded to 4 bytes
    sp_idx = np.array([1], np.uint8).tobytes() + b"\0\0\0"
    sp_val = np.array([[0, 0.5, 0]], np.float32).tobytes()
    blob = inter + idx + sp_idx + sp_val
    o = [0, len(inter), len(inter) + 8, len(inter) + 12]
    return {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [
            {"mesh": 0, "children": [1]},
            {"mesh": 0, "translation": [10, 0, 0], "scale": [2, 2, 2]},
        ],
        "meshes": [
            {
                "primitives": [
                    {
                        "attributes": {"POSITION": 0, "NORMAL": 1},
                        "indices": 2,
                        "targets": [{"POSITION": 3}],
                    }
                ],
                "extras": {"targetNames": ["mouthSmile_L"]},
            }
        ],
        "buffers": [
            {
                "byteLength": len(blob),
                "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode(),
            }
        ],
        "bufferViews": [
            {"buffer": 0, "byteOffset": o[0], "byteLength": len(inter), "byteStride": 24},
            {"buffer": 0, "byteOffset": o[1], "byteLength": 6},
            {"buffer": 0, "byteOffset": o[2], "byteLength": 1},
            {"buffer": 0, "byteOffset": o[3], "byteLength": 12},
        ],
        "accessors": [
            {
                "bufferView": 0,
                "componentType": 5126,
                "count": 3,
                "type": "VEC3",
                "min": [0, 0, 0],
                "max": [1, 1, 0],
            },
            {"bufferView": 0, "byteOffset": 12, "componentType": 5126, "count": 3, "type": "VEC3"},
            {"bufferView": 1, "componentType": 5123, "count": 3, "type": "SCALAR"},
            {
                "componentType": 5126,
                "count": 3,
                "type": "VEC3",
                "sparse": {
                    "count": 1,
                    "indices": {"bufferView": 2, "componentType": 5121},
                    "values": {"bufferView": 3},
                },
            },
        ],
    }


def test_gltf_nodes_strides_and_sparse_targets(tmp_path):
    path = tmp_path / "two.gltf"
    path.write_text(json.dumps(_gltf_two_nodes()))
    rig = load_gltf(path)
    assert rig.vertex_count == 6 and len(rig.faces) == 2
    assert rig.shape_names == ["mouthSmileLeft"]
    assert np.allclose(rig.positions[:3], [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    assert np.allclose(rig.positions[3:], [[10, 0, 0], [12, 0, 0], [10, 2, 0]])
    d = rig.deltas[0]
    assert np.allclose(d[1], [0, 0.5, 0]) and np.allclose(d[4], [0, 1.0, 0])  # scaled by 2
    assert np.allclose(d[[0, 2, 3, 5]], 0)


def test_glb_container_and_errors(tmp_path):
    doc = _gltf_two_nodes()
    blob = base64.b64decode(doc["buffers"][0].pop("uri").split(",", 1)[1])
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    blob += b"\0" * (-len(blob) % 4)
    glb = struct.pack("<III", 0x46546C67, 2, 12 + 8 + len(js) + 8 + len(blob))
    glb += (
        struct.pack("<II", len(js), 0x4E4F534A)
        + js
        + struct.pack("<II", len(blob), 0x004E4942)
        + blob
    )
    (tmp_path / "a.glb").write_bytes(glb)
    assert load_rig(tmp_path / "a.glb").vertex_count == 6
    (tmp_path / "v1.gltf").write_text(json.dumps({"asset": {"version": "1.0"}}))
    with pytest.raises(RigError, match="only 2.0"):
        load_gltf(tmp_path / "v1.gltf")
    (tmp_path / "bad.glb").write_bytes(glb[:30])
    with pytest.raises(RigError):
        load_gltf(tmp_path / "bad.glb")
    (tmp_path / "x.txt").write_text("hi")
    with pytest.raises(RigError, match="not a rig"):
        load_rig(tmp_path / "x.txt")


def test_name_mapping_rules():
    assert to_arkit("eyeBlink_L") == "eyeBlinkLeft"
    assert to_arkit("EyeBlinkRight") == "eyeBlinkRight"
    assert to_arkit("blendShape1.mouthSmile_R") == "mouthSmileRight"
    assert to_arkit("jaw_open") == "jawOpen"
    assert to_arkit("left_brow_raise") == SEED_TO_ARKIT["left_brow_raise"]
    assert to_arkit("Head|browInnerUp") == "browInnerUp"
    assert to_arkit("eyeLookUp.L") == "eyeLookUpLeft"
    assert to_arkit("Blink_R") == "eyeBlinkRight"
    assert to_arkit("viseme_aa") is None
    assert to_arkit("viseme_aa", {"viseme_aa": "jawOpen"}) == "jawOpen"
    names, unknown = map_names(["jawOpen", "Frob"])
    assert names == ["jawOpen", "Frob"] and unknown == ["Frob"]
    assert parse_table(["A=jawOpen", " B = tongueOut "]) == {"A": "jawOpen", "B": "tongueOut"}
    with pytest.raises(ValueError):
        parse_table(["nope"])
    assert parse_weights("jawOpen=1, eyeBlinkLeft=0.5,jaw_open=0.25") == {
        "jawOpen": 0.25,
        "eyeBlinkLeft": 0.5,
    }
    for bad in ("jawOpen", "jawOpen=x", "=1", "jawOpen=nan"):
        with pytest.raises(ValueError):
            parse_weights(bad)


def test_rig_validation():
    with pytest.raises(RigError, match="refers to vertex"):
        Rig("bad", np.zeros((3, 3)), [[0, 1, 5]], [], np.zeros((0, 3, 3)))
    with pytest.raises(RigError, match="names for"):
        Rig("bad", np.zeros((3, 3)), [[0, 1, 2]], ["a", "b"], np.zeros((1, 3, 3)))


def test_rendering_a_loaded_rig(tmp_path):
    from headless_render.renderer import Renderer

    rig = tetra(2)
    save_glb(rig, tmp_path / "t.glb")
    r = Renderer(load_rig(tmp_path / "t.glb"), (64, 64), "osmesa")
    try:
        a = r.render({})
        b = r.render({"jawOpen": 1.0})
        assert a.std() > 3 and np.abs(a.astype(int) - b.astype(int)).sum() > 0
    finally:
        r.release()
