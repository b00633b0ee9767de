"""`facear synth`: write a synthetic expressive-face video and its ground truth."""

import argparse
import sys
import time
from pathlib import Path

from hw_sim import synth


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "synth",
        help="write a synthetic face video (known expressions and landmarks) for testing",
        description="Warps a photograph to scripted expressions and head poses. Writes OUT "
        "(.avi: MJPG, about a third of the size; any other suffix: FFV1, lossless) and "
        "OUT's stem + .truth.json (per-frame true landmarks, iris "
        "centres, expression amounts, pose and head angles). The photo is the public-domain "
        "astronaut unless --person or --people names people of the faces folder (120 photos "
        "with 68 points, ../shared/devdata/faces; never shipped): --people writes one video "
        "per person and scenario into the folder OUT, as NAME-SCENARIO.avi (MJPG). The people are "
        "split into two halves, derive and report: sorted by name, alternately.",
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
    who.add_argument("--people", choices=("derive", "report", "all"),
                     help="every person of that half (or all): OUT is a folder")  # fmt: skip
    p.add_argument("--faces", metavar="DIR",
                   help="the faces folder (default: $FACEAR_FACES, else ../shared/devdata/faces "
                   "beside the repository)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="random seed (the output is deterministic)")
    p.add_argument("--noise", type=float, default=0.0, help="camera noise std in grey levels")
    p.set_defaults(func=run)
    # fmt: skip


def _progress(label: str):  # noqa: ANN202
    def show(i: int, n: int) -> None:
        end = "\n" if i == n else "\r"
        print(f"{label}: frame {i}/{n}", end=end, file=sys.stderr, flush=True)

    return show


def run(args: argparse.Namespace) -> int:
    scenarios = args.scenario or ["calib-test"]
    try:
        if args.people:
            names = synth.people(args.people, args.faces)
            jobs = [(n, s, Path(args.out) / f"{n}-{s}.avi") for n in names for s in scenarios]
            Path(args.out).mkdir(parents=True, exist_ok=True)
        else:
            if len(scenarios) > 1:
                print("facear synth: one --scenario per video (several need --people)",
                      file=sys.stderr)  # fmt: skip
                return 2
            jobs = [(args.person, scenarios[0], Path(args.out))]
        for k, (name, scenario, out) in enumerate(jobs, 1):
            label = f"person {k} of {len(jobs)} ({name}, {scenario})" if args.people else name
            t0 = time.monotonic()
            show = _progress(label) if args.people else None
            truth = synth.write_video(out, scenario, args.seed, args.noise, name, args.faces,
                                      show)  # fmt: skip
            takes = ", ".join(f"{k} {a}-{b}" for k, (a, b) in truth["takes"].items())
            if args.people:
                print(f"{out}: {len(truth['frames'])} frames in {time.monotonic() - t0:.1f} s",
                      file=sys.stderr)  # fmt: skip
            else:
                print(f"{out}: {len(truth['frames'])} frames at {truth['fps']:g} fps ({takes}); "
                      f"truth in {synth.truth_path(out)}")  # fmt: skip
    except (FileNotFoundError, KeyError, ValueError, OSError) as e:
        print(f"facear synth: {e.args[0] if isinstance(e, KeyError) else e}", file=sys.stderr)
        return 2
    if args.people:
        print(f"{args.out}: {len(jobs)} videos ({len(jobs) // len(scenarios)} people of "
              f"{args.people}, scenarios {', '.join(scenarios)})")  # fmt: skip
    return 0
