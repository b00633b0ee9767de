"""`facear accuracy`: the pipeline against the synthetic video's ground truth."""

import argparse
import json
import logging
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

from hw_sim import evaluate, synth

from . import config
from .cli_args import add_tracking_args, tracking_overrides
from .factory import build_pipeline
from .pipeline import track_frames
from .progress import Progress
from .sources import VideoFile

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
        choices=("calib-test", "all-shapes"),
        default="calib-test",
        help="generated video: the seed's 7 shapes, or all 29 scripted shapes",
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
    # fmt: skip


def measure(cfg: config.Config, video: Path, calibrate: bool = True) -> dict[str, Any]:
    """Track `video` (calibrating on its calibration take, unless not `calibrate`) and score
    it against its truth."""
    truth = synth.load_truth(synth.truth_path(video))
    camera = VideoFile(video)
    pipeline = build_pipeline(cfg)
    calib_end = truth["takes"]["calibration"][1] if calibrate else None
    progress = Progress(f"accuracy {video.name}", len(truth["frames"]))
    try:
        stream = track_frames(pipeline, camera.frames(), calib_end)
        records = [r.to_json() for r in progress.wrap(stream)]
    finally:
        camera.close()
    lag = evaluate.estimate_lag(records, truth)
    return {
        "video": str(video),
        "profile": cfg["tracking"]["profile"],
        "detector": cfg["tracking"]["detector"],
        "landmarks": cfg["tracking"]["landmarks"],
        "calibrated": calibrate,
        "frames": len(records),
        "lag_frames": lag,
        "shapes": [asdict(s) for s in evaluate.shape_scores(records, truth, lag=lag)],
        "undriven_p95": evaluate.undriven_weights(records, truth, lag=lag),
        "landmark_error": evaluate.landmark_error(records, truth),
    }


def run(args: argparse.Namespace) -> int:
    cfg = config.load(args.config, tracking_overrides(args))
    if args.uncalibrated and cfg["tracking"]["profile"] == "seed":
        print("facear accuracy: --uncalibrated: the seed profile has no weights before its "
              "calibration take; use --profile default", file=sys.stderr)  # fmt: skip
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
        print(f"shapes the video never drives ({len(undriven)}): 95th-percentile weight "
              f"{mean:.3f} on average; largest {worst}")  # fmt: skip
    le = result["landmark_error"]
    print(f"landmark error: mean {le['mean_pct_iod']:.2f}% of inter-ocular distance, "
          f"95th-percentile frame {le['p95_frame_pct_iod']:.2f}%, face found in "
          f"{le['face_share']:.1%} of frames")  # fmt: skip
    return 0
