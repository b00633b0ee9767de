"""Agreement of two per-frame tracks of the same video (ours and a peer's): Pearson's r per
signal with a search over a small frame lag, per clip and averaged over clips; for the head
angles also the median-removed mean absolute difference in degrees. Pure: parsed
records in, figures out (reading the files is `device/cmd_compare.py`'s job).

A record is one frame as `facear track` writes it: {"frame", "face", "weights", "rotation"}.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from device.core.arkit import SEED_ARKIT

ANGLES: tuple[str, ...] = ("pitch", "yaw", "roll")
MAX_LAG = 5
MIN_PAIRS = 3  # fewer paired frames than this: no r
# A reference weight whose range over a clip (max - min) stays below this never shows the
# expression there: its r is agreement with the peer's noise (the Obama clip's brows span
# 0.001), so the means also come over only the clips whose reference moves (`r_moving`).
MOVING_RANGE = 0.2


def reference_moves(fit: dict[str, Any]) -> bool:
    """Whether a shape's fit (compare_clip's) has a reference that moves over its clip; one
    without a range (a head angle) is not known to be still."""
    return bool(fit.get("ref_range", MOVING_RANGE) >= MOVING_RANGE)


@dataclass(frozen=True)
class LagFit:
    """The best lag's r (None: undefined, a side constant or too few pairs), the lag in
    frames (> 0: the first series is late, its frame i + lag pairs with the second's i) and
    the number of paired frames at that lag."""

    r: float | None
    lag: int | None
    pairs: int


def pearson(x: np.ndarray, y: np.ndarray) -> float | None:
    """Pearson's r over the finite pairs; None where fewer than MIN_PAIRS or a side has no
    spread (r is undefined there, not 0)."""
    ok = np.isfinite(x) & np.isfinite(y)
    a, b = x[ok], y[ok]
    if len(a) < MIN_PAIRS:
        return None
    a, b = a - a.mean(), b - b.mean()
    den = math.sqrt(float(a @ a) * float(b @ b))
    # a spread below rounding noise of the values is none
    if den <= 1e-12 * max(1.0, float(np.abs(x[ok]).max()), float(np.abs(y[ok]).max())):
        return None
    return max(-1.0, min(1.0, float(a @ b) / den))


def shifted(x: np.ndarray, y: np.ndarray, lag: int) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (x[i + lag], y[i]) over the i where both indices exist."""
    n = min(len(x), len(y))
    if lag >= 0:
        return x[lag:n], y[: max(0, n - lag)]
    return x[: max(0, n + lag)], y[-lag:n]


def lag_order(max_lag: int) -> list[int]:
    """0, -1, 1, -2, 2, ...: a tie goes to the smaller shift."""
    return [0] + [s * k for k in range(1, max_lag + 1) for s in (-1, 1)]


def best_lag_pearson(
    x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray, max_lag: int = MAX_LAG
) -> LagFit:
    """The lag in [-max_lag, max_lag] with the highest r between x (late by the lag) and y.
    NaN marks a frame without a value on that side (no face, no weight)."""
    xa, ya = np.asarray(x, np.float64), np.asarray(y, np.float64)
    best = LagFit(None, None, 0)
    for lag in lag_order(max_lag):
        a, b = shifted(xa, ya, lag)
        r = pearson(a, b)
        if r is not None and (best.r is None or r > best.r):
            best = LagFit(r, lag, int((np.isfinite(a) & np.isfinite(b)).sum()))
    return best


def median_removed_difference(x: np.ndarray, y: np.ndarray, lag: int) -> float | None:
    """The mean absolute difference of x (late by `lag`) and y, each less its median over
    the finite pairs: how far two angle tracks that may sit at different zeros (ours from
    level or from a calibration's rest, the peer's from its own) part, in their units."""
    a, b = shifted(x, y, lag)
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < MIN_PAIRS:
        return None
    a, b = a[ok], b[ok]
    return float(np.mean(np.abs((a - np.median(a)) - (b - np.median(b)))))


def series(
    records: Iterable[dict[str, Any]], name: str, length: int, sign: float = 1.0
) -> np.ndarray:
    """One signal by frame index (a weight, or an angle of ANGLES times `sign`); NaN where the
    frame is absent, has no face or lacks the value."""
    out = np.full(length, np.nan)
    for rec in records:
        i = rec["frame"]
        if not rec.get("face") or not 0 <= i < length:
            continue
        source = rec.get("rotation") if name in ANGLES else rec.get("weights")
        v = (source or {}).get(name)
        if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
            out[i] = sign * float(v)
    return out


def weight_names(records: Iterable[dict[str, Any]]) -> set[str]:
    return {k for rec in records for k in (rec.get("weights") or {})}


def compare_clip(
    track: list[dict[str, Any]],
    ref: list[dict[str, Any]],
    shapes: Sequence[str] | None = None,
    max_lag: int = MAX_LAG,
    ref_pitch_sign: float = -1.0,
) -> dict[str, Any]:
    """Per shape (default: every name in both) and per head angle, the best-lag r of our
    track against the reference. The reference's pitch is multiplied by `ref_pitch_sign`
    (MediaPipe's pitch > 0 is nose down, ours nose up)."""
    names = sorted(weight_names(track) & weight_names(ref)) if shapes is None else list(shapes)
    length = 1 + max((rec["frame"] for rec in [*track, *ref]), default=-1)
    faces = {r["frame"] for r in track if r.get("face")} & {
        r["frame"] for r in ref if r.get("face")
    }

    def fit(name: str, sign: float) -> dict[str, Any]:
        x, y = series(track, name, length), series(ref, name, length, sign)
        f = best_lag_pearson(x, y, max_lag)
        out: dict[str, Any] = {"r": f.r, "lag": f.lag, "pairs": f.pairs}
        if name in ANGLES:  # in degrees, at the best lag (0 where r is undefined)
            out["difference"] = median_removed_difference(x, y, f.lag or 0)
        else:  # how far the reference moves over the clip (MOVING_RANGE)
            out["ref_range"] = float(np.ptp(y[np.isfinite(y)])) if np.isfinite(y).any() else 0.0
        return out

    return {
        "frames": length,
        "frames_both_face": len(faces),
        "shapes": {n: fit(n, 1.0) for n in names},
        "angles": {a: fit(a, ref_pitch_sign if a == "pitch" else 1.0) for a in ANGLES},
    }


def mean_over_clips(clips: Sequence[dict[str, Any]], group: str) -> dict[str, dict[str, Any]]:
    """Per name in `group` ("shapes" or "angles"): the mean over clips of the per-clip
    best-lag r, the number of clips in it, and how many clips had it undefined (left out);
    for shapes also that mean over the clips whose reference moves (MOVING_RANGE) and their
    number."""
    names = sorted({n for c in clips for n in c[group]})
    out = {}
    for n in names:
        rs = [c[group][n]["r"] if n in c[group] else None for c in clips]
        defined = [r for r in rs if r is not None]
        out[n] = {
            "r": float(np.mean(defined)) if defined else None,
            "clips": len(defined),
            "undefined": len(rs) - len(defined),
        }
        if group == "shapes":
            moving = [
                c[group][n]["r"]
                for c in clips
                if n in c[group] and c[group][n]["r"] is not None and reference_moves(c[group][n])
            ]
            out[n]["r_moving"] = float(np.mean(moving)) if moving else None
            out[n]["clips_moving"] = len(moving)
        if group == "angles":
            known = [
                c[group][n]["difference"]
                for c in clips
                if n in c[group] and c[group][n]["difference"] is not None
            ]
            out[n]["difference"] = float(np.mean(known)) if known else None
    return out


def summary(clips: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The clips' means: every shape, the head angles, and the seed's seven shapes."""
    shapes = mean_over_clips(clips, "shapes")
    return {
        "shapes": shapes,
        "angles": mean_over_clips(clips, "angles"),
        "seed_shapes": {
            n: shapes.get(
                n,
                {
                    "r": None,
                    "clips": 0,
                    "undefined": len(clips),
                    "r_moving": None,
                    "clips_moving": 0,
                },
            )
            for n in SEED_ARKIT
        },
    }
