"""`facear synth`: write a synthetic expressive-face video and its ground truth."""

import argparse

from hw_sim import synth


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "synth",
        help="write a synthetic face video (known expressions and landmarks) for testing",
        description="Warps a public-domain photograph to scripted expressions and head poses. "
        "Writes OUT (a VP8 video in Matroska, about 12 MB a minute; --lossless: FFV1, which "
        "reads back exactly, about 600 MB a minute) and OUT's stem + .truth.json (per-frame "
        "true landmarks, expression amounts and pose). Progress on stderr.",
    )
    p.add_argument("out", metavar="OUT.mkv", help="video to write")
    p.add_argument(
        "--scenario",
        choices=sorted(synth.SCENARIOS),
        default="calib-test",
        help="calib-test: calibration take then test take; motion: head motion; "
        "still: a still face",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (the output is deterministic)")
    p.add_argument("--noise", type=float, default=0.0, help="camera noise std in grey levels")
    p.add_argument(
        "--lossless", action="store_true", help="FFV1 instead of VP8: exact pixels, 50x larger"
    )
    p.set_defaults(func=run)
    # fmt: skip


def run(args: argparse.Namespace) -> int:
    truth = synth.write_video(args.out, args.scenario, args.seed, args.noise, args.lossless)
    takes = ", ".join(f"{k} {a}-{b}" for k, (a, b) in truth["takes"].items())
    print(f"{args.out}: {len(truth['frames'])} frames at {truth['fps']:g} fps ({takes}); "
          f"truth in {synth.truth_path(args.out)}")  # fmt: skip
    return 0
