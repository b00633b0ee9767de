"""`facear compare` and `facear bench real`: the lagged Pearson maths on known signals, the
command on hand-made JSON Lines pairs (as a user runs it), and the bench on one real clip."""

import contextlib
import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import need_shared

from device.cli import cmd_compare
from device.core import agreement

FACEAR = [sys.executable, "-m", "device"]


def facear(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*FACEAR, *args], capture_output=True, text=True, timeout=300)


def facear_here(*args: str) -> subprocess.CompletedProcess:
    """The same command line in this process (no interpreter start-up: quicker)."""
    from device.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(list(args))
    return subprocess.CompletedProcess(args, rc, out.getvalue(), err.getvalue())


def noise(n: int, seed: int) -> np.ndarray:
    """White noise: a shift of one frame already decorrelates it, so only the right lag fits."""
    return np.random.default_rng(seed).normal(size=n)


# -- the maths --------------------------------------------------------------------------------


@pytest.mark.parametrize("lag", [3, -2, 0, 5])
def test_a_known_lag_is_found_with_r_one(lag: int) -> None:
    ref = noise(120, 1)
    ours = np.roll(ref, lag)  # ours[i + lag] = ref[i]: ours late by `lag`
    fit = agreement.best_lag_pearson(ours, ref)
    assert fit.lag == lag
    assert fit.r == pytest.approx(1.0, abs=1e-9)
    assert fit.pairs == 120 - abs(lag)
    if lag:  # unshifted, the two barely agree: the search, not luck, found r = 1
        assert abs(agreement.best_lag_pearson(ours, ref, max_lag=0).r) < 0.3


def test_a_lag_beyond_the_search_is_not_found() -> None:
    ref = noise(200, 2)
    fit = agreement.best_lag_pearson(np.roll(ref, 7), ref, max_lag=5)
    assert fit.r < 0.3 and fit.lag != 7


def test_scale_and_offset_do_not_matter_but_the_sign_does() -> None:
    ref = noise(100, 3)
    assert agreement.best_lag_pearson(0.2 * ref + 5, ref).r == pytest.approx(1.0)
    assert agreement.best_lag_pearson(-ref, ref, max_lag=0).r == pytest.approx(-1.0)


def test_a_constant_side_has_no_r() -> None:
    ref = noise(50, 4)
    for const in (np.zeros(50), np.full(50, 0.3)):
        assert agreement.best_lag_pearson(const, ref) == agreement.LagFit(None, None, 0)
        assert agreement.best_lag_pearson(ref, const).r is None
    assert agreement.best_lag_pearson([1.0, 2.0], [2.0, 4.0]).r is None  # too few pairs


def test_missing_frames_are_left_out_not_zeroed() -> None:
    ref = noise(150, 5)
    ours = np.roll(ref, 2)
    gaps = np.random.default_rng(6).random(150) < 0.25
    ours[gaps] = np.nan  # no face on a quarter of our frames
    ref_gappy = ref.copy()
    ref_gappy[:10] = np.nan
    fit = agreement.best_lag_pearson(ours, ref_gappy)
    assert fit.lag == 2 and fit.r == pytest.approx(1.0)
    expected = int((~np.isnan(ours[2:]) & ~np.isnan(ref_gappy[:-2])).sum())
    assert fit.pairs == expected < 148


def test_means_leave_undefined_clips_out_and_count_them() -> None:
    clips = [
        {"shapes": {"jawOpen": {"r": 0.9}, "eyeBlinkLeft": {"r": None}}, "angles": {}},
        {"shapes": {"jawOpen": {"r": 0.5}, "eyeBlinkLeft": {"r": 0.4}}, "angles": {}},
    ]
    m = agreement.mean_over_clips(clips, "shapes")
    assert m["jawOpen"]["r"] == pytest.approx(0.7)
    assert (m["jawOpen"]["clips"], m["jawOpen"]["undefined"]) == (2, 0)
    assert m["eyeBlinkLeft"]["r"] == pytest.approx(0.4)
    assert (m["eyeBlinkLeft"]["clips"], m["eyeBlinkLeft"]["undefined"]) == (1, 1)


def test_a_reference_that_never_moves_is_left_out_of_the_moving_mean() -> None:
    """A clip whose peer holds a shape flat (its weight's range under MOVING_RANGE) gives an r
    of the peer's noise: the plain mean keeps it, the moving mean leaves it out."""
    n = 100
    moving = 0.5 + 0.4 * np.sin(np.arange(n) / 5)  # an expression pulled and let go
    flat = 0.01 + 0.001 * noise(n, 7)  # the Obama clip's brows: a span of thousandths
    ours = np.concatenate([moving, -flat])  # follows the first clip, not the second's noise

    def records(values: np.ndarray) -> list[dict]:
        return [
            {"frame": i, "face": True, "weights": {"browOuterUpLeft": float(v)}}
            for i, v in enumerate(values)
        ]

    clips = [
        agreement.compare_clip(records(ours[:n]), records(moving)),
        agreement.compare_clip(records(ours[n:]), records(flat)),
    ]
    fits = [c["shapes"]["browOuterUpLeft"] for c in clips]
    assert fits[0]["ref_range"] == pytest.approx(0.8, abs=0.01)
    assert fits[1]["ref_range"] < agreement.MOVING_RANGE
    m = agreement.summary(clips)["seed_shapes"]["browOuterUpLeft"]
    assert m["r"] == pytest.approx((fits[0]["r"] + fits[1]["r"]) / 2)
    assert m["r_moving"] == pytest.approx(fits[0]["r"]) and m["clips_moving"] == 1
    assert m["r_moving"] > m["r"]
    assert [cmd_compare.cell(f) for f in fits] == [
        f"{fits[0]['r']:.2f}@{fits[0]['lag']:+d}",
        f"{fits[1]['r']:.2f}@{fits[1]['lag']:+d}~",  # marked: the peer's noise
    ]


# -- the command on hand-made files -----------------------------------------------------------


def write_pair(folder: Path, name: str, seed: int, lag: int = 3) -> tuple[Path, Path]:
    """A track and a reference of 80 frames: jawOpen lagged by `lag` in ours, mouthSmileLeft
    unshifted, eyeBlinkLeft constant in the reference, pitch negated in the reference, our
    yaw 10 degrees off the reference's (a zero of its own); our frames 40-44 have no face
    (with garbage values a careless reader would use)."""
    n = 80
    jaw, smile, pitch, yaw = (noise(n, seed + k) for k in range(4))
    track, ref = [], []
    for i in range(n):
        face = not 40 <= i < 45
        j = jaw[(i - lag) % n]
        track.append(
            {
                "frame": i,
                "t": i / 30,
                "face": face,
                "weights": {
                    "jawOpen": j if face else 99.0,
                    "mouthSmileLeft": smile[i],
                    "eyeBlinkLeft": i % 7,
                    "cheekPuff": 0.1 * i,
                },
                "rotation": {
                    "pitch": pitch[i] if face else None,
                    "yaw": yaw[i] + 10,
                    "roll": 0.01 * i,
                },
                "calibrated": True,
            }
        )
        ref.append(
            {
                "frame": i,
                "t": i / 30,
                "face": True,
                "weights": {
                    "jawOpen": 2 * jaw[i],
                    "mouthSmileLeft": smile[i] + 1,
                    "eyeBlinkLeft": 0.0,
                    "noseSneerLeft": 0.0,
                },
                "rotation": {"pitch": -pitch[i], "yaw": yaw[i], "roll": 0.5},
            }
        )
    folder.mkdir(parents=True, exist_ok=True)
    tp, rp = folder / f"{name}.jsonl", folder / f"{name}_mediapipe.jsonl"
    tp.write_text("".join(json.dumps(r) + "\n" for r in track))
    rp.write_text("".join(json.dumps(r) + "\n" for r in ref))
    return tp, rp


def test_compare_finds_the_lag_flips_pitch_and_marks_constants(tmp_path: Path) -> None:
    tp, rp = write_pair(tmp_path, "clip", seed=10)
    done = facear("compare", str(tp), str(rp), "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    (clip,) = report["clips"]
    shapes = clip["shapes"]
    assert set(shapes) == {"jawOpen", "mouthSmileLeft", "eyeBlinkLeft"}  # the names in both
    assert shapes["jawOpen"]["lag"] == 3 and shapes["jawOpen"]["r"] == pytest.approx(1.0)
    assert shapes["jawOpen"]["pairs"] == 77 - 5  # our faceless frames left out
    assert shapes["mouthSmileLeft"]["lag"] == 0
    assert shapes["eyeBlinkLeft"]["r"] is None  # constant in the reference
    assert clip["angles"]["pitch"]["r"] == pytest.approx(1.0)  # sign flipped back
    assert clip["angles"]["pitch"]["lag"] == 0
    assert clip["angles"]["yaw"]["r"] == pytest.approx(1.0)
    assert clip["angles"]["roll"]["r"] is None
    assert report["mean"]["shapes"]["eyeBlinkLeft"]["undefined"] == 1
    # degrees apart, each less its median: the same turns at another zero are 0 apart
    assert clip["angles"]["pitch"]["difference"] == pytest.approx(0.0, abs=1e-9)
    assert clip["angles"]["yaw"]["difference"] == pytest.approx(0.0, abs=1e-9)
    ours = 0.01 * np.array([i for i in range(80) if not 40 <= i < 45])
    assert clip["angles"]["roll"]["difference"] == pytest.approx(
        np.mean(np.abs(ours - np.median(ours)))
    )
    assert report["mean"]["angles"]["roll"]["difference"] == clip["angles"]["roll"]["difference"]

    table = facear_here("compare", str(tp), str(rp)).stdout
    rows = {line.split()[0]: line.split()[1:] for line in table.splitlines()[2:]}
    assert rows["jawOpen"][0] == "1.00@+3"
    assert rows["jawOpen"][-1] == "1.00"  # its reference moves: in the "moving" mean too
    assert rows["eyeBlinkLeft"][:3] == ["-", "-", "1"]  # cell, mean, undefined count
    assert rows["pitch"][0] == "1.00@+0"
    assert "head angles, mean absolute difference in degrees" in table
    assert rows["pitch_diff"][0] == "0.00" and rows["roll_diff"][0] != "0.00"
    assert "seed shapes (mean r over clips): jawOpen 1.00, mouthSmileLeft 1.00" in table


def test_compare_pairs_folders_by_name_and_averages(tmp_path: Path) -> None:
    write_pair(tmp_path / "track", "a", seed=20, lag=3)
    write_pair(tmp_path / "track", "b", seed=30, lag=-1)
    ref = tmp_path / "ref"
    ref.mkdir()
    for name in ("a", "b"):
        (tmp_path / "track" / f"{name}_mediapipe.jsonl").rename(ref / f"{name}_mediapipe.jsonl")
    (ref / "c_mediapipe.jsonl").write_text((ref / "a_mediapipe.jsonl").read_text())
    # b's smile disagrees: the mean is the mean of the two clips' figures
    b = ref / "b_mediapipe.jsonl"
    recs = [json.loads(line) for line in b.read_text().splitlines()]
    other = noise(len(recs), 99)
    for rec, v in zip(recs, other, strict=True):
        rec["weights"]["mouthSmileLeft"] = v
    b.write_text("".join(json.dumps(r) + "\n" for r in recs))

    done = facear_here(
        "compare", str(tmp_path / "track"), str(ref), "--json", "--shapes", "jawOpen,mouthSmileLeft"
    )
    assert done.returncode == 0, done.stderr
    assert "c_mediapipe.jsonl: no" in done.stderr and "skipped" in done.stderr
    report = json.loads(done.stdout)
    by_name = {c["name"]: c for c in report["clips"]}
    assert sorted(by_name) == ["a", "b"]
    assert by_name["a"]["shapes"]["jawOpen"]["lag"] == 3
    assert by_name["b"]["shapes"]["jawOpen"]["lag"] == -1
    assert set(by_name["a"]["shapes"]) == {"jawOpen", "mouthSmileLeft"}
    smile = [by_name[n]["shapes"]["mouthSmileLeft"]["r"] for n in ("a", "b")]
    assert smile[0] == pytest.approx(1.0) and abs(smile[1]) < 0.5
    mean = report["mean"]["shapes"]["mouthSmileLeft"]
    assert mean["r"] == pytest.approx(sum(smile) / 2) and mean["clips"] == 2


def test_compare_bad_input_names_the_file_and_line(tmp_path: Path) -> None:
    tp, rp = write_pair(tmp_path, "clip", seed=40)
    lines = rp.read_text().splitlines()
    lines[4] = '{"frame": 4, "face": "yes", "weights": {}}'
    rp.write_text("\n".join(lines) + "\n")
    done = facear_here("compare", str(tp), str(rp))
    assert done.returncode == 2
    assert f"{rp}:5:" in done.stderr and '"face"' in done.stderr
    tp.write_text('{"frame": 0, "face": true\n')
    done = facear_here("compare", str(tp), str(rp))
    assert done.returncode == 2 and f"{tp}:1: not JSON" in done.stderr
    done = facear_here("compare", str(tmp_path / "nope.jsonl"), str(rp))
    assert done.returncode == 2 and "nope.jsonl: no such file" in done.stderr
    done = facear_here("compare", str(tmp_path), str(rp))
    assert done.returncode == 2 and "two files or two folders" in done.stderr
    done = facear_here("compare", str(tp), str(rp), "--shapes", "jawOpen,smile")
    assert done.returncode == 78 and "--shapes" in done.stderr


# -- the bench on one real clip ---------------------------------------------------------------


@pytest.mark.slow  # a real clip through every profile
def test_bench_real_on_one_real_clip() -> None:
    clips = need_shared("devdata", "real_clips")
    done = facear_here("bench", "real", "--clips", str(clips), "--only", "lp_d0", "--json")
    assert done.returncode == 0, done.stderr
    assert "clip 1 of 1 lp_d0, 78 frames" in done.stderr  # progress
    configs = {(c["profile"], c["mode"]): c for c in json.loads(done.stdout)["configs"]}
    assert set(configs) == {
        (p, m) for p in ("seed", "default") for m in ("calibrated", "uncalibrated")
    }
    assert configs["seed", "uncalibrated"]["mean"] is None  # the seed has no built-in defaults
    for key in (("seed", "calibrated"), ("default", "calibrated"), ("default", "uncalibrated")):
        (clip,) = configs[key]["clips"]
        assert clip["name"] == "lp_d0" and clip["frames_both_face"] >= 70
        # this clip opens the jaw and smiles widely: every run must follow it
        assert clip["shapes"]["jawOpen"]["r"] > 0.8, key
        assert clip["shapes"]["mouthSmileLeft"]["r"] > 0.8, key
        assert abs(clip["shapes"]["jawOpen"]["lag"]) <= 5
        # the peer's smile spans most of the scale here, its brows a tenth of it
        assert clip["shapes"]["mouthSmileLeft"]["ref_range"] > 0.5
        assert clip["shapes"]["browOuterUpLeft"]["ref_range"] < agreement.MOVING_RANGE
        seed_means = configs[key]["mean"]["seed_shapes"]
        assert seed_means["mouthSmileLeft"]["clips_moving"] == 1
        assert seed_means["browOuterUpLeft"]["clips_moving"] == 0
        assert seed_means["browOuterUpLeft"]["r_moving"] is None
    assert configs["default", "calibrated"]["mean"]["angles"]["yaw"]["r"] > 0.6


def test_bench_real_refuses_a_backend_this_build_lacks(tmp_path: Path) -> None:
    done = facear_here("bench", "real", "--clips", str(tmp_path), "--landmarks", "dlib,nosuch")
    assert done.returncode == 78
    assert "unknown landmark backend 'nosuch'" in done.stderr
    done = facear_here("bench", "real", "--clips", str(tmp_path))
    assert done.returncode == 2 and "no clip" in done.stderr
