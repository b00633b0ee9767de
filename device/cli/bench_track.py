"""`facear bench track`: the seed profile and the default profile on the same input in one
run, each in its own child process pinned to one CPU with one OpenCV thread (so its peak RSS
is its own and background detection shares that core).

Speed: frames per second and per-frame latency (frame in memory -> weights out: each frame
is decoded just before it is timed, in colour only for a profile that reads colour, so it is
as fresh in the cache as a camera's newest frame and none is held), share of frames that ran
the detector, peak RSS; then `facear track` on the same input as a user runs it, on one CPU:
the whole process's wall time and peak RSS. On the synthetic videos (ground truth): landmark
error, per-shape Spearman / Pearson / cross-talk on the calibration-then-test video, jitter
(std of each seed shape's unclamped weight on a still face with camera noise), lag (frames
from a step in jawOpen to half its height), and the weights' movement under pure head roll,
yaw and pitch (the "rotation leakage").
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from device.cli.cmd_bench import Bench, print_report, register_bench

PROFILES = ("seed", "default")
STILL_NOISE = 3.0  # grey levels of camera noise on the still face
WARM_UP = 30  # frames the filters get before jitter is measured


def _pin_to_one_cpu() -> int:
    import cv2

    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    cv2.setNumThreads(1)
    return cpu


def _frames(path: Path, profile: str) -> tuple[int | None, Iterator[Any]]:
    """The video's frame count and its frames, decoded one at a time as its camera would
    deliver them: in colour only for a profile that reads it (TrackingSettings.wants_color)."""
    from device.service import config
    from device.tracking.sources import VideoFile

    color = config.load(None, {"tracking.profile": profile}).tracking.wants_color
    camera = VideoFile(path)

    def frames() -> Iterator[Any]:
        try:
            for f in camera.frames():
                yield f if color else replace(f, color=None)
        finally:
            camera.close()

    return camera.frame_count, frames()


class _Handoff:
    """The frames `track_frames` reads, one at a time: the frame put in before each step (the
    decoding stays outside the timed step); it ends where none was put in."""

    frame: Any = None

    def __iter__(self) -> Iterator[Any]:
        while self.frame is not None:
            frame, self.frame = self.frame, None
            yield frame


def _run(
    profile: str,
    video: Path,
    calibrate_frames: int | None = None,
    calibration: Any = None,
) -> tuple[list[Any], list[float], Any]:
    """`video` through the profile's pipeline: the results, each frame's time from the
    decoded frame to its result, and the calibration after it."""
    from device.core.progress import Progress
    from device.service import config
    from device.service.config import pipeline_for
    from device.tracking.pipeline import track_frames

    cfg = config.load(None, {"tracking.profile": profile})
    pipeline = pipeline_for(cfg, calibration)
    total, frames = _frames(video, profile)
    handoff = _Handoff()
    stream = Progress(f"bench {profile} {video.name}", total).wrap(
        track_frames(pipeline, handoff, calibrate_frames)
    )
    results, latency = [], []
    while True:
        handoff.frame = next(frames, None)
        start = time.perf_counter()
        result = next(stream, None)
        if result is None:
            break
        latency.append(time.perf_counter() - start)
        results.append(result)
    return results, latency, pipeline.calibration


def _speed(results: list[Any], latency: list[float]) -> dict[str, float]:
    ms = np.array(latency) * 1000
    detected = sum(1 for r in results if r.observation is None or r.observation.detected)
    return {
        "fps": len(ms) / (ms.sum() / 1000),
        "latency_ms_p50": float(np.percentile(ms, 50)),
        "latency_ms_p95": float(np.percentile(ms, 95)),
        "latency_ms_p99": float(np.percentile(ms, 99)),
        "detection_share": detected / len(results),
    }


def _seed_shape_names() -> tuple[str, ...]:
    from hw_sim.synth import SEED_EXPRESSIONS

    return SEED_EXPRESSIONS


def _jitter(results: list[Any]) -> float:
    """Mean over the seed's shapes of the std of the unclamped weight on a still face."""
    rows = [r.unclamped for r in results[WARM_UP:] if r.unclamped]
    stds = [np.std([row[s] for row in rows]) for s in _seed_shape_names()]
    return float(np.mean(stds))


def _lag(results: list[Any], truth: dict[str, Any]) -> float:
    """Frames from the step up in jawOpen until the weight is half-way to its new level."""
    before, after = truth["takes"]["before"], truth["takes"]["open"]
    w = np.array([r.weights.get("jawOpen", 0.0) for r in results])
    low = np.median(w[before[0] + 10 : before[1]])
    high = np.median(w[after[1] - 10 : after[1]])
    crossed = np.nonzero(w[after[0] :] >= (low + high) / 2)[0]
    return float(crossed[0]) if len(crossed) else float("nan")


def _leakage(results: list[Any], truth: dict[str, Any]) -> dict[str, dict[str, float]]:
    """Per motion take, per shape: the largest change of the weight from its median on the
    still, frontal frames at the start (a frame without a face counts as a change of 1)."""
    neutral = truth["takes"]["neutral"]
    names = sorted({k for r in results for k in r.weights})
    w = np.array([[r.weights.get(k, np.nan) for k in names] for r in results])
    rest = np.nanmedian(w[neutral[0] : neutral[1]], axis=0)
    out = {}
    for take in ("roll", "yaw", "pitch", "translation"):
        a, b = truth["takes"][take]
        change = np.nan_to_num(np.abs(w[a:b] - rest), nan=1.0).max(axis=0)
        out[take] = dict(zip(names, change.tolist(), strict=True))
    return out


def measure_profile(profile: str, video: Path | None, synth_dir: Path | None) -> dict[str, Any]:
    """Everything for one profile (runs in the child process)."""
    from hw_sim import evaluate, synth

    cpu = _pin_to_one_cpu()
    out: dict[str, Any] = {"profile": profile, "cpu": cpu}

    if video is not None:
        results, latency, _ = _run(profile, video)
        out.update(_speed(results, latency), frames=len(results))
    else:
        main = synth.cached_video("calib-test", folder=synth_dir)
        truth = synth.load_truth(synth.truth_path(main))
        results, latency, calibration = _run(profile, main, truth["takes"]["calibration"][1])
        out.update(_speed(results, latency), frames=len(results))
        records = [r.to_json() for r in results]
        lag = evaluate.estimate_lag(records, truth)
        out["landmark_error_pct_iod"] = evaluate.landmark_error(records, truth)["mean_pct_iod"]
        out["alignment_lag_frames"] = lag
        out["shapes"] = [asdict(s) for s in evaluate.shape_scores(records, truth, lag=lag)]
        still = synth.cached_video("still", noise=STILL_NOISE, folder=synth_dir)
        out["jitter"] = _jitter(_run(profile, still, calibration=calibration)[0])
        step = synth.cached_video("step", folder=synth_dir)
        step_truth = synth.load_truth(synth.truth_path(step))
        step_results = _run(profile, step, calibration=calibration)[0]
        out["step_lag_frames"] = _lag(step_results, step_truth)
        motion = synth.cached_video("motion", folder=synth_dir)
        motion_truth = synth.load_truth(synth.truth_path(motion))
        motion_results = _run(profile, motion, calibration=calibration)[0]
        out["rotation_leakage"] = _leakage(motion_results, motion_truth)
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def _child(profile: str, video: Path | None, synth_dir: Path | None) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "device.cli.bench_track", "--child", profile]
    if video is not None:
        cmd += ["--video", str(video)]
    if synth_dir is not None:
        cmd += ["--synth-dir", str(synth_dir)]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    # stderr passes through: the child's progress lines and, on failure, its traceback
    done = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, env=env, check=False)
    if done.returncode != 0:
        raise RuntimeError(
            f"bench child for {profile} failed (exit {done.returncode}; its error is above)"
        )
    return json.loads(done.stdout)


def _whole_track(profile: str, video: Path) -> dict[str, float]:
    """`facear track VIDEO` as a user runs it, on one CPU: the whole process's wall time
    (start-up, model loading and decoding included) and its peak RSS, frames streamed from
    the decoder (the bench children hold every decoded frame in memory, which their RSS
    counts)."""
    cpu = min(os.sched_getaffinity(0))
    cmd = [
        "taskset",
        "-c",
        str(cpu),
        sys.executable,
        "-m",
        "device",
        "track",
        str(video),
        "--profile",
        profile,
        "--out",
        os.devnull,
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    seconds = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
        raise RuntimeError(f"facear track for {profile} failed:\n{err[-2000:]}")
    return {"track_process_s": seconds, "track_peak_rss_mb": usage.ru_maxrss / 1024}


def run_bench(video: Path | None, synth_dir: Path | None = None) -> dict[str, Any]:
    if video is None:
        from hw_sim import synth

        for scenario, noise in (
            ("calib-test", 0.0),
            ("still", STILL_NOISE),
            ("step", 0.0),
            ("motion", 0.0),
        ):
            print(f"bench: preparing synthetic video {scenario}", file=sys.stderr, flush=True)
            synth.cached_video(scenario, noise=noise, folder=synth_dir)
    results = {}
    for profile in PROFILES:
        print(f"bench: running profile {profile} on one CPU", file=sys.stderr, flush=True)
        results[profile] = _child(profile, video, synth_dir)
    whole = video
    if whole is None:
        from hw_sim import synth

        whole = synth.cached_video("calib-test", folder=synth_dir)
    for profile in PROFILES:
        print(f"bench: facear track on one CPU, profile {profile}", file=sys.stderr, flush=True)
        results[profile].update(_whole_track(profile, whole))
    return {"input": str(video) if video else "synthetic", "profiles": results}


def format_table(report: dict[str, Any]) -> str:
    seed, default = report["profiles"]["seed"], report["profiles"]["default"]
    rows: list[tuple[str, str, str, str]] = []

    def row(label: str, a: float, b: float, fmt: str = "{:.2f}", ratio: bool = True) -> None:
        r = f"{b / a:.2f}x" if ratio and a else ""
        rows.append((label, fmt.format(a), fmt.format(b), r))

    row("frames per second", seed["fps"], default["fps"], "{:.1f}")
    for p in ("p50", "p95", "p99"):
        row(f"latency {p} (ms)", seed[f"latency_ms_{p}"], default[f"latency_ms_{p}"])
    row(
        "frames that ran detection",
        seed["detection_share"],
        default["detection_share"],
        "{:.1%}",
        ratio=False,
    )
    row("peak RSS (MB)", seed["peak_rss_mb"], default["peak_rss_mb"], "{:.0f}")
    row(
        "  facear track, whole process (s)",
        seed["track_process_s"],
        default["track_process_s"],
        "{:.1f}",
    )
    row(
        "  facear track, peak RSS (MB)",
        seed["track_peak_rss_mb"],
        default["track_peak_rss_mb"],
        "{:.0f}",
    )
    if "jitter" in seed:
        row(
            "landmark error (% IOD)",
            seed["landmark_error_pct_iod"],
            default["landmark_error_pct_iod"],
        )
        row("jitter, still noisy face", seed["jitter"], default["jitter"], "{:.4f}")
        row(
            "lag to a step (frames)",
            seed["step_lag_frames"],
            default["step_lag_frames"],
            "{:.0f}",
            ratio=False,
        )
        seven = _seed_shape_names()
        for take in ("roll", "yaw", "pitch", "translation"):
            s_leak, d_leak = seed["rotation_leakage"][take], default["rotation_leakage"][take]
            row(
                f"max change of the 7 seed shapes, {take}",
                max(s_leak[k] for k in seven),
                max(d_leak[k] for k in seven),
                "{:.3f}",
                ratio=False,
            )
            others = [v for k, v in d_leak.items() if k not in seven]
            if others:
                rows.append(
                    (
                        f"  max change of the other {len(others)} shapes, {take}",
                        "",
                        f"{max(others):.3f}",
                        "",
                    )
                )
        d_shapes = {s["shape"]: s for s in default["shapes"]}
        for s in seed["shapes"]:
            d = d_shapes[s["shape"]]
            for key, label in (
                ("spearman_driven", "spearman"),
                ("pearson_all", "pearson"),
                ("crosstalk", "cross-talk"),
            ):
                row(f"{s['shape']} {label}", s[key], d[key], "{:.3f}", ratio=False)
    width = max(len(r[0]) for r in rows)
    lines = [f"{'':<{width}}  {'seed':>10}  {'default':>10}  {'default/seed':>12}"]
    lines += [f"{a:<{width}}  {b:>10}  {c:>10}  {d:>12}" for a, b, c, d in rows]
    return "\n".join(lines)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "input",
        nargs="?",
        metavar="INPUT",
        help="a video to time both profiles on (default: the synthetic videos, "
        "which add the accuracy, jitter, lag and rotation figures)",
    )


def run(args: argparse.Namespace) -> int:
    report = run_bench(Path(args.input) if args.input else None)
    return print_report(report, args.json, format_table)


def _child_main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--child", required=True, choices=PROFILES)
    ap.add_argument("--video")
    ap.add_argument("--synth-dir")
    a = ap.parse_args()
    import logging

    logging.basicConfig(level=logging.WARNING)
    result = measure_profile(
        a.child, Path(a.video) if a.video else None, Path(a.synth_dir) if a.synth_dir else None
    )
    json.dump(result, sys.stdout)


register_bench(
    Bench(
        "track",
        "the seed and default profiles on the same input, one CPU each: speed, latency, "
        "memory, and on the synthetic videos accuracy, jitter, lag and rotation leakage",
        add_arguments,
        run,
    )
)

if __name__ == "__main__":
    _child_main()
