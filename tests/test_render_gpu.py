"""The GPU blendshape evaluation against the numpy reference, the pictures it makes, and
the two offscreen backends."""

import os
from pathlib import Path

import numpy as np
import pytest
from helpers import in_ci

from headless_render.blendshapes import evaluate_cpu, rotation_matrix
from headless_render.context import BACKENDS, ContextError, create_context, probe
from headless_render.procedural import builtin_face
from headless_render.renderer import Renderer

GOLDEN = Path(__file__).parent / "data" / "render"
POSES = [
    ({}, (0, 0, 0)),
    ({"jawOpen": 1.0}, (0, 0, 0)),
    (
        {"jawOpen": 0.6, "mouthSmileLeft": 1.0, "eyeBlinkRight": 0.5, "browOuterUpLeft": 0.8},
        (10, -20, 5),
    ),
    (
        {"eyeLookUpLeft": 1.0, "cheekPuff": 0.7, "mouthPucker": -0.3, "tongueOut": 1.0},
        (-15, 30, -8),
    ),
    (
        {
            n: 0.3
            for n in (
                "jawOpen",
                "mouthFunnel",
                "browInnerUp",
                "eyeWideLeft",
                "noseSneerRight",
                "mouthLeft",
                "eyeSquintRight",
            )
        },
        (0, 45, 0),
    ),
]


@pytest.fixture(scope="module")
def rig():
    return builtin_face()


@pytest.fixture(scope="module", params=BACKENDS)
def renderer(request, rig):
    try:
        r = Renderer(rig, (160, 160), request.param)
    except ContextError as e:
        pytest.fail(f"{request.param}: {e}")
    yield r
    r.release()


def test_both_backends_give_a_gl33_context():
    for b in BACKENDS:
        info = probe(b)
        assert info["ok"], info
        assert info["backend"] == b
        assert info["renderer"]
    gl = create_context("auto")
    try:
        assert gl.backend == "egl"
        assert gl.ctx.version_code >= 330
    finally:
        gl.release()


def test_unknown_backend_is_refused():
    with pytest.raises(ValueError):
        create_context("vulkan")


@pytest.mark.parametrize("pose", range(len(POSES)))
def test_gpu_deformation_matches_numpy(renderer, rig, pose):
    weights, rot = POSES[pose]
    gp, gn = renderer.deform(weights, rot)
    cp, cn = evaluate_cpu(rig, weights, rot)
    assert gp.shape == cp.shape == (rig.vertex_count, 3)
    assert np.abs(gp - cp).max() < 1e-4
    assert np.abs(gn - cn).max() < 1e-4
    assert np.allclose(np.linalg.norm(gn, axis=1), 1, atol=1e-4)


def test_cpu_reference_is_the_formula(rig):
    """f = b0 + sum w_k (b_k - b0), rotated about the pivot, with the tracker's signs."""
    w = {"jawOpen": 0.7, "mouthSmileLeft": 0.2}
    pos, _ = evaluate_cpu(rig, w)
    idx = rig.index
    expect = (
        rig.positions + 0.7 * rig.deltas[idx["jawOpen"]] + 0.2 * rig.deltas[idx["mouthSmileLeft"]]
    )
    assert np.allclose(pos, expect, atol=1e-6)
    # yaw > 0 turns the nose to +x (image right), pitch > 0 nose up, roll > 0 clockwise
    nose = np.array([0, 0, 1.0])
    assert (rotation_matrix(0, 30, 0) @ nose)[0] > 0.4
    assert (rotation_matrix(30, 0, 0) @ nose)[1] > 0.4
    up = np.array([0, 1.0, 0])
    assert (rotation_matrix(0, 0, 30) @ up)[0] > 0.4  # top of the head to the right


def test_jaw_open_changes_the_mouth_and_nothing_far_from_it(rig):
    r = Renderer(rig, (240, 240), "egl")
    try:
        neutral = r.render({}).astype(int)
        jaw = r.render({"jawOpen": 1.0}).astype(int)
        # where the mouth and chin project: rig-space box through the renderer's camera
        sk = rig.parts["skin"]
        d = rig.deltas[rig.index["jawOpen"]]
        moved = np.linalg.norm(d, axis=1) > 1e-3
        assert moved[sk.start : sk.start + sk.count].any()
    finally:
        r.release()
    diff = np.abs(jaw - neutral).sum(axis=2) > 24
    ys, xs = np.nonzero(diff)
    assert len(ys) > 500, "jawOpen should change many pixels"
    h, w = diff.shape
    # everything that changed is the mouth and the jaw below it (its outline moves, up the
    # cheeks toward the hinge): nothing in the upper half (eyes, brows, forehead, hair),
    # nothing outside the lower face
    assert ys.min() >= 0.5 * h, ys.min()
    assert xs.min() > 0.2 * w and xs.max() < 0.8 * w, (xs.min(), xs.max())
    assert not diff[: int(0.5 * h)].any()
    mouth = diff[int(0.62 * h) : int(0.8 * h), int(0.4 * w) : int(0.6 * w)]
    assert mouth.mean() > 0.5, mouth.mean()
    # the open mouth is dark inside
    centre = jaw[int(0.70 * h) : int(0.74 * h), int(0.47 * w) : int(0.53 * w)]
    assert (
        centre.mean()
        < neutral[int(0.70 * h) : int(0.74 * h), int(0.47 * w) : int(0.53 * w)].mean() - 40
    )


def test_each_seed_shape_moves_its_own_side(rig):
    """ARKit Left is the face's own left: +x, the viewer's right."""
    cases = {
        "browOuterUpLeft": 1,
        "browOuterUpRight": -1,
        "mouthSmileLeft": 1,
        "mouthSmileRight": -1,
        "eyeBlinkLeft": 1,
        "eyeBlinkRight": -1,
    }
    for name, side in cases.items():
        d = np.linalg.norm(rig.deltas[rig.index[name]], axis=1)
        x = rig.positions[:, 0]
        assert d[x * side > 0.05].sum() > 20 * d[x * side < -0.05].sum(), name
    assert np.linalg.norm(rig.deltas[rig.index["jawOpen"]], axis=1).max() > 0.2


# Each golden image's regions, [y0:y1, x0:x1] in its 192x192 pixels, measured by hand on
# the images (where each shape moves pixels): a wrong eye, brow or mouth shows in its box.
REGIONS = {
    "neutral": {
        "left eye": (56, 82, 100, 134),
        "right eye": (56, 82, 58, 92),
        "left brow": (40, 60, 100, 146),
        "right brow": (40, 60, 46, 92),
        "mouth": (100, 140, 70, 122),
    },
    "jaw-smile-turn": {
        "left eye": (52, 78, 128, 152),
        "right eye": (50, 77, 86, 122),
        "left brow": (38, 56, 128, 156),
        "right brow": (38, 56, 68, 122),
        "mouth": (88, 144, 90, 160),
    },
}
# Mean |difference| (0..255 per channel) allowed in one region. EGL and OSMesa on this
# machine's llvmpipe match the golden images exactly (0.00 in every region); the wrong faces of
# test_the_golden_comparison_sees_a_wrong_face differ by 3.9 or more where they are wrong:
# 1.0 leaves room for another llvmpipe's rounding and edge smoothing, and no more.
REGION_TOLERANCE = 1.0
TURN_POSE = (
    {"jawOpen": 0.5, "mouthSmileLeft": 1, "mouthSmileRight": 1, "eyeBlinkLeft": 1},
    (5, 25, 0),
)


def region_differences(name: str, img: np.ndarray) -> dict[str, float]:
    """Mean |img - golden| over the whole image and in each of the golden's regions."""
    import cv2

    ref = cv2.imread(str(GOLDEN / f"{name}.png"))[:, :, ::-1].astype(int)
    diff = np.abs(ref - img.astype(int))
    out = {"whole": float(diff.mean())}
    for region, (y0, y1, x0, x1) in REGIONS[name].items():
        out[region] = float(diff[y0:y1, x0:x1].mean())
    return out


def wrong_regions(name: str, img: np.ndarray) -> list[str]:
    """The regions where `img` is not the golden image (none: it matches)."""
    diffs = region_differences(name, img)
    return [r for r, d in diffs.items() if r != "whole" and d >= REGION_TOLERANCE]


def _golden(name: str, img: np.ndarray) -> None:
    import cv2

    path = GOLDEN / f"{name}.png"
    if os.environ.get("FACEAR_UPDATE_GOLDEN") or not path.exists():
        if in_ci() and not path.exists():
            pytest.fail(f"golden image {path} missing")
        cv2.imwrite(str(path), img[:, :, ::-1])
    diffs = region_differences(name, img)
    assert not wrong_regions(name, img), diffs
    assert diffs["whole"] < REGION_TOLERANCE, diffs


@pytest.mark.parametrize("backend", BACKENDS)
def test_golden_images(rig, backend):
    r = Renderer(rig, (192, 192), backend)
    try:
        _golden("neutral", r.render({}))
        _golden("jaw-smile-turn", r.render(*TURN_POSE))
    finally:
        r.release()


def _without(weights: dict, *names: str) -> dict:
    return {k: v for k, v in weights.items() if k not in names}


def test_the_golden_comparison_sees_a_wrong_face(rig):
    """Faces a broken renderer or name map would draw, each caught in the region where it
    is wrong; the right face passes."""
    turn, rot = TURN_POSE
    wrong = {  # name: (golden, weights, rotation, the regions that must be flagged)
        "left blink dropped": ("jaw-smile-turn", _without(turn, "eyeBlinkLeft"), rot, {"left eye"}),
        "blink on the other eye": (
            "jaw-smile-turn",
            {**_without(turn, "eyeBlinkLeft"), "eyeBlinkRight": 1},
            rot,
            {"left eye", "right eye"},
        ),
        "smile dropped": (
            "jaw-smile-turn",
            _without(turn, "mouthSmileLeft", "mouthSmileRight"),
            rot,
            {"mouth"},
        ),
        "left smile dropped": ("jaw-smile-turn", _without(turn, "mouthSmileLeft"), rot, {"mouth"}),
        "a brow raised": ("jaw-smile-turn", {**turn, "browOuterUpLeft": 1}, rot, {"left brow"}),
        "neutral, one blink": ("neutral", {"eyeBlinkLeft": 1}, (0, 0, 0), {"left eye"}),
        "neutral, one smile": ("neutral", {"mouthSmileRight": 1}, (0, 0, 0), {"mouth"}),
        "neutral, a brow down": ("neutral", {"browDownRight": 1}, (0, 0, 0), {"right brow"}),
    }
    r = Renderer(rig, (192, 192), "auto")
    try:
        print()
        for golden, weights, rotation in (
            ("neutral", {}, (0, 0, 0)),
            ("jaw-smile-turn", *TURN_POSE),
        ):
            img = r.render(weights, rotation)
            print(f"right face ({golden}): " + _figures(region_differences(golden, img)))
            assert not wrong_regions(golden, img), region_differences(golden, img)
        sheet = []
        for what, (golden, weights, rotation, where) in wrong.items():
            img = r.render(weights, rotation)
            sheet.append(img)
            print(f"{what}: " + _figures(region_differences(golden, img)))
            flagged = set(wrong_regions(golden, img))
            assert where <= flagged, (what, region_differences(golden, img))
    finally:
        r.release()
    if os.environ.get("FACEAR_E2E_OUT"):  # the wrong faces, left to right, to look at
        import cv2

        out = Path(os.environ["FACEAR_E2E_OUT"]) / "golden-wrong-faces.png"
        cv2.imwrite(str(out), np.hstack(sheet)[:, :, ::-1])


def _figures(diffs: dict[str, float]) -> str:
    return ", ".join(f"{k} {v:.2f}" for k, v in diffs.items())


def test_renderer_resize_and_sizes(rig):
    r = Renderer(rig, (64, 48), "osmesa", samples=0)
    try:
        assert r.render({}).shape == (48, 64, 3)
        r.resize((50, 90))
        img = r.render({})
        assert img.shape == (90, 50, 3)
        assert img.std() > 5  # a face, not a flat background
        with pytest.raises(ValueError):
            r.resize((0, 10))
    finally:
        r.release()


def test_two_contexts_in_one_process(rig):
    a = Renderer(rig, (64, 64), "egl")
    b = Renderer(rig, (64, 64), "osmesa")
    try:
        ia, ib = a.render({"jawOpen": 1}), b.render({"jawOpen": 1})
        assert np.abs(ia.astype(int) - ib.astype(int)).mean() < 2
    finally:
        a.release()
        b.release()


def test_antialias_modes(rig):
    imgs = {}
    for aa in ("msaa", "fxaa", "none"):
        r = Renderer(rig, (128, 128), "egl", antialias=aa)
        try:
            assert r.antialias == aa
            imgs[aa] = r.render({"jawOpen": 0.5}).astype(int)
        finally:
            r.release()
    assert np.abs(imgs["msaa"] - imgs["none"]).mean() < 3
    assert np.abs(imgs["fxaa"] - imgs["none"]).mean() < 3
    # smoothing changes edge pixels only, and MSAA changes them from the aliased ones
    assert np.abs(imgs["msaa"] - imgs["none"]).max() > 30
    r = Renderer(rig, (32, 32), "egl")
    try:  # llvmpipe: MSAA would cost several times the frame, so auto takes FXAA
        assert r.antialias == ("fxaa" if "llvmpipe" in r.gl.renderer else "msaa")
    finally:
        r.release()
    with pytest.raises(ValueError):
        Renderer(rig, (32, 32), "egl", antialias="ssaa")
