"""Exponential backoff for re-opening a device that went away (camera, serial port, button)."""

from __future__ import annotations


class Backoff:
    """A retry delay that starts at `first`, doubles after each failed try up to `last`, and
    starts again at `first` once the device works. The limits may be changed (a config
    reload): the next grow() or reset() honours them."""

    def __init__(self, first: float, last: float) -> None:
        self.first, self.last = first, last
        self.delay = first

    def grow(self) -> float:
        """After a failed try: the next delay, doubled (at most `last`)."""
        self.delay = min(self.delay * 2, self.last)
        return self.delay

    def reset(self) -> None:
        self.delay = self.first
