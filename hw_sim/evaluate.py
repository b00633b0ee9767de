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


def shape_scores(
    records: list[dict[str, Any]], truth: dict[str, Any], take: str = "test", lag: int = 0
) -> list[ShapeScore]:
    """Per-shape figures over the frames of `take` that have a face and weights, pairing the
    record of frame i + `lag` with the truth of frame i (the pipeline's delay)."""
    frames = _paired(records, truth, take, lag)
    scores = []
    for shape in truth["shapes"]:
        est = np.array([rec["weights"].get(shape, 0.0) for rec, _ in frames])
        true = np.array([gt["amounts"].get(shape, 0.0) for _, gt in frames])
        others = np.array([any(v > 0 for k, v in gt["amounts"].items() if k != shape)
                           for _, gt in frames], dtype=bool)  # fmt: skip
        driven = true > 0
        quiet = others & ~driven
        rho = spearman(est[driven], true[driven]) if driven.sum() > 2 else float("nan")
        scores.append(ShapeScore(
            shape=shape,
            spearman_driven=rho,
            pearson_all=pearson(est, true),
            crosstalk=float(est[quiet].mean()) if quiet.any() else float("nan"),
            driven_frames=int(driven.sum()),
        ))  # fmt: skip
    return scores


def undriven_weights(
    records: list[dict[str, Any]], truth: dict[str, Any], take: str = "test", lag: int = 0
) -> dict[str, float]:
    """Each shape the video never drives: its 95th-percentile weight over the frames of
    `take` (what fires where nothing should), largest first."""
    frames = _paired(records, truth, take, lag)
    names = {k for rec, _ in frames for k in rec["weights"]} - set(truth["shapes"])
    p95 = {k: float(np.percentile([rec["weights"].get(k, 0.0) for rec, _ in frames], 95))
           for k in names}  # fmt: skip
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
    lines.append(f"{'shape':<18} {'spearman(driven)':>16} {'pearson(all)':>13} "
                 f"{'cross-talk':>11} {'driven':>7}")  # fmt: skip
    for s in scores:
        lines.append(f"{s.shape:<18} {s.spearman_driven:>16.3f} {s.pearson_all:>13.3f} "
                     f"{s.crosstalk:>11.3f} {s.driven_frames:>7d}")  # fmt: skip
    return "\n".join(lines)
