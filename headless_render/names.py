"""Blendshape names: the ARKit names the pipeline produces, the names rigs use for them.

A rig's target names are mapped to ARKit names by, in order:
1. the user's table (config `render.name_map`, `facear render --map`), exact name;
2. the seed's names (left_brow_raise, jaw_open, ...) through device.core.arkit.SEED_TO_ARKIT;
3. the ARKit name itself, compared without case, "_" and "." and with a namespace prefix
   ("blendShape1.", "ARKit_", "BS_") dropped; side suffixes _L/_R, .L/.R, Left/Right,
   _left/_right are accepted, as avatar tools export them (eyeBlink_L, EyeBlinkLeft,
   mouthSmile_R ...);
4. a small table of other common spellings (browInnerUp_L/R halves excepted).
A name none of these maps is kept in the rig under its own name and reported as unknown.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping

from device.core.arkit import ARKIT_NAMES, SEED_TO_ARKIT

_ARKIT_BY_KEY = {n.lower(): n for n in ARKIT_NAMES}

# Other spellings seen in exported avatars and rigs, keyed after normalisation (_key).
_ALIASES = {
    "blinkleft": "eyeBlinkLeft", "blinkright": "eyeBlinkRight",
    "eyeclosedleft": "eyeBlinkLeft", "eyeclosedright": "eyeBlinkRight",
    "smileleft": "mouthSmileLeft", "smileright": "mouthSmileRight",
    "mouthopen": "jawOpen", "jawdrop": "jawOpen",
    "browraiseleft": "browOuterUpLeft", "browraiseright": "browOuterUpRight",
    "browupleft": "browOuterUpLeft", "browupright": "browOuterUpRight",
    "frownleft": "mouthFrownLeft", "frownright": "mouthFrownRight",
    "puff": "cheekPuff", "tongue": "tongueOut",
}  # fmt: skip

_SIDE = (
    (re.compile(r"[_.\- ](l|left)$", re.I), "left"),
    (re.compile(r"[_.\- ](r|right)$", re.I), "right"),
    (re.compile(r"(?<=[a-z])L$"), "left"),
    (re.compile(r"(?<=[a-z])R$"), "right"),
)


def _key(name: str) -> str:
    """Lower case, namespace prefix dropped, side suffix spelled left/right, no separators."""
    base = re.split(r"[|:]", name.strip())[-1]
    if "." in base:
        tail = base.rpartition(".")[2]
        if tail.lower() not in ("l", "r", "left", "right"):
            base = tail
    base = re.sub(r"^(?:arkit|bs|blendshape\d*)[_\-.]", "", base, flags=re.I)
    for pattern, side in _SIDE:
        m = pattern.search(base)
        if m:
            base = base[: m.start()] + side
            break
    return re.sub(r"[_.\- ]", "", base).lower()


def to_arkit(name: str, table: Mapping[str, str] | None = None) -> str | None:
    """The ARKit name `name` denotes, or None."""
    if table and name in table:
        return table[name]
    if name in SEED_TO_ARKIT:
        return SEED_TO_ARKIT[name]
    if name.lower() in _ARKIT_BY_KEY:
        return _ARKIT_BY_KEY[name.lower()]
    key = _key(name)
    if key in _ARKIT_BY_KEY:
        return _ARKIT_BY_KEY[key]
    if key in _ALIASES:
        return _ALIASES[key]
    # seed names with other separators/case: "Jaw Open", "jawopen"
    for seed, arkit in SEED_TO_ARKIT.items():
        if key == seed.replace("_", ""):
            return arkit
    return None


def map_names(
    names: Iterable[str], table: Mapping[str, str] | None = None
) -> tuple[list[str], list[str]]:
    """(rig names, unknown): each source name's ARKit name, or itself when unknown."""
    mapped: list[str] = []
    unknown: list[str] = []
    for name in names:
        arkit = to_arkit(name, table)
        if arkit is None:
            unknown.append(name)
            mapped.append(name)
        else:
            mapped.append(arkit)
    return mapped, unknown


def parse_table(entries: Iterable[str] | Mapping[str, str] | None) -> dict[str, str]:
    """A name-mapping table from {"src": "dst"} or ["src=dst", ...]."""
    if entries is None:
        return {}
    if isinstance(entries, Mapping):
        return {str(k): str(v) for k, v in entries.items()}
    table = {}
    for entry in entries:
        src, sep, dst = str(entry).partition("=")
        if not sep or not src.strip() or not dst.strip():
            raise ValueError(f"name mapping {entry!r}: expected SOURCE=ARKITNAME")
        table[src.strip()] = dst.strip()
    return table


def parse_weights(text: str) -> dict[str, float]:
    """`jawOpen=1,eyeBlinkLeft=0.5` -> {"jawOpen": 1.0, "eyeBlinkLeft": 0.5}; seed names
    are accepted and mapped. Raises ValueError naming the bad entry."""
    weights: dict[str, float] = {}
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        name, sep, value = part.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"{part!r}: expected NAME=VALUE")
        try:
            w = float(value)
        except ValueError:
            raise ValueError(f"{part!r}: {value!r} is not a number") from None
        if w != w or abs(w) == float("inf"):
            raise ValueError(f"{part!r}: not a finite number")
        weights[SEED_TO_ARKIT.get(name, name)] = w
    return weights
