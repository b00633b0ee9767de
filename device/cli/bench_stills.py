"""`facear bench stills`: a folder of unrelated photos tracked as `facear track FOLDER` does
against each photo tracked alone (`facear track PHOTO`), and against the folder tracked as
one video (`--sequence`, which carries the fit, the smoothing and the auto neutral from photo
to photo). Per profile: faces found, photos whose face/no-face differs from alone, and the
largest difference from alone of the head angles (degrees) and of any weight, over the photos
with a face in both. The seed has weights and a pose only once calibrated: every seed run gets
the calibration of one take over all the photos tracked as stills (`--calibrate-frames N`).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from device.cli.cmd_bench import Bench, print_report, register_bench

PROFILES = ("default", "seed")
RUNS = ("folder", "sequence")  # compared with "alone"


def _records(cfg: Any, camera: Any, calibration: Any = None) -> list[dict[str, Any]]:
    """What `facear track` writes for `camera` (with --calibration `calibration`)."""
    from device.cli.cmd_track import track_pipeline
    from device.tracking.pipeline import track_frames

    pipeline = track_pipeline(cfg, camera, calibration)
    return [r.to_json() for r in track_frames(pipeline, camera.frames())]


def _take(cfg: Any, photos: list[Path]) -> Any:
    """The calibration of a take over all `photos` as stills."""
    from device.cli.cmd_track import track_pipeline
    from device.tracking.pipeline import track_frames
    from device.tracking.sources import ImageFiles

    camera = ImageFiles(photos, "take")
    pipeline = track_pipeline(cfg, camera, calibrate_frames=len(photos))
    for _ in track_frames(pipeline, camera.frames(), len(photos)):
        pass
    return pipeline.calibration


def _angles(record: dict[str, Any]) -> list[float] | None:
    rot = record["rotation"]
    return None if rot["pitch"] is None else [rot[k] for k in ("pitch", "yaw", "roll")]


def compare(run: list[dict[str, Any]], alone: list[dict[str, Any]]) -> dict[str, Any]:
    """Faces found in `run`, and how its records differ from the photos' records `alone`."""
    pose, weight, differ, same = 0.0, 0.0, 0, 0
    for r, a in zip(run, alone, strict=True):
        differ += r["face"] != a["face"]
        same += {**r, "frame": 0, "t": 0} == {**a, "frame": 0, "t": 0}
        ra, aa = _angles(r), _angles(a)
        if r["face"] and a["face"] and ra and aa:
            pose = max(pose, *(abs(x - y) for x, y in zip(ra, aa, strict=True)))
        for k in set(r["weights"]) | set(a["weights"]):
            weight = max(weight, abs(r["weights"].get(k, 0.0) - a["weights"].get(k, 0.0)))
    return {
        "faces": sum(r["face"] for r in run),
        "face_differs": differ,
        "max_pose_diff_deg": round(pose, 3),
        "max_weight_diff": round(weight, 5),
        "same_record": same,
    }


def bench_profile(profile: str, photos: list[Path]) -> dict[str, Any]:
    from device.core.progress import Progress
    from device.service import config
    from device.tracking.sources import ImageFiles

    cfg = config.load(None, {"tracking.profile": profile})
    calibration = _take(cfg, photos) if profile == "seed" else None
    alone = []
    progress = Progress(f"bench stills {profile}: alone", len(photos), unit="photos")
    for path in photos:
        alone += _records(cfg, ImageFiles([path], str(path), folder=False), calibration)
        progress.update()
    progress.done()
    out: dict[str, Any] = {
        "profile": profile,
        "calibrated": calibration is not None,
        "alone": {"faces": sum(r["face"] for r in alone)},
    }
    for run in RUNS:
        camera = ImageFiles(photos, "bench", sequence=run == "sequence")
        out[run] = compare(_records(cfg, camera, calibration), alone)
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--faces",
        metavar="DIR",
        type=Path,
        help="folder of photos (default: $FACEAR_FACES, else ../shared/devdata/faces)",
    )
    p.add_argument("--count", metavar="N", type=int, help="the first N photos by name")
    p.add_argument(
        "--profile",
        choices=PROFILES,
        action="append",
        help="a profile to bench (repeatable; default both)",
    )


def run(args: argparse.Namespace) -> int:
    from device.config import ConfigError
    from device.core.errors import InputError
    from device.tracking.sources import IMAGE_SUFFIXES, folder_images
    from hw_sim.faces import NO_FACES, default_faces_dir

    folder = args.faces or default_faces_dir()
    if folder is None:
        raise InputError(f"--faces: {NO_FACES}")
    if args.count is not None and args.count < 1:
        raise ConfigError("--count", args.count, "an integer >= 1")
    if not Path(folder).is_dir():
        raise InputError(f"--faces {folder}: not a folder")
    photos = folder_images(Path(folder))[: args.count]
    if not photos:
        raise InputError(f"--faces {folder}: no images ({', '.join(sorted(IMAGE_SUFFIXES))})")
    report = {
        "bench": "stills",
        "faces_dir": str(folder),
        "photos": len(photos),
        "results": [bench_profile(p, photos) for p in args.profile or PROFILES],
    }
    return print_report(report, args.json, _table)


def _table(report: dict[str, Any]) -> str:
    lines = [
        f"{report['photos']} photos of {report['faces_dir']}: each alone, in one folder "
        "(unrelated photos), and the folder as a video (--sequence)",
        "(differ: a face found in one and not the other; pose (degrees) and weight diffs: "
        "the largest against alone, over photos with a face in both; the seed is "
        "calibrated by one take over the photos)",
        f"{'profile':<8} {'run':<10} {'faces':>5} {'differ':>6} {'pose diff':>10} "
        f"{'weight diff':>11} {'same record':>12}",
    ]
    for r in report["results"]:
        lines.append(f"{r['profile']:<8} {'alone':<10} {r['alone']['faces']:>5}")
        for run in RUNS:
            c = r[run]
            label = "folder" if run == "folder" else "--sequence"
            lines.append(
                f"{r['profile']:<8} {label:<10} {c['faces']:>5} {c['face_differs']:>6} "
                f"{c['max_pose_diff_deg']:>10.3f} {c['max_weight_diff']:>11.5f} "
                f"{c['same_record']:>6}/{report['photos']:<5}"
            )
    return "\n".join(lines)


register_bench(
    Bench(
        "stills",
        "a folder of unrelated photos tracked as a folder, as a --sequence and each alone: "
        "faces found and the largest pose and weight differences from alone",
        add_arguments,
        run,
    )
)
