"""`facear bench real`: the pipeline on real talking-head clips against a peer's per-frame
reference (MediaPipe Face Landmarker, `NAME_mediapipe.jsonl` beside each `NAME.mp4`), per
profile x landmark backend, calibrated on the whole clip and uncalibrated.

The whole-clip calibration is two runs: the first plays the clip as the calibration take (a
calibration applies only once its take ends), the second plays it again with that calibration
loaded; only the second is compared. Uncalibrated is one run on the profile's built-in
defaults (the seed has none: "-"). Runs in this process, one clip decoded per run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from device.cli.cmd_bench import Bench, print_report, register_bench
from device.cli.cmd_compare import REF_SUFFIX, add_max_lag, figure, read_records
from device.core import agreement
from device.core.arkit import SEED_ARKIT
from device.core.errors import FaceARError, InputError

DEFAULT_PROFILES = ("seed", "default")
# The backends the accuracy question is about, those this build has (the mesh backend's
# module registers "mesh" in landmarks.LANDMARKERS).
BENCH_BACKENDS = ("dlib", "mesh")
MODES = ("calibrated", "uncalibrated")
ROWS = (*SEED_ARKIT, *agreement.ANGLES)
WHOLE_CLIP = 10**9  # frames in the calibration take of the calibrated runs


class UnknownChoice(FaceARError):
    """A --profile, --landmarks or --detector value this build does not have (EX_CONFIG)."""

    exit_code = 78


def default_clips() -> Path:
    """../shared/devdata/real_clips beside the repository (the development data)."""
    return Path(__file__).resolve().parents[3] / "shared" / "devdata" / "real_clips"


def _choices(spec: str, known: tuple[str, ...], what: str, flag: str) -> list[str]:
    names = [s.strip() for s in spec.split(",") if s.strip()]
    for n in names or [spec]:
        if n not in known:
            raise UnknownChoice(
                f"{flag}: unknown {what} {n!r}; expected one or more of "
                f"{', '.join(known)}, comma-separated"
            )
    return names


def find_clips(folder: Path) -> list[tuple[str, Path, Path]]:
    """(name, video, reference) for every NAME_mediapipe.jsonl with a NAME.* video beside it."""
    if not folder.is_dir():
        raise InputError(
            f"{folder}: no such folder (--clips: a folder of NAME.mp4 with "
            f"NAME{REF_SUFFIX} beside each)"
        )
    clips = []
    for ref in sorted(folder.glob("*" + REF_SUFFIX)):
        name = ref.name[: -len(REF_SUFFIX)]
        videos = [p for p in sorted(folder.glob(name + ".*")) if p.suffix != ".jsonl"]
        if videos:
            clips.append((name, videos[0], ref))
    if not clips:
        raise InputError(f"{folder}: no clip (expected NAME.mp4 with NAME{REF_SUFFIX} beside it)")
    return clips


def _cfg(profile: str, landmarks: str, detector: str | None) -> Any:
    from device.service import config

    return config.load(
        None,
        {
            "tracking.profile": profile,
            "tracking.landmarks": landmarks,
            "tracking.detector": detector,
        },
    )


def _play(
    cfg: Any, video: Path, calibration: Any = None, take: bool = False
) -> tuple[list[dict[str, Any]], Any, float]:
    """One run over `video`: its records, the calibration it ends with and frames/s.
    `take`: every frame is the calibration take."""
    from device.service.config import pipeline_for
    from device.tracking.pipeline import track_frames
    from device.tracking.sources import VideoFile

    camera = VideoFile(video)
    pipeline = pipeline_for(cfg, calibration)
    start = time.perf_counter()
    try:
        # a take longer than any clip: track_frames ends it after the last frame
        n = WHOLE_CLIP if take else None
        records = [r.to_json() for r in track_frames(pipeline, camera.frames(), n)]
    finally:
        camera.close()
    fps = len(records) / max(time.perf_counter() - start, 1e-9)
    return records, pipeline.calibration, fps


def run_clip(cfg: Any, video: Path, mode: str) -> tuple[list[dict[str, Any]] | None, float]:
    """Records to compare for one clip in `mode` (None: no weights in this mode), and the
    frames/s of its runs."""
    if mode == "uncalibrated":
        if cfg.tracking.profile == "seed":
            return None, float("nan")
        records, _, fps = _play(cfg, video)
        return records, fps
    _, calibration, fps1 = _play(cfg, video, take=True)
    if calibration is None:  # no face in the whole clip
        return None, fps1
    records, _, fps2 = _play(cfg, video, calibration)
    return records, 2 / (1 / fps1 + 1 / fps2)


def run_bench(
    clips: list[tuple[str, Path, Path]],
    profiles: list[str],
    backends: list[str],
    detector: str | None = None,
    max_lag: int = agreement.MAX_LAG,
) -> dict[str, Any]:
    refs = {name: read_records(ref) for name, _, ref in clips}
    configs = []
    for profile in profiles:
        for landmarks in backends:
            cfg = _cfg(profile, landmarks, detector)
            for mode in MODES:
                configs.append(_run_config(cfg, mode, clips, refs, max_lag))
    return {"clips_folder": str(clips[0][1].parent), "max_lag": max_lag, "configs": configs}


def _run_config(
    cfg: Any,
    mode: str,
    clips: list[tuple[str, Path, Path]],
    refs: dict[str, list[dict[str, Any]]],
    max_lag: int,
) -> dict[str, Any]:
    t = cfg.tracking
    label = f"{t.profile}/{t.landmarks}/{t.detector} {mode}"
    per_clip = []
    for i, (name, video, _) in enumerate(clips, 1):
        records, fps = run_clip(cfg, video, mode)
        if records is None:
            print(
                f"bench real: {label}: clip {i} of {len(clips)} {name}: no weights",
                file=sys.stderr,
                flush=True,
            )
            continue
        c = agreement.compare_clip(records, refs[name], max_lag=max_lag)
        per_clip.append({"name": name, "video": str(video), "fps": round(fps, 1), **c})
        print(
            f"bench real: {label}: clip {i} of {len(clips)} {name}, {len(records)} frames, "
            f"{fps:.1f} frames/s",
            file=sys.stderr,
            flush=True,
        )
    return {
        "profile": t.profile,
        "landmarks": t.landmarks,
        "detector": t.detector,
        "mode": mode,
        "clips": per_clip,
        "mean": agreement.summary(per_clip) if per_clip else None,
    }


def _mean_r(config: dict[str, Any], name: str) -> str:
    m = config["mean"]
    if m is None:
        return "-"
    fit = m["angles" if name in agreement.ANGLES else "shapes"].get(name)
    return figure(None if fit is None else fit["r"])


def _moving_r(config: dict[str, Any], name: str) -> str:
    """The mean r over the clips whose reference moves, with their number: "0.77 (1)"."""
    m = config["mean"]
    if m is None:
        return "-"
    fit = m["shapes"].get(name) or {}
    return f"{figure(fit.get('r_moving'))} ({fit.get('clips_moving', 0)})"


def _mean_difference(config: dict[str, Any], angle: str) -> str:
    """The mean over clips of the median-removed absolute difference, degrees."""
    m = config["mean"]
    return figure(None if m is None else m["angles"][angle]["difference"])


def format_table(report: dict[str, Any]) -> str:
    configs = report["configs"]
    heads = [
        (f"{c['profile']}/{c['landmarks']}", "cal" if c["mode"] == "calibrated" else "uncal")
        for c in configs
    ]
    colw = max(8, *(len(h[0]) for h in heads))
    width = max(len(n) for n in ROWS)
    n_clips = max((len(c["clips"]) for c in configs), default=0)
    lines = [
        f"mean over {n_clips} clips of the best-lag Pearson r against the reference "
        f"(lag +/-{report['max_lag']} frames; cal = calibrated on the whole clip); "
        "_diff: the angle's mean absolute difference in degrees, each side less its median",
        f"{'':<{width}}  " + "  ".join(f"{h[0]:>{colw}}" for h in heads),
        f"{'':<{width}}  " + "  ".join(f"{h[1]:>{colw}}" for h in heads),
    ]
    lines += [
        f"{n:<{width}}  " + "  ".join(f"{_mean_r(c, n):>{colw}}" for c in configs) for n in ROWS
    ]
    lines += [
        f"{a + '_diff':<{width}}  "
        + "  ".join(f"{_mean_difference(c, a):>{colw}}" for c in configs)
        for a in agreement.ANGLES
    ]
    lines.append(
        f"the same over only the clips whose reference moves (range >= "
        f"{agreement.MOVING_RANGE:g} over the clip), with their number:"
    )
    lines += [
        f"{n:<{width}}  " + "  ".join(f"{_moving_r(c, n):>{colw}}" for c in configs)
        for n in SEED_ARKIT
    ]
    undefined = sum(
        m["undefined"]
        for c in configs
        if c["mean"]
        for g in ("seed_shapes", "angles")
        for m in c["mean"][g].values()
    )
    if undefined:
        lines.append(f"({undefined} clip figures undefined, a side constant: left out of means)")
    return "\n".join(lines)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from device.tracking.detect import DETECTORS
    from device.tracking.landmarks import LANDMARKERS

    have = [b for b in BENCH_BACKENDS if b in LANDMARKERS]
    p.add_argument(
        "--clips",
        metavar="DIR",
        help="folder of NAME.mp4 with NAME_mediapipe.jsonl beside each "
        "(default: ../shared/devdata/real_clips beside the repository)",
    )
    p.add_argument(
        "--profile",
        default=",".join(DEFAULT_PROFILES),
        metavar="P,...",
        help=f"profiles, comma-separated (default {','.join(DEFAULT_PROFILES)})",
    )
    p.add_argument(
        "--landmarks",
        default=",".join(have),
        metavar="B,...",
        help=f"landmark backends, comma-separated: any of {', '.join(LANDMARKERS)} "
        f"(default {','.join(have)})",
    )
    p.add_argument(
        "--detector",
        metavar="D",
        help=f"face detector for every run: one of {', '.join(DETECTORS)} "
        "(default: the config's default)",
    )
    add_max_lag(p)
    p.add_argument("--max-clips", type=int, metavar="N", help="only the first N clips (by name)")
    p.add_argument("--only", metavar="NAME,...", help="only these clips (names without .mp4)")


def run(args: argparse.Namespace) -> int:
    from device.config import ConfigError
    from device.core.profiles import PROFILES
    from device.tracking.detect import DETECTORS
    from device.tracking.landmarks import LANDMARKERS

    profiles = _choices(args.profile, PROFILES, "profile", "--profile")
    backends = _choices(args.landmarks, LANDMARKERS, "landmark backend", "--landmarks")
    if args.detector is not None:
        _choices(args.detector, DETECTORS, "detector", "--detector")
    if args.max_lag < 0:
        raise ConfigError("--max-lag", args.max_lag, "an integer >= 0")
    if args.max_clips is not None and args.max_clips < 1:
        raise ConfigError("--max-clips", args.max_clips, "an integer >= 1")
    clips = find_clips(Path(args.clips) if args.clips else default_clips())
    if args.only:
        wanted = [s.strip() for s in args.only.split(",") if s.strip()]
        missing = sorted(set(wanted) - {c[0] for c in clips})
        if missing:
            raise InputError(f"--only: no clip {', '.join(missing)} in {clips[0][1].parent}")
        clips = [c for c in clips if c[0] in wanted]
    if args.max_clips is not None:
        clips = clips[: args.max_clips]
    report = run_bench(clips, profiles, backends, args.detector, args.max_lag)
    return print_report(report, args.json, format_table)


register_bench(
    Bench(
        "real",
        "the profiles x landmark backends on real clips against a peer's reference "
        "(MediaPipe): mean best-lag Pearson per seed shape and head angle, calibrated on the "
        "whole clip and uncalibrated",
        add_arguments,
        run,
    )
)
