#!/usr/bin/env python3
"""Derives the mesh features' default extents (device/mesh_model.py's DERIVED_EXTENTS) from
synthetic takes of `derive` people (hw_sim/synth.py's multi-person mode over
../shared/devdata/faces; the `report` half is left for `facear accuracy --people report`):
per person, the all-shapes and more-shapes scenarios' calibration takes through the default
profile on the mesh; a side's extent is the 99.5th-percentile pull from the take's resting
start, where the scenario drives that side's shape; the default is the median over people.
Sides no scenario drives keep their hand-set extents (mesh_features.FEATURES).

    .venv/bin/python scripts/derive_mesh_extents.py [--people N] [--out device/mesh_model.py]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from device import config, mesh_features  # noqa: E402
from device.factory import build_pipeline  # noqa: E402
from device.sources import VideoFile  # noqa: E402
from hw_sim import synth  # noqa: E402

SCENARIOS = ("all-shapes", "more-shapes")
PERCENTILE = 99.5  # as calibration.percentile
REST_SAMPLES = 15  # the take's first samples: the face at rest (the scripts start there)


def take_features(video: Path, truth: dict) -> np.ndarray:
    """The default profile's features (mesh) over the video's calibration take."""
    pipeline = build_pipeline(config.load(None))
    end = truth["takes"]["calibration"][1]
    camera = VideoFile(video)
    rows = []
    try:
        for frame in camera.frames():
            if frame.seq >= end:
                break
            obs = pipeline.tracker.track(frame.gray)
            if obs is None:
                continue
            m = pipeline.profile.measure(frame.timestamp, obs.landmarks, frame.gray, obs.mesh)
            if m.ready:
                rows.append(m.features)
    finally:
        camera.close()
    return np.array(rows)


def pulls(features: np.ndarray, driven: set[str]) -> dict[tuple[str, str], float]:
    """(feature, "pos"|"neg") -> the take's pull on each side whose shape is driven."""
    rest = np.median(features[:REST_SAMPLES], axis=0)
    pos = np.percentile(features - rest, PERCENTILE, axis=0)
    neg = np.percentile(rest - features, PERCENTILE, axis=0)
    out = {}
    for j, f in enumerate(mesh_features.FEATURES):
        if f.positive in driven:
            out[(f.name, "pos")] = float(pos[j])
        if f.negative in driven:
            out[(f.name, "neg")] = float(neg[j])
    return out


def derive(names: list[str]) -> dict[str, tuple[float, float]]:
    per_side: dict[tuple[str, str], list[float]] = {}
    for i, name in enumerate(names):
        for scenario in SCENARIOS:
            print(f"extents: person {i + 1}/{len(names)} {name}: {scenario}", file=sys.stderr)
            video = synth.cached_video(scenario, person=name)
            truth = synth.load_truth(synth.truth_path(video))
            driven = set(truth["driven"])
            for side, v in pulls(take_features(video, truth), driven).items():
                per_side.setdefault(side, []).append(v)
    extents = {}
    for f in mesh_features.FEATURES:
        pos = per_side.get((f.name, "pos"))
        neg = per_side.get((f.name, "neg"))
        extents[f.name] = (
            round(float(np.median(neg)), 4) if neg else f.extent_neg,
            round(float(np.median(pos)), 4) if pos else f.extent_pos,
        )
    return extents


def write(extents: dict[str, tuple[float, float]], out: Path, n: int) -> None:
    text = out.read_text()
    head = text.split("\n# Default extents")[0].rstrip() + "\n"
    rows = "\n".join(f"    {k!r}: {v!r}," for k, v in extents.items())
    out.write_text(
        f"{head}\n# Default extents (negative side, positive side) per mesh feature: the median "
        f"over {n} derive\n# people of the synthetic takes' pulls "
        "(scripts/derive_mesh_extents.py)\n"
        f"DERIVED_EXTENTS = {{\n{rows}\n}}\n"
    )
    print(f"extents: wrote {out}", file=sys.stderr)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--people", type=int, default=6, help="how many derive people (by name)")
    ap.add_argument("--out", type=Path, default=ROOT / "device" / "mesh_model.py")
    args = ap.parse_args()
    names = synth.people("derive")[: args.people]
    extents = derive(names)
    print(json.dumps(extents, indent=1))
    write(extents, args.out, len(names))
    return 0


if __name__ == "__main__":
    sys.exit(main())
