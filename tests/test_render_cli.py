"""`facear render`, `facear check` and `facear bench render`."""

import json

import cv2
import numpy as np
import pytest

from device.cli.main import main
from headless_render.obj_rig import save_obj_folder
from headless_render.procedural import builtin_face


def test_render_one_frame(tmp_path, capsys):
    out = tmp_path / "face.png"
    rc = main(
        [
            "render",
            "--weights",
            "jawOpen=1,eyeBlinkLeft=0.5",
            "--rotation",
            "0,20,0",
            "--size",
            "200x150",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    img = cv2.imread(str(out))
    assert img.shape == (150, 200, 3) and img.std() > 10
    jpg = tmp_path / "face.jpg"
    assert main(["render", "--backend", "osmesa", "--size", "64x64", "--out", str(jpg)]) == 0
    assert cv2.imread(str(jpg)).shape == (64, 64, 3)


def test_render_of_an_obj_rig_with_seed_names(tmp_path, capsys):
    rig = builtin_face()
    folder = tmp_path / "rig"
    # a small subset keeps the OBJ files small: neutral + the seed's seven shapes
    from headless_render.blendshapes import Rig

    seven = [
        "browOuterUpLeft",
        "browOuterUpRight",
        "jawOpen",
        "mouthSmileLeft",
        "mouthSmileRight",
        "eyeBlinkLeft",
        "eyeBlinkRight",
    ]
    small = Rig(
        "seven",
        rig.positions,
        rig.faces,
        seven,
        np.stack([rig.deltas[rig.index[n]] for n in seven]),
        colors=rig.colors,
    )
    save_obj_folder(small, folder, seed_names=True)
    assert main(["render", "--rig", str(folder), "--names"]) == 0
    text = capsys.readouterr().out
    assert "jaw_open" in text and "-> jawOpen" in text and "unknown" not in text
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    assert main(["render", "--rig", str(folder), "--size", "96x96", "--out", str(a)]) == 0
    assert (
        main(
            [
                "render",
                "--rig",
                str(folder),
                "--size",
                "96x96",
                "--weights",
                "jaw_open=1",
                "--out",
                str(b),
            ]
        )
        == 0
    )
    assert np.abs(cv2.imread(str(a)).astype(int) - cv2.imread(str(b)).astype(int)).sum() > 0


@pytest.mark.parametrize(
    "argv,code,msg",
    [
        (["--weights", "jawOpen"], 78, "--weights"),
        (["--weights", "notAShape=1"], 78, "notAShape"),
        (["--rotation", "1,2"], 78, "--rotation"),
        (["--size", "huge"], 78, "size"),
        (["--rig", "/nonexistent/rig"], 2, "no such file"),
    ],
)
def test_render_errors(tmp_path, capsys, argv, code, msg):
    rc = main(["render", *argv, "--out", str(tmp_path / "x.png")])
    assert rc == code
    assert msg in capsys.readouterr().err


def test_render_out_must_be_an_image(tmp_path, capsys):
    assert main(["render", "--out", str(tmp_path / "x.gif")]) == 78


def test_live_to_a_file_sink(tmp_path, capsys):
    out = tmp_path / "live.png"
    play = tmp_path / "track.jsonl"
    play.write_text(
        "".join(
            json.dumps(
                {
                    "t": i * 0.05,
                    "weights": {"jawOpen": i / 10},
                    "rotation": {"pitch": 0, "yaw": i, "roll": 0},
                }
            )
            + "\n"
            for i in range(10)
        )
    )
    rc = main(
        [
            "render",
            "--live",
            "--sink",
            "file",
            "--file",
            str(out),
            "--play",
            str(play),
            "--seconds",
            "1.2",
            "--size",
            "64x64",
            "--fps",
            "20",
        ]
    )
    assert rc == 0
    assert cv2.imread(str(out)).shape == (64, 64, 3)
    stats = json.loads(capsys.readouterr().err.strip().splitlines()[-1])
    assert stats["rendered"] >= 5 and stats["error"] is None


def test_check_reports_the_gl_backend(capsys):
    rc = main(["check", "--json", "--only", "opengl", "--only", "rig", "--only", "http"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0
    gl = doc["checks"]["opengl"]
    assert gl["status"] == "ok" and gl["details"]["backend"] == "egl"
    assert "llvmpipe" in gl["summary"] or gl["details"]["backends"]["egl"]["renderer"]
    assert doc["checks"]["rig"]["details"]["arkit_targets"] == 52
    assert main(["check", "--only", "opengl"]) == 0
    assert "opengl" in capsys.readouterr().out
    assert main(["check", "--only", "warp-drive"]) == 78


def test_check_registry_is_extensible(capsys):
    from device.cli import cmd_check

    @cmd_check.register_check("test_failing_thing")
    def failing(cfg):
        raise OSError("serial port gone")

    try:
        assert main(["check", "--only", "test_failing_thing"]) == 1
        assert "serial port gone" in capsys.readouterr().out
    finally:
        del cmd_check.CHECKS["test_failing_thing"]


def test_bench_render_json(capsys):
    rc = main(["bench", "render", "--json", "--seconds", "0.2", "--size", "64x64"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    rows = doc["results"]
    assert {(r["backend"], r["size"]) for r in rows} == {("egl", "64x64"), ("osmesa", "64x64")}
    assert all(r["fps"] > 0 for r in rows)
    assert main(["bench", "render", "--seconds", "0.1", "--size", "32x32", "--backend", "egl"]) == 0
    assert "fps" in capsys.readouterr().out
