"""Accuracy of tracking results against the synthetic video's ground truth. Pure: records
(as `facear track` writes them) and the truth document in, figures out."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

INNER_EYE_CORNERS = (39, 42)
OUTER_EYE_CORNERS = (36, 45)


def ranks(x: np.ndarray) -> np.ndarray:
    """Ranks with ties averaged (what Spearman's rho needs)."""
    order = np.argsort(x, kind="mergesort")
    r = np.empty(len(x), dtype=np.float64)
    r[order] = np.arange(len(x), dtype=np.float64)
    _, inverse = np.unique(x, return_inverse=True)
    return (np.bincount(inverse, weights=r) / np.bincount(inverse))[inverse]


def pearson(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> float:
    """Pearson's r; NaN when either side is constant."""
    x, y = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if len(x) < 2 or x.std() == 0 or y.std() == 0:
        return float("nan")
    return float(np.corrcoef(x, y)[0, 1])


def spearman(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> float:
    return pearson(ranks(np.asarray(a, np.float64)), ranks(np.asarray(b, np.float64)))


@dataclass(frozen=True)
class ShapeScore:
    shape: str
    spearman_driven: float  # over test frames where this shape is driven (amount > 0)
    pearson_all: float  # over every test frame
    crosstalk: float  # mean weight where another shape is driven and this one is not
    driven_frames: int


def _shape_arrays(frames: list, shape: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One shape over paired frames: its estimates, its true amounts, and where another
    shape is driven and it is not (where its estimate is cross-talk)."""
    est = np.array([rec["weights"].get(shape, 0.0) for rec, _ in frames])
    true = np.array([gt["amounts"].get(shape, 0.0) for _, gt in frames])
    others = np.array(
        [any(v > 0 for k, v in gt["amounts"].items() if k != shape) for _, gt in frames], dtype=bool
    )
    return est, true, others & ~(true > 0)


def shape_scores(
    records: list[dict[str, Any]], truth: dict[str, Any], take: str = "test", lag: int = 0
) -> list[ShapeScore]:
    """Per-shape figures over the frames of `take` that have a face and weights, pairing the
    record of frame i + `lag` with the truth of frame i (the pipeline's delay)."""
    frames = _paired(records, truth, take, lag)
    scores = []
    for shape in truth["shapes"]:
        est, true, quiet = _shape_arrays(frames, shape)
        driven = true > 0
        rho = spearman(est[driven], true[driven]) if driven.sum() > 2 else float("nan")
        scores.append(
            ShapeScore(
                shape=shape,
                spearman_driven=rho,
                pearson_all=pearson(est, true),
                crosstalk=float(est[quiet].mean()) if quiet.any() else float("nan"),
                driven_frames=int(driven.sum()),
            )
        )
    return scores


def undriven_weights(
    records: list[dict[str, Any]], truth: dict[str, Any], take: str = "test", lag: int = 0
) -> dict[str, float]:
    """Each shape the video never drives: its 95th-percentile weight over the frames of
    `take` (what fires where nothing should), largest first."""
    frames = _paired(records, truth, take, lag)
    names = {k for rec, _ in frames for k in rec["weights"]} - set(truth["shapes"])
    p95 = {
        k: float(np.percentile([rec["weights"].get(k, 0.0) for rec, _ in frames], 95))
        for k in names
    }
    return dict(sorted(p95.items(), key=lambda kv: -kv[1]))


def _paired(
    records: list[dict[str, Any]], truth: dict[str, Any], take: str, lag: int
) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """(record of frame i + `lag`, truth of frame i) over `take`, where the record has a face
    and weights."""
    start, end = truth["takes"][take]
    return [
        (rec, truth["frames"][rec["frame"] - lag])
        for rec in records
        if start <= rec["frame"] - lag < end and rec["face"] and rec["weights"]
    ]


def estimate_lag(
    records: list[dict[str, Any]], truth: dict[str, Any], take: str = "test", max_lag: int = 10
) -> int:
    """The pipeline's delay in frames: the shift that best lines the weights up with the truth
    (highest mean Pearson over the shapes)."""

    def fit(lag: int) -> float:
        r = [s.pearson_all for s in shape_scores(records, truth, take, lag)]
        return float(np.nanmean(r)) if not np.all(np.isnan(r)) else -1.0

    return max(range(max_lag + 1), key=fit)


def landmark_error(records: list[dict[str, Any]], truth: dict[str, Any]) -> dict[str, float]:
    """Mean and 95th-percentile point error in % of the true inter-ocular distance (outer eye
    corners 36-45), over every frame with a face; and the share of frames with a face."""
    errors = []
    for rec in records:
        if not rec["face"]:
            continue
        gt = np.asarray(truth["frames"][rec["frame"]]["landmarks"])
        iod = float(np.linalg.norm(gt[OUTER_EYE_CORNERS[1]] - gt[OUTER_EYE_CORNERS[0]]))
        err = np.linalg.norm(np.asarray(rec["landmarks"]) - gt, axis=1) / iod * 100
        errors.append(err)
    all_err = np.concatenate(errors) if errors else np.array([np.nan])
    per_frame = np.array([e.mean() for e in errors]) if errors else np.array([np.nan])
    return {
        "mean_pct_iod": float(all_err.mean()),
        "p95_frame_pct_iod": float(np.percentile(per_frame, 95)),
        "face_share": len(errors) / max(1, len(records)),
    }


def format_scores(scores: list[ShapeScore], title: str = "") -> str:
    lines = [title] if title else []
    lines.append(
        f"{'shape':<18} {'spearman(driven)':>16} {'pearson(all)':>13} "
        f"{'cross-talk':>11} {'driven':>7}"
    )
    for s in scores:
        lines.append(
            f"{s.shape:<18} {s.spearman_driven:>16.3f} {s.pearson_all:>13.3f} "
            f"{s.crosstalk:>11.3f} {s.driven_frames:>7d}"
        )
    return "\n".join(lines)


@dataclass(frozen=True)
class ShapeSamples:
    """One shape's paired values over a take: where it is driven (estimate, truth), and the
    estimates where another shape is driven and it is not (cross-talk)."""

    est: np.ndarray
    true: np.ndarray
    quiet: np.ndarray


def shape_samples(
    records: list[dict[str, Any]], truth: dict[str, Any], take: str = "test", lag: int = 0
) -> dict[str, ShapeSamples]:
    """Per driven shape of `truth`, its samples (to pool over several videos)."""
    frames = _paired(records, truth, take, lag)
    out = {}
    for shape in truth["shapes"]:
        est, true, quiet = _shape_arrays(frames, shape)
        driven = true > 0
        out[shape] = ShapeSamples(est[driven], true[driven], est[quiet])
    return out


def pooled_scores(per_video: list[dict[str, ShapeSamples]]) -> list[ShapeScore]:
    """Spearman on the driven frames and cross-talk over every video's samples together
    (pearson_all is left NaN: it needs each video's whole take)."""
    names = list(dict.fromkeys(k for v in per_video for k in v))
    scores = []
    for shape in names:
        parts = [v[shape] for v in per_video if shape in v]
        est = np.concatenate([p.est for p in parts])
        true = np.concatenate([p.true for p in parts])
        quiet = np.concatenate([p.quiet for p in parts])
        scores.append(
            ShapeScore(
                shape=shape,
                spearman_driven=spearman(est, true) if len(est) > 2 else float("nan"),
                pearson_all=float("nan"),
                crosstalk=float(quiet.mean()) if len(quiet) else float("nan"),
                driven_frames=len(est),
            )
        )
    return scores


HEAD_AXES = ("roll", "yaw", "pitch")


def _sweeps(truth: dict[str, Any]) -> list[tuple[str, str, str]]:
    """(sweep take, its still reference take, axis) of a head video: "pitch" is measured from
    "neutral", "smile-pitch" from "smile"."""
    out = []
    for take in truth["takes"]:
        ref, _, axis = take.rpartition("-")
        if axis in HEAD_AXES:
            out.append((take, ref or "neutral", axis))
    return out


def head_leakage(
    records: list[dict[str, Any]], truth: dict[str, Any], lag: int = 0
) -> dict[str, dict[str, float]]:
    """Per sweep take of a head video, per shape: the largest change of its weight from its
    median over the last 10 frames of the still take before it (a frame without a face counts
    as a change of 1), with the records `lag` frames behind the truth. A record counts for a
    take when its own frame lies in the take too: a take's last `lag` frames are left out, as
    their records are of the next take's first frames (which may begin with an expression
    held: the jaw take after the pitch sweep read as jawOpen moving 0.58 under pitch), or of
    none past the video's end (no lost face either)."""
    by_frame = {rec["frame"] - lag: rec for rec in records}
    names = sorted({k for rec in records for k in (rec["weights"] or {})})

    def weights(a: int, b: int) -> np.ndarray:
        rows = []
        for i in range(a, b - max(lag, 0)):
            rec = by_frame.get(i)
            w = rec["weights"] if rec is not None and rec["face"] and rec["weights"] else {}
            rows.append([w.get(k, np.nan) for k in names])
        return np.array(rows, dtype=np.float64).reshape(-1, len(names))

    out = {}
    for take, ref, _ in _sweeps(truth):
        a, b = truth["takes"][ref]
        rest = np.nanmedian(weights(max(a, b - 10), b), axis=0)
        change = np.nan_to_num(np.abs(weights(*truth["takes"][take]) - rest), nan=1.0).max(axis=0)
        out[take] = dict(zip(names, change.tolist(), strict=True))
    return out


def head_pose_error(
    records: list[dict[str, Any]], truth: dict[str, Any], lag: int = 0
) -> dict[str, dict[str, float]]:
    """Per axis, over the neutral face's sweep of that axis (takes "roll", "yaw", "pitch"):
    the tracked angle against the truth's head angle, as mean absolute error and mean signed
    error (bias), both absolute (against the truth's "head": the photo's estimated pose plus
    the scripted turn) and relative (each side less its median on the "neutral" take: the
    scripted turn alone, exact). The tracked angle is the head against the camera
    ("rotation_camera", where a record has one: a calibrated default profile's "rotation" is
    from its rest). Degrees; frames without a face are left out."""
    by_frame = {rec["frame"] - lag: rec for rec in records}

    def camera(rec: dict[str, Any]) -> dict[str, float | None]:
        own = rec.get("rotation_camera") or {}
        return own if own.get("pitch") is not None else rec["rotation"]

    def series(take: str, axis: str) -> tuple[np.ndarray, np.ndarray]:
        a, b = truth["takes"][take]
        pairs = [
            (camera(by_frame[i])[axis], truth["frames"][i]["head"][axis])
            for i in range(a, b)
            if i in by_frame and by_frame[i]["face"] and camera(by_frame[i])[axis] is not None
        ]
        arr = np.array(pairs, dtype=np.float64).reshape(-1, 2)
        return arr[:, 0], arr[:, 1]

    out = {}
    for axis in HEAD_AXES:
        if axis not in truth["takes"] or "neutral" not in truth["takes"]:
            continue
        est, true = series(axis, axis)
        rest_est, rest_true = series("neutral", axis)
        rel = (
            (est - np.median(rest_est)) - (true - np.median(rest_true))
            if len(rest_est)
            else est * np.nan
        )
        out[axis] = {
            "mae": float(np.abs(est - true).mean()) if len(est) else float("nan"),
            "bias": float((est - true).mean()) if len(est) else float("nan"),
            "mae_relative": float(np.abs(rel).mean()) if len(rel) else float("nan"),
            "bias_relative": float(rel.mean()) if len(rel) else float("nan"),
            "frames": len(est),
        }
    return out
