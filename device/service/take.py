"""A calibration take's events and a take request's outcome: what the run loop, the
calibration owner (calibration.Calibrator) and the triggers tell each other."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from device.core.calibration import Calibration


class Outcome(Enum):
    """What became of a request for a take."""

    ACCEPTED = "accepted"  # a take begins within 0.2 s
    BUSY = "busy"  # one is already running
    IGNORED = "ignored"  # SIGUSR1 with triggers.signal = false


@dataclass(frozen=True)
class Request:
    source: str  # start, SIGUSR1, control, web, a trigger's name
    outcome: Outcome


@dataclass(frozen=True)
class TakeStarted:
    source: str
    samples: int


@dataclass(frozen=True)
class TakeFinished:
    calibration: Calibration


@dataclass(frozen=True)
class TakeFailed:
    why: str


TakeEvent = TakeStarted | TakeFinished | TakeFailed
