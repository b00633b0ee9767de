"""`facear demo`: the pipeline live on the built-in synthetic camera, bars in the terminal."""

import argparse
import logging
import time

from device.cli.args import add_tracking_args, tracking_overrides
from device.cli.terminal_view import TerminalView, render
from device.service import config
from device.service.config import pipeline_for
from device.tracking.pipeline import track_frames
from device.tracking.video_camera import VideoCamera
from hw_sim import synth

log = logging.getLogger("facear.demo")
SHOWN = 14  # the most active shapes shown (the seed's seven always)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="track the built-in synthetic face camera live, weights as bars in the terminal",
        description="Plays the synthetic face video (generated once and cached) as a live "
        "camera in real time, calibrates on its calibration take, and shows the weights and "
        "head rotation of every frame it tracks. A machine slower than the video's 30 fps "
        "drops frames, as a live camera would (the status line shows the fps and the "
        "frames dropped); the calibration take ends with the video's take all the same.",
    )
    p.add_argument("--scenario", choices=sorted(synth.SCENARIOS), default="calib-test")
    p.add_argument("--loops", type=int, default=1, help="times to play the video (default 1)")
    add_tracking_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = config.load(args.config, tracking_overrides(args))
    print("demo: preparing the synthetic face camera (generated once, then cached)...", flush=True)
    video = synth.cached_video(args.scenario)
    truth = synth.load_truth(synth.truth_path(video))
    calib_end = truth["takes"].get("calibration", (0, 0))[1]
    pipeline = pipeline_for(cfg)
    view = TerminalView()
    seed_shapes = list(synth.SEED_EXPRESSIONS)
    started = time.monotonic()
    shown = 0
    for loop in range(max(1, args.loops)):
        # real time whatever the machine: skip late frames, up to a second of them in a row
        # (only a machine that cannot even decode the video in real time falls behind)
        camera = VideoCamera(video, realtime=True, max_skip=max(1, round(truth["fps"])))
        try:
            for result in track_frames(pipeline, camera.frames(), calib_end or None):
                shown += 1
                others = [k for k in result.weights if k not in seed_shapes]
                others.sort(key=lambda k: -result.weights[k])
                extra = others[: SHOWN - len(seed_shapes)]
                phase = "calibrating" if pipeline.take else "uncalibrated"
                if result.calibrated:
                    phase = "calibrated"
                fps = shown / max(1e-6, time.monotonic() - started)
                status = (
                    f"facear demo [{cfg.tracking.profile}] loop {loop + 1} "
                    f"frame {result.frame} t={result.t:5.2f}s {fps:4.1f} fps "
                    f"({camera.skipped} dropped), {phase}"
                )
                view.show(render(result, seed_shapes + extra, status), result.t)
        finally:
            camera.close()
    return 0
