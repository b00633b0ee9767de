"""`facear track`: the pipeline over a recorded video, an image or a folder of images."""

import argparse
import json
import logging
import sys
from typing import IO

from device.cli.args import add_tracking_args, tracking_overrides
from device.config import ConfigError
from device.core.calibration import Calibration, load_calibration
from device.core.errors import InputError
from device.core.frame import Camera
from device.core.profiles import requirements
from device.core.progress import Progress
from device.service import config
from device.service.config import pipeline_for
from device.tracking.pipeline import Pipeline, track_frames
from device.tracking.sources import ImageFiles, open_input

log = logging.getLogger("facear.track")

EXIT_CODES = """exit status:
  0   every frame processed (frames without a face are records with "face": false)
  1   unexpected error
  2   INPUT missing, unreadable or not a video, image or image folder (a folder: none of
      its images readable; one that is not is skipped with a warning); an image declaring
      more than 50 megapixels (refused before decoding); --out not writable
  3   detector or landmark model missing, unreadable or not 68 points
  4   --calibration file corrupt, truncated, of another schema or profile
  78  bad config key or flag value (the message names it and what is accepted)
  130 interrupted"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "track",
        help="track a video file, image or image folder offline to JSON Lines",
        description="Run the pipeline over INPUT and write one JSON object per frame: "
        '{"frame", "t", "face", "box", "landmarks", "weights", "rotation", "rotation_camera", '
        '"calibrated"} (the seed profile adds "seed_weights"); a calibrated default profile\'s '
        '"rotation" is the turn from the take\'s rest, "rotation_camera" the head against the '
        "camera (README). A video is tracked as one stream (each "
        "frame from the one before, smoothed over time). An image or an image folder is a set "
        "of unrelated photos: each is detected, fitted and measured on its own, unsmoothed, so "
        "a photo gives the same record in a folder as alone; without a calibration the default "
        "profile solves it against the typical face's neutral and no calibration take runs. "
        "--sequence tracks a folder of numbered frames (sorted by name) as one video instead.",
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "input", metavar="INPUT", help="video file, image file, image folder or /dev/videoN"
    )
    p.add_argument(
        "--out", "-o", metavar="FILE", default="-", help="JSON Lines output (- = stdout)"
    )
    cal = p.add_mutually_exclusive_group()
    cal.add_argument("--calibration", metavar="FILE", help="load a saved calibration")
    cal.add_argument(
        "--calibrate-frames",
        metavar="N",
        type=int,
        help="the first N frames are the calibration take (of photos: the first N images, "
        "of one person, one sample each with a face; the default profile's neutral comes "
        "from the first calibration.neutral_samples samples: resting photos first)",
    )
    p.add_argument("--save-calibration", metavar="FILE", help="write the calibration made here")
    p.add_argument("--max-frames", metavar="N", type=int, help="stop after N frames")
    p.add_argument(
        "--sequence",
        action="store_true",
        help="INPUT, an image folder, holds the frames of one video: track them as a video "
        "(each from the one before, smoothed) instead of as unrelated photos (a video or a "
        "camera is a sequence already: the flag changes nothing there, and says so)",
    )
    add_tracking_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = config.load(args.config, tracking_overrides(args))
    for flag in ("calibrate_frames", "max_frames"):
        value = getattr(args, flag)
        if value is not None and value < 1:
            raise ConfigError("--" + flag.replace("_", "-"), value, "an integer >= 1")
    fit = requirements(cfg.tracking.profile, cfg.tracking.landmarks)
    calibration = load_calibration(args.calibration, fit) if args.calibration else None
    camera = open_input(args.input, color=cfg.tracking.wants_color, sequence=args.sequence)
    if args.sequence and not isinstance(camera, ImageFiles):
        log.warning(
            "%s: --sequence is for a folder of images; a video or a camera is "
            "tracked as one sequence anyway",
            args.input,
        )
    pipeline = track_pipeline(cfg, camera, calibration, args.calibrate_frames)
    try:
        out = sys.stdout if args.out == "-" else open(args.out, "w")  # noqa: SIM115
    except OSError as e:
        raise InputError(f"--out {args.out}: cannot write ({e.strerror})") from None
    try:
        stats = _track(camera, pipeline, out, args)
    finally:
        camera.close()
        if out is not sys.stdout:
            out.close()
    skipped = getattr(camera, "skipped", 0)
    if skipped:  # each named in a warning as it went by; the exit status stays 0
        log.warning(
            "%s: skipped %d unreadable image(s) of %d", args.input, skipped, skipped + stats.frames
        )
    if stats.faces == 0:
        log.warning("%s: no face found in any of %d frames", args.input, stats.frames)
    if args.save_calibration:
        if pipeline.calibration is None:
            raise InputError(f"--save-calibration {args.save_calibration}: no calibration was made")
        pipeline.calibration.save(args.save_calibration)
        log.info("calibration saved to %s", args.save_calibration)
    return 0


def track_pipeline(
    cfg: config.Config,
    camera: Camera,
    calibration: Calibration | None = None,
    calibrate_frames: int | None = None,
) -> Pipeline:
    """The pipeline `facear track` runs over `camera`: over unrelated photos (the camera's
    `stills`) each frame on its own; over a stream, without a calibration or a take of the
    first frames, a take of the first calibration.samples samples (the live procedure)."""
    stills = getattr(camera, "stills", False)
    pipeline = pipeline_for(cfg, calibration, stills=stills)
    if calibration is None and not calibrate_frames and not stills:
        pipeline.start_calibration(cfg.calibration.samples)
    return pipeline


class _Stats:
    frames = 0
    faces = 0


def _track(camera, pipeline: Pipeline, out: IO[str], args: argparse.Namespace) -> _Stats:
    stats = _Stats()
    known = [n for n in (args.max_frames, getattr(camera, "frame_count", None)) if n]
    total = min(known) if known else None
    own_key = "seed_weights" if pipeline.profile.name == "seed" else None
    progress = Progress("track", total)
    for result in track_frames(pipeline, camera.frames(), args.calibrate_frames):
        out.write(json.dumps(result.to_json(own_key)) + "\n")
        stats.frames += 1
        stats.faces += result.face
        progress.update(stats.frames)
        if args.max_frames and stats.frames >= args.max_frames:
            break
    if args.calibrate_frames and pipeline.take is not None:  # --max-frames ended the input
        pipeline.finish_calibration()
    progress.done()
    return stats
