"""`facear synth`: write a synthetic expressive-face video and its ground truth."""

import argparse
import sys
from pathlib import Path

from hw_sim import synth


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "synth",
        help="write a synthetic face video (known expressions and landmarks) for testing",
        description="Warps a photograph to scripted expressions and head poses. Writes OUT "
        "(a VP8 video in Matroska, about 12 MB a minute; --lossless: FFV1, which reads back "
        "exactly, about 600 MB a minute; a name ending in .avi: MJPG) and OUT's stem + "
        ".truth.json (per-frame true landmarks, iris centres, expression amounts, pose and head "
        "angles). The photo is the public-domain astronaut unless --person or --people names "
        "people of the faces folder (120 photos with 68 points, ../shared/devdata/faces; never "
        "shipped): --people writes one video per person and scenario into the folder OUT, as "
        "NAME-SCENARIO.mkv. The people are split into two halves, derive and report: sorted by "
        "name, alternately. Progress on stderr.",
    )
    p.add_argument(
        "out", metavar="OUT", help="video to write, .mkv or .avi (a folder with --people)"
    )
    p.add_argument(
        "--scenario",
        choices=sorted(synth.SCENARIOS),
        default=None,
        action="append",
        help="calib-test: calibration take then test take of the seed's 7 shapes; all-shapes: "
        "the 29; more-shapes: the 14 beyond them (lip rolls and shrugs, nose sneers, eye gazes); "
        "head: pure roll, yaw and pitch sweeps of +/-20 degrees, neutral and with held "
        "expressions; motion: head motion; still: a still face; step: a jawOpen step; sampler: "
        "a short clip of each part. Repeat it for several (with --people; default calib-test)",
    )
    who = p.add_mutually_exclusive_group()
    who.add_argument(
        "--person",
        metavar="NAME",
        default=synth.ASTRONAUT,
        help="a photo's file stem in the faces folder (default: astronaut)",
    )
    who.add_argument(
        "--people",
        choices=("derive", "report", "all"),
        help="every person of that half (or all): OUT is a folder",
    )
    p.add_argument(
        "--faces",
        metavar="DIR",
        help="the faces folder (default: $FACEAR_FACES, else ../shared/devdata/faces "
        "beside the repository)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (the output is deterministic)")
    p.add_argument("--noise", type=float, default=0.0, help="camera noise std in grey levels")
    p.add_argument(
        "--lossless", action="store_true", help="FFV1 instead of VP8: exact pixels, 50x larger"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    scenarios = args.scenario or ["calib-test"]
    try:
        if args.people:
            names = synth.people(args.people, args.faces)
            jobs = [(n, s, Path(args.out) / f"{n}-{s}.mkv") for n in names for s in scenarios]
            Path(args.out).mkdir(parents=True, exist_ok=True)
        else:
            if len(scenarios) > 1:
                print(
                    "facear synth: one --scenario per video (several need --people)",
                    file=sys.stderr,
                )
                return 2
            jobs = [(args.person, scenarios[0], Path(args.out))]
        for k, (name, scenario, out) in enumerate(jobs, 1):
            label = f"synth: person {k} of {len(jobs)} ({name}, {scenario})"
            truth = synth.write_video(
                out,
                scenario,
                args.seed,
                args.noise,
                name,
                args.faces,
                args.lossless,
                label if args.people else None,
            )
            takes = ", ".join(f"{k} {a}-{b}" for k, (a, b) in truth["takes"].items())
            print(
                f"{out}: {len(truth['frames'])} frames at {truth['fps']:g} fps ({takes}); "
                f"truth in {synth.truth_path(out)}"
            )
    except (FileNotFoundError, KeyError, ValueError, OSError) as e:
        print(f"facear synth: {e.args[0] if isinstance(e, KeyError) else e}", file=sys.stderr)
        return 2
    if args.people:
        print(
            f"{args.out}: {len(jobs)} videos ({len(jobs) // len(scenarios)} people of "
            f"{args.people}, scenarios {', '.join(scenarios)})"
        )
    return 0
