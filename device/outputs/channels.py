"""The servo channel map and its safety rules. Pure: no I/O, no clock (callers pass `now`).

Each channel is driven by one weight (an ARKit name) or one rotation (pitch, yaw, roll).
The value's input range maps linearly onto the pulse range [min_us, max_us] (reversed with
`invert`); anything outside the input range, NaN, infinity or a missing key can never produce
a pulse outside [min_us, max_us]. A deadband ignores target changes smaller than
`deadband_us`, and the pulse moves at most `slew_us_per_s` per second.

Failsafe: when no face has been seen for `hold_s` (face lost, or the pipeline stopped sending),
every channel eases linearly to its neutral pulse over `ease_s`. On shutdown the caller ramps
to neutral over a bounded time with `shutdown_ramp`.
"""

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from device.config import ConfigError
from device.core.arkit import ARKIT_NAMES
from device.outputs.sample import ROTATIONS, Sample

MAX_CHANNELS = 32  # channel numbers 0..31 (the facear frame carries at most 32 values)
PULSE_LIMITS = (100.0, 4000.0)  # what any of our wire protocols can carry, in microseconds
SOURCES = ARKIT_NAMES + ROTATIONS
WEIGHT_INPUT = (0.0, 1.0)
ROTATION_INPUT = (-30.0, 30.0)  # degrees


@dataclass(frozen=True)
class ChannelSpec:
    channel: int
    source: str
    min_us: float = 1000.0
    max_us: float = 2000.0
    neutral_us: float | None = None  # None: the pulse for input 0 (weight 0, rotation 0)
    invert: bool = False
    input_min: float | None = None  # None: 0 for a weight, -30 degrees for a rotation
    input_max: float | None = None  # None: 1 for a weight, +30 degrees for a rotation
    deadband_us: float = 2.0
    slew_us_per_s: float = 4000.0  # 0 = no limit

    @property
    def is_rotation(self) -> bool:
        return self.source in ROTATIONS

    @property
    def input_range(self) -> tuple[float, float]:
        lo, hi = ROTATION_INPUT if self.is_rotation else WEIGHT_INPUT
        return (
            lo if self.input_min is None else self.input_min,
            hi if self.input_max is None else self.input_max,
        )

    @property
    def neutral(self) -> float:
        if self.neutral_us is not None:
            return clamp(self.neutral_us, self.min_us, self.max_us)
        return pulse_for(self, 0.0)


def clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


def pulse_for(spec: ChannelSpec, value: float | None) -> float:
    """The pulse (microseconds) for an input value; neutral for None or a non-finite value.
    Always within [min_us, max_us]."""
    if value is None or not isinstance(value, int | float) or not math.isfinite(value):
        return spec.neutral
    lo, hi = spec.input_range
    f = clamp((float(value) - lo) / (hi - lo), 0.0, 1.0)
    if spec.invert:
        f = 1.0 - f
    return clamp(spec.min_us + f * (spec.max_us - spec.min_us), spec.min_us, spec.max_us)


# ---- config: a list of tables, validated with messages naming the key and the value ----

_FIELDS: dict[str, type] = {
    "channel": int,
    "source": str,
    "min_us": float,
    "max_us": float,
    "neutral_us": float,
    "invert": bool,
    "input_min": float,
    "input_max": float,
    "deadband_us": float,
    "slew_us_per_s": float,
}


def parse_channels(value: Any, key: str = "serial.channels") -> list[ChannelSpec]:
    """Validate a list of channel tables ([[serial.channels]] in TOML) into ChannelSpecs."""
    if not isinstance(value, list):
        raise ConfigError(key, value, "a list of tables ([[serial.channels]] entries)")
    specs: list[ChannelSpec] = []
    seen: set[int] = set()
    for i, entry in enumerate(value):
        where = f"{key}[{i}]"
        if not isinstance(entry, Mapping):
            raise ConfigError(where, entry, "a table with channel and source")
        spec = _parse_one(entry, where)
        if spec.channel in seen:
            raise ConfigError(f"{where}.channel", spec.channel, "a channel number used once")
        seen.add(spec.channel)
        specs.append(spec)
    return specs


def _parse_one(entry: Mapping[str, Any], where: str) -> ChannelSpec:
    args = _typed_fields(entry, where)
    for required in ("channel", "source"):
        if required not in args:
            raise ConfigError(f"{where}.{required}", None, f"a {required} (it is required)")
    if not 0 <= args["channel"] < MAX_CHANNELS:
        accepted = f"an integer in [0, {MAX_CHANNELS - 1}]"
        raise ConfigError(f"{where}.channel", args["channel"], accepted)
    if args["source"] not in SOURCES:
        accepted = "an ARKit blendshape name (e.g. jawOpen) or pitch, yaw, roll"
        raise ConfigError(f"{where}.source", args["source"], accepted)
    spec = ChannelSpec(**args)
    _check_ranges(spec, where)
    return spec


def _typed_fields(entry: Mapping[str, Any], where: str) -> dict[str, Any]:
    args: dict[str, Any] = {}
    for name, v in entry.items():
        kind = _FIELDS.get(name)
        if kind is None:
            raise ConfigError(f"{where}.{name}", v, "a channel key: " + ", ".join(_FIELDS))
        if kind is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if type(v) is not kind or (isinstance(v, float) and not math.isfinite(v)):
            accepted = {int: "an integer", float: "a number", bool: "a boolean", str: "a string"}
            raise ConfigError(f"{where}.{name}", v, accepted[kind])
        args[name] = v
    return args


def _check_ranges(spec: ChannelSpec, where: str) -> None:
    lo, hi = PULSE_LIMITS
    for name in ("min_us", "max_us"):
        value = getattr(spec, name)
        if not lo <= value <= hi:
            raise ConfigError(f"{where}.{name}", value, f"microseconds in [{lo:g}, {hi:g}]")
    if spec.min_us >= spec.max_us:
        raise ConfigError(f"{where}.max_us", spec.max_us, f"more than min_us ({spec.min_us:g})")
    if spec.neutral_us is not None and not spec.min_us <= spec.neutral_us <= spec.max_us:
        accepted = f"microseconds in [min_us, max_us] = [{spec.min_us:g}, {spec.max_us:g}]"
        raise ConfigError(f"{where}.neutral_us", spec.neutral_us, accepted)
    in_lo, in_hi = spec.input_range
    if in_lo >= in_hi:
        raise ConfigError(f"{where}.input_max", in_hi, f"more than input_min ({in_lo:g})")
    if spec.deadband_us < 0:
        raise ConfigError(f"{where}.deadband_us", spec.deadband_us, "a number >= 0")
    if spec.slew_us_per_s < 0:
        accepted = "a number >= 0 (0 = no limit)"
        raise ConfigError(f"{where}.slew_us_per_s", spec.slew_us_per_s, accepted)


def check_channels(value: Any, key: str) -> list[dict[str, Any]]:
    """The config Key's validator: the tables as given, once they parse."""
    parse_channels(value, key)
    return [dict(e) for e in value]


class InlineTable(dict[str, Any]):
    """A default channel table that prints as a TOML inline table, one per line, in
    `facear config --print-default` (the config printer writes list items with repr)."""

    def __repr__(self) -> str:
        def fmt(v: Any) -> str:
            if isinstance(v, bool):
                return "true" if v else "false"
            if isinstance(v, str):
                return f'"{v}"'
            return f"{v:g}" if isinstance(v, float) else str(v)

        return "\n    {" + ", ".join(f"{k} = {fmt(v)}" for k, v in self.items()) + "}"


DEFAULT_CHANNELS = [
    InlineTable(channel=0, source="jawOpen", min_us=1000.0, max_us=2000.0),
    InlineTable(channel=1, source="eyeBlinkLeft", min_us=1000.0, max_us=2000.0),
    InlineTable(channel=2, source="eyeBlinkRight", min_us=1000.0, max_us=2000.0),
    InlineTable(channel=3, source="mouthSmileLeft", min_us=1000.0, max_us=2000.0),
    InlineTable(channel=4, source="mouthSmileRight", min_us=1000.0, max_us=2000.0),
    InlineTable(channel=5, source="yaw", min_us=1000.0, max_us=2000.0, input_min=-30.0,
                input_max=30.0),
]  # fmt: skip


# ---- the moving part: targets, deadband, slew, failsafe ----


@dataclass(frozen=True)
class Command:
    """The pulses to send now, one per spec (in spec order), and the frame's flags."""

    pulses: tuple[float, ...]
    face: bool
    calibrating: bool
    failsafe: bool


class ChannelMixer:
    """Turns a stream of Samples into pulses, one `update` per send tick.

    `update(now, sample)`: `sample` is the newest Sample if one arrived since the last tick,
    else None. `now` is a monotonic time in seconds (the caller's clock)."""

    MAX_DT = 0.25  # a stalled caller does not earn a huge slew step

    def __init__(self, specs: Sequence[ChannelSpec], hold_s: float = 0.5, ease_s: float = 1.0):
        self.specs = tuple(specs)
        self.hold_s = hold_s
        self.ease_s = ease_s
        self.positions = [s.neutral for s in self.specs]
        self.targets = list(self.positions)
        self._last_now: float | None = None
        self._last_face_at: float | None = None
        self._calibrating = False
        self._face = False
        self._ease_from: list[float] | None = None
        self._ease_start = 0.0

    @property
    def in_failsafe(self) -> bool:
        return self._ease_from is not None

    def update(self, now: float, sample: Sample | None) -> Command:
        dt = 0.0 if self._last_now is None else clamp(now - self._last_now, 0.0, self.MAX_DT)
        self._last_now = now
        if sample is not None:
            self._calibrating = sample.calibrating
            self._face = sample.face
            if sample.face:
                self._last_face_at = now
                self._set_targets(sample)
        tracking = self._last_face_at is not None and now - self._last_face_at <= self.hold_s
        if tracking:
            self._ease_from = None
        else:
            self._ease_targets(now)
        for i, spec in enumerate(self.specs):
            self.positions[i] = _slew(self.positions[i], self.targets[i], spec.slew_us_per_s, dt)
            self.positions[i] = clamp(self.positions[i], spec.min_us, spec.max_us)
        return Command(
            tuple(self.positions), self._face and tracking, self._calibrating, not tracking
        )

    def _set_targets(self, sample: Sample) -> None:
        for i, spec in enumerate(self.specs):
            target = pulse_for(spec, sample.value(spec.source))
            if abs(target - self.targets[i]) >= spec.deadband_us or target == spec.neutral:
                self.targets[i] = target

    def _ease_targets(self, now: float) -> None:
        if self._ease_from is None:
            self._ease_from = list(self.positions)
            self._ease_start = now
        k = 1.0 if self.ease_s <= 0 else clamp((now - self._ease_start) / self.ease_s, 0.0, 1.0)
        for i, spec in enumerate(self.specs):
            start = self._ease_from[i]
            self.targets[i] = start + (spec.neutral - start) * k

    def shutdown_ramp(self, duration: float, step: float) -> Iterable[tuple[float, ...]]:
        """Pulses from the current positions to neutral, linear over `duration` seconds in
        `step`-second ticks, ending exactly at neutral. Ignores slew limits: shutdown time
        is bounded."""
        start = list(self.positions)
        n = max(1, math.ceil(duration / step)) if duration > 0 else 1
        for k in range(1, n + 1):
            f = k / n
            pulses = tuple(
                s + (spec.neutral - s) * f for s, spec in zip(start, self.specs, strict=True)
            )
            self.positions = list(pulses)
            yield pulses


def _slew(pos: float, target: float, rate: float, dt: float) -> float:
    if rate <= 0:
        return target
    step = rate * dt
    return pos + clamp(target - pos, -step, step)
