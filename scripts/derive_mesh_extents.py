#!/usr/bin/env python3
"""Measures how far the mesh features follow the synthetic generator's expressions: per
`derive` person (hw_sim/synth.py's multi-person mode over ../shared/devdata/faces), the
all-shapes and more-shapes scenarios' calibration takes through the default profile on the
mesh; each side's 99.5th-percentile pull from the take's resting start where the scenario
drives that side's shape, the median over people, beside the shipped default extent
(mesh_features.FEATURES). The mesh follows a warped photo's blink or smile a fifth of the way
a real one goes, so these pulls are reported (docs/mesh-features.md), not shipped as defaults.

    .venv/bin/python scripts/derive_mesh_extents.py [--people N] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from device.core import mesh_features  # noqa: E402
from device.service import config  # noqa: E402
from device.service.config import pipeline_for  # noqa: E402
from device.tracking.sources import VideoFile  # noqa: E402
from hw_sim import synth  # noqa: E402

SCENARIOS = ("all-shapes", "more-shapes")
PERCENTILE = 99.5  # as calibration.percentile
REST_SAMPLES = 15  # the take's first samples: the face at rest (the scripts start there)


def take_features(video: Path, truth: dict) -> np.ndarray:
    """The default profile's features (mesh) over the video's calibration take."""
    cfg = config.load(None)
    pipeline = pipeline_for(cfg)
    end = truth["takes"]["calibration"][1]
    camera = VideoFile(video)
    rows = []
    try:
        for frame in camera.frames():
            if frame.seq >= end:
                break
            obs = pipeline.tracker.track(frame.gray, frame.color)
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
    """(negative, positive) pull per feature, the median over `names`; the shipped extent
    where no scenario drives that side."""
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--people", type=int, default=6, help="how many derive people (by name)")
    ap.add_argument("--json", action="store_true", help="machine-readable output")
    args = ap.parse_args()
    extents = derive(synth.people("derive")[: args.people])
    if args.json:
        print(json.dumps(extents, indent=1))
        return 0
    print(f"{'feature':18s} {'- shipped':>10s} {'- synth':>8s} {'+ shipped':>10s} {'+ synth':>8s}")
    for f in mesh_features.FEATURES:
        neg, pos = extents[f.name]
        print(f"{f.name:18s} {f.extent_neg:10.4f} {neg:8.4f} {f.extent_pos:10.4f} {pos:8.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
