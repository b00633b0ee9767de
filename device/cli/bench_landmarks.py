"""`facear bench landmarks`: the 68-point error of each landmark backend on annotated photos
(by default the development set ../shared/devdata/faces: landmarks.json beside the images,
{"faces": {file name: [[x, y] x 68]}}), each backend with its own detector, as the mean
distance in % of the outer-eye distance (iBUG 36-45). The faces are taken sorted by name; the
first half is where the mesh mapping was tuned (device/mesh68.py), the second half was not.
Also the per-call cost of each model, on one thread.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from device.cli.cmd_bench import Bench, print_report, register_bench
from hw_sim.faces import NO_FACES, default_faces_dir, load_faces

# backend -> the detector it is measured with (each with the one it is meant for)
PAIRS = (("dlib", "hog"), ("mesh", "blazeface"))
REGIONS = {
    "jaw": range(0, 17),
    "brows": range(17, 27),
    "nose": range(27, 36),
    "eyes": range(36, 48),
    "mouth": range(48, 68),
}
TUNE_FACES = 60  # the first 60 faces by name: where the mapping was tuned
ROUNDS = 10  # timing rounds; the best counts


def point_errors(points: np.ndarray, truth: np.ndarray, shift: bool = False) -> np.ndarray:
    """(68,) distances in % of the truth's outer-eye distance (iBUG 36-45); with `shift`, after
    moving the points by their mean offset from the truth (the shape error, without where
    the whole face sits: the annotations sit about 3% of that distance right of and below
    both backends' points on the development set)."""
    iod = float(np.linalg.norm(truth[45] - truth[36]))
    if shift:
        points = points + (truth - points).mean(axis=0)
    return 100.0 * np.linalg.norm(points - truth, axis=1) / iod


def fit_all(faces: list, backend: str, detector: str, blazeface_range: str = "short") -> list:
    """Per face: the fitted (68, 2) points, or None where the detector found no face. Each
    model reads the photo as the pipeline gives it a frame (frame.image_for)."""
    from device.core.frame import image_for
    from device.tracking.detect import largest, make_detector
    from device.tracking.landmarks import make_landmarker
    from device.tracking.sources import as_frame

    det = make_detector(detector, blazeface_range=blazeface_range)
    lmk = make_landmarker(backend)
    fits = []
    for _, image, _ in faces:
        f = as_frame(image, 0.0, 0)
        box = largest(det.detect(image_for(det, f.gray, f.color)))
        fits.append(None if box is None else lmk.fit(image_for(lmk, f.gray, f.color), box))
    return fits


def summarise(faces: list, fits: list) -> dict[str, Any]:
    """Mean error over the tuning half, the other half and all, and per region (all)."""
    halves = {"tune": slice(0, TUNE_FACES), "test": slice(TUNE_FACES, None), "all": slice(None)}
    out: dict[str, Any] = {}
    pairs = list(zip(fits, faces, strict=True))
    errs = [None if f is None else point_errors(f, t) for f, (_, _, t) in pairs]
    shape = [None if f is None else point_errors(f, t, shift=True) for f, (_, _, t) in pairs]
    for half, sl in halves.items():
        found = [e for e in errs[sl] if e is not None]
        shaped = [e for e in shape[sl] if e is not None]
        out[half] = {
            "faces": len(errs[sl]),
            "found": len(found),
            "mean_pct_iod": round(float(np.mean(found)), 2) if found else None,
            "shape_pct_iod": round(float(np.mean(shaped)), 2) if shaped else None,
            "median_face_pct_iod": round(float(np.median([e.mean() for e in found])), 2)
            if found
            else None,
        }
    found = [e for e in errs if e is not None]
    out["regions"] = {
        r: round(float(np.mean([e[list(idx)].mean() for e in found])), 2) if found else None
        for r, idx in REGIONS.items()
    }
    return out


def time_models(repeats: int = 20) -> dict[str, float]:
    """ms per call of each model on one thread (the invoke with its crop and decoding), the
    best of ROUNDS rounds: the machine's other work only ever adds time."""
    import cv2

    from device.tracking.detect import BlazeFaceDetector
    from device.tracking.mesh import MeshModels, Roi, roi_from_points
    from hw_sim import synth

    gray = cv2.cvtColor(synth.base_face().image, cv2.COLOR_BGR2GRAY)
    models = MeshModels()
    short, full = BlazeFaceDetector("short"), BlazeFaceDetector("full")
    det = short.detections(gray)[0]
    x, y, w, h = det.box
    points, _ = models.mesh.fit(gray, Roi(x + w / 2, y + h / 2, 1.5 * max(w, h)))
    roi = roi_from_points(points)
    iris = models.iris
    assert iris is not None
    calls = {
        "mesh": lambda: models.mesh.fit(gray, roi),
        "iris_both_eyes": lambda: iris.fit(gray, points),
        "blazeface_short": lambda: short.detections(gray),
        "blazeface_full": lambda: full.detections(gray),
    }
    out = {}
    for name, call in calls.items():
        call()
        rounds = []
        for _ in range(ROUNDS):
            start = time.perf_counter()
            for _ in range(repeats):
                call()
            rounds.append((time.perf_counter() - start) / repeats)
        out[name] = round(1000 * min(rounds), 2)
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--faces",
        metavar="DIR",
        type=Path,
        help="folder of photos with landmarks.json (default: $FACEAR_FACES, else "
        "../shared/devdata/faces)",
    )
    p.add_argument(
        "--blazeface-range",
        choices=("short", "full"),
        default="short",
        help="the BlazeFace model the mesh is measured with (default short)",
    )
    p.add_argument("--no-timing", action="store_true", help="skip the per-call model timing")


def run(args: argparse.Namespace) -> int:
    import cv2

    from device.core.errors import InputError

    folder = args.faces or default_faces_dir()
    if folder is None:
        raise InputError(f"--faces: {NO_FACES}")
    cv2.setNumThreads(1)
    faces = load_faces(Path(folder))
    report: dict[str, Any] = {"bench": "landmarks", "faces_dir": str(folder), "results": []}
    for backend, detector in PAIRS:
        fits = fit_all(faces, backend, detector, args.blazeface_range)
        name = f"{detector} ({args.blazeface_range})" if detector == "blazeface" else detector
        report["results"].append({"landmarks": backend, "detector": name, **summarise(faces, fits)})
    if not args.no_timing:
        report["ms_per_call"] = time_models()
    return print_report(report, args.json, _table)


def _table(report: dict[str, Any]) -> str:
    lines = [
        f"landmark error on {report['faces_dir']}: mean distance, % of the outer-eye "
        f"distance; tune = the first {TUNE_FACES} faces by name, test = the rest",
        "(shape: after removing each face's mean offset; regions: all faces)",
        f"{'landmarks':<9} {'detector':<17} {'tune':>6} {'test':>6} {'all':>6} "
        f"{'shape':>6} {'found':>7}  " + " ".join(f"{r:>6}" for r in REGIONS),
    ]
    for r in report["results"]:
        cells = [
            f"{r[h]['mean_pct_iod']:>6.2f}" if r[h]["mean_pct_iod"] is not None else f"{'-':>6}"
            for h in ("tune", "test", "all")
        ]
        cells.append(
            f"{r['all']['shape_pct_iod']:>6.2f}"
            if r["all"]["shape_pct_iod"] is not None
            else f"{'-':>6}"
        )
        found = f"{r['all']['found']}/{r['all']['faces']}"
        regions = " ".join(
            f"{r['regions'][k]:>6.2f}" if r["regions"][k] is not None else f"{'-':>6}"
            for k in REGIONS
        )
        lines.append(
            f"{r['landmarks']:<9} {r['detector']:<17} {' '.join(cells)} {found:>7}  " + regions
        )
    if "ms_per_call" in report:
        lines.append(
            "ms per call, one thread: "
            + ", ".join(f"{k} {v:.2f}" for k, v in report["ms_per_call"].items())
        )
    return "\n".join(lines)


register_bench(
    Bench(
        "landmarks",
        "68-point error of the dlib and mesh backends (each with its own detector) on "
        "annotated photos, and the mesh models' cost per call",
        add_arguments,
        run,
    )
)
