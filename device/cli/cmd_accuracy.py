"""`facear accuracy`: the pipeline against the synthetic video's ground truth."""

import argparse
import json
import logging
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from device.cli.args import add_tracking_args, tracking_overrides
from device.core.progress import Progress
from device.service import config
from device.service.config import pipeline_for
from device.tracking.pipeline import track_frames
from device.tracking.sources import VideoFile
from hw_sim import evaluate, synth

log = logging.getLogger("facear.accuracy")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "accuracy",
        help="measure weights and landmarks against the synthetic video's ground truth",
        description="Calibrates on the synthetic video's calibration take (--calibrate-frames "
        "up to the end of that take), then scores the test take per shape: Spearman over the "
        "frames where the shape is driven, Pearson over all test frames, and cross-talk (mean "
        "weight where another shape is driven and this one is not), with the weights aligned for "
        "the pipeline's delay (the frame shift that fits best, reported); and the landmark "
        "error in "
        "% of the inter-ocular distance.",
    )
    p.add_argument(
        "--video",
        metavar="FILE.mkv",
        help="a `facear synth` calib-test video (default: generate one, cached)",
    )
    p.add_argument(
        "--scenario",
        choices=("calib-test", "all-shapes", "more-shapes"),
        default="calib-test",
        help="generated video: the seed's 7 shapes, all 29 scripted shapes, or the 14 beyond "
        "them (lip rolls and shrugs, nose sneers, eye gazes)",
    )
    p.add_argument(
        "--people",
        choices=("derive", "report"),
        help="run over that half of the people of the faces folder instead of the astronaut "
        "(videos generated once, cached): per-person and pooled per-shape Spearman on driven "
        "frames, cross-talk, the largest change of each seed shape under pure roll, yaw and "
        "pitch (the head scenario, calibrated on the scenario's take) and the head-angle error",
    )
    p.add_argument("--limit", type=int, metavar="N", help="with --people: the first N only")
    p.add_argument(
        "--faces",
        metavar="DIR",
        help="the faces folder (default: $FACEAR_FACES, else ../shared/devdata/faces "
        "beside the repository)",
    )
    p.add_argument(
        "--uncalibrated",
        action="store_true",
        help="skip the calibration take: score the profile's built-in defaults (the default "
        "profile only; the seed has no weights before its take)",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    add_tracking_args(p)
    p.set_defaults(func=run)


def _track(
    cfg: config.Config, video: Path, calib_end: int | None = None, calibration: Any = None
) -> tuple[list[dict[str, Any]], Any]:
    """The records of `video` and the pipeline's calibration after it."""
    camera = VideoFile(video)
    pipeline = pipeline_for(cfg, calibration)
    progress = Progress(f"accuracy {video.name}", camera.frame_count)
    try:
        stream = track_frames(pipeline, camera.frames(), calib_end)
        records = [r.to_json() for r in progress.wrap(stream)]
    finally:
        camera.close()
    return records, pipeline.calibration


def measure(cfg: config.Config, video: Path, calibrate: bool = True) -> dict[str, Any]:
    """Track `video` (calibrating on its calibration take, unless not `calibrate`) and score
    it against its truth."""
    truth = synth.load_truth(synth.truth_path(video))
    calib_end = truth["takes"]["calibration"][1] if calibrate else None
    records, _ = _track(cfg, video, calib_end)
    lag = evaluate.estimate_lag(records, truth)
    return {
        "video": str(video),
        "profile": cfg.tracking.profile,
        "detector": cfg.tracking.detector,
        "landmarks": cfg.tracking.landmarks,
        "calibrated": calibrate,
        "frames": len(records),
        "lag_frames": lag,
        "shapes": [asdict(s) for s in evaluate.shape_scores(records, truth, lag=lag)],
        "undriven_p95": evaluate.undriven_weights(records, truth, lag=lag),
        "landmark_error": evaluate.landmark_error(records, truth),
    }


def measure_person(
    cfg: config.Config, video: Path, head: Path, calibrate: bool = True
) -> tuple[dict[str, Any], dict[str, evaluate.ShapeSamples]]:
    """One person: `video` (a calibration-then-test scenario) scored as `measure` does, and
    the head scenario `head` tracked with the calibration it made: weight changes under the
    sweeps and the head-angle error. Also the shape samples, to pool."""
    truth = synth.load_truth(synth.truth_path(video))
    records, calibration = _track(
        cfg, video, truth["takes"]["calibration"][1] if calibrate else None
    )
    lag = evaluate.estimate_lag(records, truth)
    head_truth = synth.load_truth(synth.truth_path(head))
    head_records, _ = _track(cfg, head, calibration=calibration if calibrate else None)
    result = {
        "person": truth["person"],
        "split": truth["split"],
        "photo_pose": truth["photo_pose"],
        "video": str(video),
        "head_video": str(head),
        "lag_frames": lag,
        "shapes": [asdict(s) for s in evaluate.shape_scores(records, truth, lag=lag)],
        "head_face_share": sum(bool(r["face"]) for r in head_records) / max(1, len(head_records)),
        "head_leakage": evaluate.head_leakage(head_records, head_truth, lag),
        "head_pose_error": evaluate.head_pose_error(head_records, head_truth, lag),
        "landmark_error": evaluate.landmark_error(records, truth),
    }
    return result, evaluate.shape_samples(records, truth, lag=lag)


def _largest(leak: dict[str, dict[str, float]], shape: str, axis: str, held: bool) -> float:
    """The largest change of `shape` over the sweeps of `axis`: with the neutral face, or
    (held) with the held expressions."""
    takes = [t for t in leak if t.endswith(axis) and (t != axis) == held]
    return max((leak[t].get(shape, float("nan")) for t in takes), default=float("nan"))


def run_people(cfg: config.Config, args: argparse.Namespace) -> int:
    names = synth.people(args.people, args.faces)[: args.limit]
    results, samples = [], []
    for i, name in enumerate(names, 1):
        label = f"accuracy: person {i} of {len(names)} ({name})"
        video = synth.cached_video(
            args.scenario, person=name, faces=args.faces, label=f"{label}, {args.scenario}"
        )
        head = synth.cached_video("head", person=name, faces=args.faces, label=f"{label}, head")
        print(f"{label}: tracking", file=sys.stderr, flush=True)
        result, shape_samples = measure_person(cfg, video, head, not args.uncalibrated)
        results.append(result)
        samples.append(shape_samples)
    pooled = evaluate.pooled_scores(samples)
    doc = {
        "people": args.people,
        "scenario": args.scenario,
        "profile": cfg.tracking.profile,
        "detector": cfg.tracking.detector,
        "landmarks": cfg.tracking.landmarks,
        "calibrated": not args.uncalibrated,
        "persons": results,
        "pooled": [asdict(s) for s in pooled],
    }
    if args.json:
        json.dump(doc, sys.stdout, indent=2, allow_nan=True)
        print()
        return 0
    print(format_people(doc))
    return 0


def format_people(doc: dict[str, Any]) -> str:
    shapes = [s["shape"] for s in doc["pooled"]]
    shown = [s for s in synth.SEED_EXPRESSIONS if s in shapes] or shapes
    short = {s: s.replace("mouth", "m").replace("brow", "b").replace("eye", "e") for s in shapes}
    lines = [
        f"profile {doc['profile']} ({doc['detector']} + {doc['landmarks']}), scenario "
        f"{doc['scenario']}, {len(doc['persons'])} people of {doc['people']}, "
        f"{'calibrated on each take' if doc['calibrated'] else 'uncalibrated'}",
        "Spearman on driven frames, per person (photo pose pitch/yaw/roll):",
        f"{'person':<28}" + "".join(f"{short[s]:>15}" for s in shown),
    ]
    for r in doc["persons"]:
        by = {s["shape"]: s for s in r["shapes"]}
        pose = "/".join(f"{r['photo_pose'][k]:.0f}" for k in ("pitch", "yaw", "roll"))
        lines.append(
            f"{r['person'][:18]:<18}{pose:>10}"
            + "".join(f"{by[s]['spearman_driven']:>15.3f}" for s in shown)
        )
    mean = {
        s: np.nanmean(
            [{x["shape"]: x for x in r["shapes"]}[s]["spearman_driven"] for r in doc["persons"]]
        )
        for s in shapes
    }
    lines.append("")
    lines.append(
        evaluate.format_scores(
            [evaluate.ShapeScore(**s) for s in doc["pooled"]],
            "pooled over the people (pearson(all): n/a)",
        )
    )
    lines.append(
        "mean of the per-person Spearman: " + ", ".join(f"{short[s]} {mean[s]:.3f}" for s in shapes)
    )
    lines.append("")
    lines.append(
        "largest change of each seed shape under +/-20 degrees of pure head motion, "
        "median | max over the people, neutral face (with the held expressions):"
    )
    lines.append(f"{'shape':<18}" + "".join(f"{a:>31}" for a in evaluate.HEAD_AXES))
    for s in synth.SEED_EXPRESSIONS:
        cells = []
        for axis in evaluate.HEAD_AXES:
            n = [_largest(r["head_leakage"], s, axis, False) for r in doc["persons"]]
            h = [_largest(r["head_leakage"], s, axis, True) for r in doc["persons"]]
            cells.append(
                f"{np.nanmedian(n):.3f} | {np.nanmax(n):.3f} "
                f"({np.nanmedian(h):.2f} | {np.nanmax(h):.2f})"
            )
        lines.append(f"{s:<18}" + "".join(f"{c:>31}" for c in cells))
    lost = [
        f"{r['person']} {1 - r['head_face_share']:.0%}"
        for r in doc["persons"]
        if r.get("head_face_share", 1.0) < 1.0
    ]
    if lost:
        lines.append(
            "head video frames without a face (each counts as a change of 1): " + ", ".join(lost)
        )
    lines.append("")
    lines.append(
        "head angles on the neutral sweeps, degrees (mean over the people): relative "
        "MAE / bias (exact truth) | absolute MAE / bias (photo pose estimated)"
    )
    for axis in evaluate.HEAD_AXES:
        errs = [r["head_pose_error"][axis] for r in doc["persons"] if axis in r["head_pose_error"]]
        m = {
            k: np.nanmean([e[k] for e in errs])
            for k in ("mae_relative", "bias_relative", "mae", "bias")
        }
        lines.append(
            f"  {axis:<6} {m['mae_relative']:6.2f} / {m['bias_relative']:+6.2f} | "
            f"{m['mae']:6.2f} / {m['bias']:+6.2f}"
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    cfg = config.load(args.config, tracking_overrides(args))
    if args.uncalibrated and cfg.tracking.profile == "seed":
        print(
            "facear accuracy: --uncalibrated: the seed profile has no weights before its "
            "calibration take; use --profile default",
            file=sys.stderr,
        )
        return 2
    if args.people:
        if args.video:
            print("facear accuracy: --video and --people exclude each other", file=sys.stderr)
            return 2
        try:
            return run_people(cfg, args)
        except (FileNotFoundError, KeyError, ValueError) as e:
            print(
                f"facear accuracy: {e.args[0] if isinstance(e, KeyError) else e}", file=sys.stderr
            )
            return 2
    video = Path(args.video) if args.video else synth.cached_video(args.scenario)
    result = measure(cfg, video, calibrate=not args.uncalibrated)
    if args.json:
        json.dump(result, sys.stdout, indent=2)
        print()
        return 0
    scores = [evaluate.ShapeScore(**s) for s in result["shapes"]]
    title = (
        f"profile {result['profile']} ({result['detector']} + {result['landmarks']}) on "
        f"{video.name}, {'calibrated on its take' if result['calibrated'] else 'uncalibrated'}, "
        f"test take, aligned for a delay of {result['lag_frames']} frames"
    )
    print(evaluate.format_scores(scores, title))
    undriven = result["undriven_p95"]
    if undriven:
        worst = ", ".join(f"{k} {v:.2f}" for k, v in list(undriven.items())[:3])
        mean = sum(undriven.values()) / len(undriven)
        print(
            f"shapes the video never drives ({len(undriven)}): 95th-percentile weight "
            f"{mean:.3f} on average; largest {worst}"
        )
    le = result["landmark_error"]
    print(
        f"landmark error: mean {le['mean_pct_iod']:.2f}% of inter-ocular distance, "
        f"95th-percentile frame {le['p95_frame_pct_iod']:.2f}%, face found in "
        f"{le['face_share']:.1%} of frames"
    )
    return 0
