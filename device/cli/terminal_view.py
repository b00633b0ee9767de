"""Weights as bars and the head rotation, redrawn in place in a terminal (ANSI)."""

import sys
from typing import IO

from device.tracking.pipeline import TrackResult

BAR = 30


def bar(value: float, width: int = BAR) -> str:
    filled = max(0, min(width, round(value * width)))
    return "#" * filled + "." * (width - filled)


def render(result: TrackResult, shapes: list[str], status: str) -> list[str]:
    lines = [status]
    if not result.face:
        lines.append("no face")
    rot = result.rotation
    if rot:
        lines.append(f"pitch {rot[0]:+6.1f}  yaw {rot[1]:+6.1f}  roll {rot[2]:+6.1f} deg")
    else:
        lines.append("rotation -")
    for name in shapes:
        v = result.weights.get(name)
        lines.append(f"{name:<18} {bar(v or 0.0)} {'' if v is None else f'{v:4.2f}'}")
    return lines


class TerminalView:
    """Redraws the same block of lines; on a non-terminal it prints one summary per second."""

    def __init__(self, out: IO[str] = sys.stdout) -> None:
        self.out = out
        self.tty = out.isatty()
        self._height = 0
        self._last_plain = -1.0

    def show(self, lines: list[str], t: float) -> None:
        if not self.tty:
            if t - self._last_plain >= 1.0:
                self._last_plain = t
                self.out.write(" | ".join(lines[:2]) + "\n")
                self.out.flush()
            return
        if self._height:
            self.out.write(f"\x1b[{self._height}F")
        self.out.write("".join(f"\x1b[2K{line}\n" for line in lines))
        self.out.flush()
        self._height = len(lines)
