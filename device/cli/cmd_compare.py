"""`facear compare`: our track of a video against a peer's per-frame reference (MediaPipe
Face Landmarker's blendshapes and head angles): Pearson per shape with a lag search, per clip
and averaged over clips. The maths is `device/agreement.py`."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from device.config import ConfigError
from device.core import agreement
from device.core.arkit import ARKIT_NAMES, SEED_ARKIT
from device.core.errors import InputError

REF_SUFFIX = "_mediapipe.jsonl"
MAX_FRAME = 10_000_000  # a frame index beyond this is a corrupt file, not a long video

EXIT_CODES = """folders: every REFDIR/NAME_mediapipe.jsonl pairs with TRACKDIR/NAME.jsonl (a
reference without a track is skipped with a note on stderr; none paired is an error).

r is Pearson's over the frames where both files have a face and the value, at the lag in
[-L, L] frames that gives the highest r (lag > 0: our track is late). A signal constant in
either file (or with fewer than 3 paired frames) has no r: shown "-", left out of the means,
and counted in the table's "undef" column. A shape whose reference never moves over a clip
(its range, max - min, under 0.2) is marked "~" there: its r follows the peer's noise; the
"moving" column is the mean over the other clips. The reference's pitch is negated
(MediaPipe's pitch > 0 is nose down, ours nose up); yaw and roll are compared as they are.

exit status:
  0   compared
  2   a file or folder missing or unreadable, a line that is not a track/reference record
      (the message names the file and line), or no pair in the folder form
  78  bad flag value (--shapes name not an ARKit shape, --max-lag < 0)
  1   unexpected error"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare",
        help="Pearson per shape and head angle of `facear track` output against a peer's "
        "reference (MediaPipe *_mediapipe.jsonl), with a lag search; a file pair or two folders",
        description="Compare TRACK (`facear track` JSON Lines) with REF (a reference in the\n"
        "format of the development data's *_mediapipe.jsonl: per frame {frame, face, weights,\n"
        "rotation}): two files, or two folders (see below). Prints per shape and head angle\n"
        "the best-lag r per clip and its mean over clips, then a line for the seed's seven\n"
        "shapes.",
        epilog=EXIT_CODES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("track", metavar="TRACK", help="`facear track` output, or a folder of them")
    p.add_argument("ref", metavar="REF", help="reference JSON Lines, or a folder of them")
    p.add_argument(
        "--shapes",
        metavar="A,B,...",
        help="only these ARKit shapes (default: every shape present in both files)",
    )
    add_max_lag(p)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=run)


def add_max_lag(p: argparse.ArgumentParser) -> None:
    """--max-lag, shared with `facear bench real`."""
    p.add_argument(
        "--max-lag",
        type=int,
        default=agreement.MAX_LAG,
        metavar="L",
        help=f"lag search in frames, -L..L (default {agreement.MAX_LAG})",
    )


# -- reading ----------------------------------------------------------------------------------


def _number_or_none(v: Any) -> bool:
    return v is None or (isinstance(v, int | float) and not isinstance(v, bool))


def _check_record(doc: Any) -> str | None:
    """What is wrong with one record (None: nothing)."""
    if not isinstance(doc, dict):
        return "not a JSON object"
    frame = doc.get("frame")
    if not isinstance(frame, int) or isinstance(frame, bool) or not 0 <= frame <= MAX_FRAME:
        return f'"frame" must be an integer in [0, {MAX_FRAME}], got {frame!r}'
    if not isinstance(doc.get("face"), bool):
        return f'"face" must be true or false, got {doc.get("face")!r}'
    weights = doc.get("weights", {})
    if not isinstance(weights, dict) or not all(_number_or_none(v) for v in weights.values()):
        return '"weights" must be an object of numbers'
    rotation = doc.get("rotation") or {}
    if not isinstance(rotation, dict) or not all(_number_or_none(v) for v in rotation.values()):
        return '"rotation" must be an object {"pitch", "yaw", "roll"} of numbers or null'
    return None


def read_records(path: Path) -> list[dict[str, Any]]:
    """The records of one JSON Lines file; InputError naming the file and line otherwise."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read ({e})") from None
    records, seen = [], set()
    for no, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            doc = json.loads(line)
        except json.JSONDecodeError as e:
            raise InputError(f"{path}:{no}: not JSON ({e.msg})") from None
        problem = _check_record(doc)
        if problem is None and doc["frame"] in seen:
            problem = f"frame {doc['frame']} appears twice"
        if problem:
            raise InputError(
                f"{path}:{no}: {problem} (expected one record a line: "
                '{"frame", "face", "weights", "rotation"})'
            )
        seen.add(doc["frame"])
        records.append(doc)
    if not records:
        raise InputError(f"{path}: no records (expected JSON Lines, one frame a line)")
    return records


def pair_inputs(track: Path, ref: Path) -> list[tuple[str, Path, Path]]:
    """(clip name, track file, reference file) for two files or two folders."""
    for p in (track, ref):
        if not p.exists():
            raise InputError(f"{p}: no such file or folder")
    if track.is_dir() != ref.is_dir():
        raise InputError(f"{track}, {ref}: give two files or two folders, not one of each")
    if not track.is_dir():
        return [(track.stem, track, ref)]
    pairs = []
    for r in sorted(ref.glob("*" + REF_SUFFIX)):
        name = r.name[: -len(REF_SUFFIX)]
        t = track / f"{name}.jsonl"
        if t.is_file():
            pairs.append((name, t, r))
        else:
            print(f"facear compare: {r.name}: no {t} beside it, skipped", file=sys.stderr)
    if not pairs:
        raise InputError(
            f"{track}, {ref}: no pair (expected NAME.jsonl in {track} for "
            f"NAME{REF_SUFFIX} in {ref})"
        )
    return pairs


# -- reporting --------------------------------------------------------------------------------


def parse_shapes(spec: str | None) -> list[str] | None:
    if spec is None:
        return None
    names = [s.strip() for s in spec.split(",") if s.strip()]
    bad = [n for n in names if n not in ARKIT_NAMES]
    if bad or not names:
        raise ConfigError("--shapes", spec, "a comma-separated list of ARKit shape names")
    return names


def compare_files(
    pairs: list[tuple[str, Path, Path]], shapes: list[str] | None, max_lag: int
) -> dict[str, Any]:
    clips = []
    for name, t, r in pairs:
        c = agreement.compare_clip(read_records(t), read_records(r), shapes, max_lag)
        clips.append({"name": name, "track": str(t), "ref": str(r), **c})
    return {"max_lag": max_lag, "clips": clips, "mean": agreement.summary(clips)}


def cell(fit: dict[str, Any] | None, with_lag: bool = True) -> str:
    """r@lag; "~" after it where the reference does not move (agreement.MOVING_RANGE)."""
    if fit is None or fit.get("r") is None:
        return "-"
    r = fit["r"]
    flat = "" if agreement.reference_moves(fit) else "~"
    return (f"{r:.2f}@{fit['lag']:+d}" if with_lag else f"{r:.2f}") + flat


def format_table(report: dict[str, Any]) -> str:
    clips = report["clips"]
    mean = report["mean"]
    heads = [c["name"][:12] for c in clips]
    rows = [
        (n, [cell(c["shapes"].get(n)) for c in clips], mean["shapes"][n]) for n in mean["shapes"]
    ]
    rows += [
        (a, [cell(c["angles"].get(a)) for c in clips], mean["angles"][a]) for a in agreement.ANGLES
    ]
    width = max([5, *(len(n) for n, _, _ in rows)])
    colw = max([8, *(len(h) for h in heads)])
    lines = [
        f"best-lag Pearson r (r@lag in frames, lag > 0: ours late) over frames where both have "
        f"a face; lag search +/-{report['max_lag']}; reference pitch negated",
        f"{'shape':<{width}}  "
        + "  ".join(f"{h:>{colw}}" for h in heads)
        + f"  {'mean':>6}  {'undef':>5}  {'moving':>6}",
    ]
    for n, cells, m in rows:
        moving = figure(m["r_moving"]) if "r_moving" in m else ""
        lines.append(
            f"{n:<{width}}  "
            + "  ".join(f"{c:>{colw}}" for c in cells)
            + f"  {figure(m['r']):>6}  {m['undefined']:>5}  {moving:>6}"
        )
    lines.append("head angles, mean absolute difference in degrees, each less its median:")
    for a in agreement.ANGLES:
        cells = [figure(c["angles"].get(a, {}).get("difference")) for c in clips]
        lines.append(
            f"{a + '_diff':<{width}}  "
            + "  ".join(f"{c:>{colw}}" for c in cells)
            + f"  {figure(mean['angles'][a].get('difference')):>6}"
        )
    lines.append(seed_line(mean))
    return "\n".join(lines)


def figure(value: float | None) -> str:
    """A mean r or difference to two decimals; "-" where it is undefined."""
    return "-" if value is None else f"{value:.2f}"


def seed_line(mean: dict[str, Any]) -> str:
    parts = []
    for n in SEED_ARKIT:
        r = mean["seed_shapes"][n]["r"]
        parts.append(f"{n} {'-' if r is None else f'{r:.2f}'}")
    return "seed shapes (mean r over clips): " + ", ".join(parts)


def run(args: argparse.Namespace) -> int:
    if args.max_lag < 0:
        raise ConfigError("--max-lag", args.max_lag, "an integer >= 0")
    shapes = parse_shapes(args.shapes)
    report = compare_files(pair_inputs(Path(args.track), Path(args.ref)), shapes, args.max_lag)
    if args.json:
        print(json.dumps(report, indent=2, allow_nan=False))
    else:
        print(format_table(report))
    return 0
