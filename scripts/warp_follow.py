#!/usr/bin/env python3
"""How far the mesh backend follows the synthetic generator's own landmark motion: per person
(the astronaut and the first N of each half of ../shared/devdata/faces), over the calib-test
video's test take, the slope of the fitted point's image y displacement on the generator's
moved landmark's, on the frames that drive each seed shape past 0.3 (displacements from the
video's first, resting frames). 1 follows the warp fully; docs/mesh-features.md reads it.

    .venv/bin/python scripts/warp_follow.py [--people N] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from device.service import config  # noqa: E402
from device.service.config import pipeline_for  # noqa: E402
from device.tracking.sources import VideoFile  # noqa: E402
from hw_sim import synth  # noqa: E402

# seed shape: (the generator's iBUG points, the mesh points or ("lid", eye) for the iris
# model's upper-lid middle) that the shape moves most
POINTS: dict[str, tuple[tuple[int, ...], tuple[int, ...] | tuple[str, int]]] = {
    "jawOpen": ((66,), (14,)),
    "mouthSmileLeft": ((54,), (291,)),
    "mouthSmileRight": ((48,), (61,)),
    "browOuterUpLeft": ((25, 26), (300, 293)),
    "browOuterUpRight": ((17, 18), (70, 63)),
    "eyeBlinkLeft": ((43, 44), ("lid", 0)),
    "eyeBlinkRight": ((37, 38), ("lid", 1)),
}
DRIVEN = 0.3  # a frame counts for a shape driven past this
REST_FRAMES = 10


def fitted_y(video: Path) -> dict[str, np.ndarray]:
    """Per shape, its mesh point's image y on every frame (NaN without a face)."""
    pipeline = pipeline_for(config.load(None))
    camera = VideoFile(video)
    rows: dict[str, list[float]] = {s: [] for s in POINTS}
    try:
        for frame in camera.frames():
            obs = pipeline.tracker.track(frame.gray, frame.color)
            mesh = obs.mesh if obs is not None else None
            for shape, (_, idx) in POINTS.items():
                if mesh is None or (idx[0] == "lid" and mesh.eyes is None):
                    rows[shape].append(np.nan)
                elif idx[0] == "lid":
                    rows[shape].append(float(mesh.eyes[int(idx[1]), 11:14, 1].mean()))
                else:
                    rows[shape].append(float(mesh.points[list(idx), 1].mean()))
    finally:
        camera.close()
    return {s: np.array(v) for s, v in rows.items()}


def follow(video: Path) -> dict[str, float]:
    truth = synth.load_truth(synth.truth_path(video))
    frames = truth["frames"]
    start = truth["takes"]["test"][0]
    fitted = fitted_y(video)
    out = {}
    for shape, (ibug, _) in POINTS.items():
        true_y = np.array([np.array(f["landmarks"])[list(ibug), 1].mean() for f in frames])
        mesh_y = fitted[shape][: len(true_y)]
        dt = true_y - np.median(true_y[:REST_FRAMES])
        dm = mesh_y - np.nanmedian(mesh_y[:REST_FRAMES])
        on = np.array([f["amounts"].get(shape, 0.0) > DRIVEN for f in frames]) & np.isfinite(dm)
        on[:start] = False
        out[shape] = float((dt[on] * dm[on]).sum() / (dt[on] ** 2).sum())
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--people", type=int, default=8, help="of each half (default 8)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    names = [synth.ASTRONAUT]
    names += [n for half in ("derive", "report") for n in synth.people(half)[: args.people]]
    result = {}
    for i, name in enumerate(names, 1):
        print(f"warp_follow: person {i}/{len(names)} {name}", file=sys.stderr, flush=True)
        result[name] = follow(synth.cached_video("calib-test", person=name))
    people = [n for n in names if n != synth.ASTRONAUT]
    median = {s: float(np.median([result[n][s] for n in people])) for s in POINTS}
    if args.json:
        print(json.dumps({"people": result, "median_of_people": median}, indent=2))
        return 0
    print(f"{'person':26s}" + "".join(f"{s[:14]:>15s}" for s in POINTS))
    for name, row in [*result.items(), (f"median of {len(people)} people", median)]:
        print(f"{name[:26]:26s}" + "".join(f"{row[s]:15.2f}" for s in POINTS))
    return 0


if __name__ == "__main__":
    sys.exit(main())
