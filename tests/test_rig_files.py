"""Hostile and broken rigs: what a glTF/GLB or OBJ rig names is read only when it is a
regular file inside the rig's folder (or a data: URI), within the size limits, and every
malformed file is "rig: FILE: what is wrong" with exit 2, never a traceback or a hang."""

import base64
import json
import os
import struct
import subprocess
import sys
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from device.cli.main import main
from headless_render import rigfiles
from headless_render.blendshapes import RigError
from headless_render.gltf_rig import load_gltf
from headless_render.rig import load_rig

ROOT = Path(__file__).resolve().parent.parent


def triangle(uri: str | None = None) -> tuple[dict, bytes]:
    """A one-triangle glTF with one morph target, its buffer at `uri` (None: embedded)."""
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32).tobytes()
    delta = np.array([[0, 0, 0.5]] * 3, np.float32).tobytes()
    blob = pos + delta
    if uri is None:
        uri = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    doc = {
        "asset": {"version": "2.0"},
        "meshes": [
            {
                "primitives": [{"attributes": {"POSITION": 0}, "targets": [{"POSITION": 1}]}],
                "extras": {"targetNames": ["jawOpen"]},
            }
        ],
        "buffers": [{"byteLength": len(blob), "uri": uri}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 36},
            {"buffer": 0, "byteOffset": 36, "byteLength": 36},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"},
            {"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC3"},
        ],
    }
    return doc, blob


def write(folder: Path, doc: dict, name: str = "rig.gltf") -> Path:
    path = folder / name
    path.write_text(json.dumps(doc))
    return path


def glb(doc: dict, blob: bytes = b"", js: bytes | None = None) -> bytes:
    js = json.dumps(doc).encode() if js is None else js
    js += b" " * (-len(js) % 4)
    blob += b"\0" * (-len(blob) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js
    if blob:
        body += struct.pack("<II", len(blob), 0x004E4942) + blob
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body


def render(rig: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    """`facear render --rig RIG` as a process: a hang is a failed test, not a stuck run."""
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "device",
            "render",
            "--rig",
            str(rig),
            "--size",
            "32x32",
            "--out",
            str(rig.parent / "out.png"),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_a_good_rig_with_a_bin_beside_it_loads(tmp_path):
    doc, blob = triangle("t.bin")
    (tmp_path / "t.bin").write_bytes(blob)
    rig = load_gltf(write(tmp_path, doc))
    assert rig.vertex_count == 3 and rig.shape_names == ["jawOpen"]


@pytest.mark.parametrize(
    "uri",
    [
        "/dev/zero",
        "/etc/passwd",
        "../t.bin",
        "sub/../../t.bin",
        "%2e%2e/t.bin",
        "%2Fdev%2Fzero",
        "file:///dev/zero",
        "http://example.com/t.bin",
        "C:\\t.bin",
        "a\\..\\t.bin",
    ],
)
def test_uris_outside_the_rig_folder_are_refused(tmp_path, uri):
    folder = tmp_path / "rig"
    folder.mkdir()
    doc, blob = triangle(uri)
    (tmp_path / "t.bin").write_bytes(blob)
    with pytest.raises(RigError, match=r"rig\.gltf: buffers\[0\] uri .*(only data:|inside)"):
        load_gltf(write(folder, doc))


def test_dev_zero_and_a_fifo_are_refused_not_read(tmp_path):
    """A buffer that is a link to /dev/zero (it would fill memory until the process dies)
    or a FIFO (the read would never end): refused by `facear render`, exit 2, at once."""
    (tmp_path / "zero.bin").symlink_to("/dev/zero")
    os.mkfifo(tmp_path / "fifo.bin")
    for name, kind in (("zero.bin", "a character device"), ("fifo.bin", "a FIFO")):
        rig = write(tmp_path, triangle(name)[0], f"{name}.gltf")
        out = render(rig)
        assert out.returncode == 2, out.stderr
        assert f"rig: {rig}: buffers[0] {tmp_path / name}: {kind}, not a regular file" in (
            out.stderr
        )
        assert "Traceback" not in out.stderr
    os.mkfifo(tmp_path / "face.glb")  # the rig itself
    out = render(tmp_path / "face.glb")
    assert out.returncode == 2 and f"rig: {tmp_path / 'face.glb'}: a FIFO" in out.stderr
    objs = tmp_path / "objs"
    objs.mkdir()
    (objs / "neutral.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    os.mkfifo(objs / "jawOpen.obj")
    out = render(objs)
    assert out.returncode == 2 and f"rig: {objs / 'jawOpen.obj'}: a FIFO" in out.stderr


def test_declared_sizes_are_checked_against_the_file_before_reading(tmp_path, monkeypatch):
    doc, blob = triangle("t.bin")
    (tmp_path / "t.bin").write_bytes(blob)
    doc["buffers"][0]["byteLength"] = 10**12
    with pytest.raises(RigError, match=r"declares 1000000000000 bytes, but t.bin has 72"):
        load_gltf(write(tmp_path, doc))
    monkeypatch.setattr(rigfiles, "MAX_FILE", 50)
    doc["buffers"][0]["byteLength"] = 72
    with pytest.raises(RigError, match="72 bytes; a rig file may have at most"):
        load_gltf(write(tmp_path, doc))
    monkeypatch.setattr(rigfiles, "MAX_DATA_URI", 20)
    with pytest.raises(RigError, match="a data: URI of .* characters; at most"):
        load_gltf(write(tmp_path, triangle()[0]))


def _mutate(doc: dict, path: str, value) -> dict:
    """doc with doc[a][b]... = value (value None deletes)."""
    keys = [int(k) if k.isdigit() else k for k in path.split(".")]
    obj = doc
    for k in keys[:-1]:
        obj = obj[k]
    if value is None:
        del obj[keys[-1]]
    else:
        obj[keys[-1]] = value
    return doc


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        ("accessors.0.bufferView", 7, r"refers to bufferViews\[7\], which does not exist"),
        ("accessors.0.componentType", None, r"accessors\[0\].componentType = None: expected"),
        ("accessors.0.type", "VEC5", r"accessors\[0\].type = 'VEC5': expected one of SCALAR"),
        ("accessors.0.count", -3, r"accessors\[0\].count = -3: expected an integer >= 0"),
        ("accessors.0.count", 10**9, r"accessors\[0\].count = 1000000000: expected an int"),
        ("accessors.0.count", 5, r"accessors\[0\] runs past the end of bufferViews\[0\]"),
        ("accessors.1.type", "SCALAR", r"targets\[0\].POSITION must be a VEC3 accessor"),
        ("meshes.0.primitives.0.attributes.POSITION", 9, r"refers to accessors\[9\]"),
        ("meshes.0.primitives.0.targets", {"a": 1}, r"targets is not a list"),
        ("bufferViews.0.byteLength", 10**6, r"bufferViews\[0\] runs past the end of its buf"),
        ("bufferViews.0.byteStride", 2, r"byteStride = 2 is less than the 12 bytes"),
        ("buffers.0.uri", "data:;base64,@@@", r"not valid base64"),
        ("meshes.0.extras.targetNames", [1], r"targetNames must be a list of strings"),
        ("asset", None, r"glTF version \?; only 2.0 is read"),
    ],
)
def test_malformed_gltf_is_a_rig_error_naming_what(tmp_path, path, value, message):
    doc = _mutate(triangle()[0], path, value)
    with pytest.raises(RigError, match=message):
        load_gltf(write(tmp_path, doc))


def test_malformed_glb_containers(tmp_path):
    doc, blob = triangle()
    del doc["buffers"][0]["uri"]
    cases = {
        "bad JSON chunk": (glb(doc, blob, js=b'{"asset": '), "bad GLB JSON chunk"),
        "not UTF-8": (glb(doc, blob, js=b"\xff\xfe{}"), "bad GLB JSON chunk"),
        "deep JSON": (glb(doc, blob, js=b"[" * 100000 + b"]" * 100000), "nested too deeply"),
        "truncated": (glb(doc, blob)[:-10], "truncated GLB"),
        "chunk past the end": (
            glb(doc, blob)[:12] + b"\xff\xff\xff\x0f" + glb(doc, blob)[16:],
            "truncated GLB",
        ),
        "no BIN": (glb(doc), r"buffers\[0\] has no data"),
        "a list": (glb([1, 2]), "the top level must be an object"),
    }
    for name, (data, message) in cases.items():
        path = tmp_path / f"{name}.glb"
        path.write_bytes(data)
        with pytest.raises(RigError, match=message):
            load_gltf(path)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_vertices_are_refused(tmp_path, bad):
    doc, blob = triangle()
    pos = np.frombuffer(blob, np.float32).copy()
    pos[4] = bad
    doc["buffers"][0]["uri"] = "data:;base64," + base64.b64encode(pos.tobytes()).decode()
    with pytest.raises(RigError, match=r"rig.gltf: vertex 1 is not finite .*it cannot be drawn"):
        load_gltf(write(tmp_path, doc))
    pos[4], pos[13] = 0, bad  # the target's delta for vertex 1
    doc["buffers"][0]["uri"] = "data:;base64," + base64.b64encode(pos.tobytes()).decode()
    with pytest.raises(RigError, match=r"target jawOpen: vertex 1 moves by a non-finite"):
        load_gltf(write(tmp_path, doc))
    (tmp_path / "neutral.obj").write_text(f"v 0 0 0\nv {bad} 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(RigError, match=r"neutral.obj: vertex 1 is not finite"):
        load_rig(tmp_path)


def test_render_reports_a_malformed_rig_with_exit_2(tmp_path, capsys):
    doc = _mutate(triangle()[0], "accessors.0.componentType", 9999)
    rig = write(tmp_path, doc)
    assert main(["render", "--rig", str(rig), "--out", str(tmp_path / "o.png")]) == 2
    err = capsys.readouterr().err
    assert f"rig: {rig}: accessors[0].componentType = 9999: expected one of 5120" in err
    assert "Traceback" not in err


def test_the_render_process_reports_a_bad_rig_cleanly(tmp_path):
    """The service's renderer child: the same message, as the start-up error."""
    from headless_render.remote import RemoteRenderer

    rig = write(tmp_path, triangle("/dev/zero")[0])
    with pytest.raises(RuntimeError, match=r"^rig: .*rig.gltf: buffers\[0\] uri '/dev/zero'"):
        RemoteRenderer(partial(load_rig, str(rig)), (32, 32), backend="osmesa")
