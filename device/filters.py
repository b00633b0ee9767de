"""Temporal filters for landmark arrays. Pure: arrays and timestamps in, arrays out."""

from collections import deque

import numpy as np


class MovingAverage:
    """The seed's simple moving average: the mean of the last `size` samples, a true sliding
    window that moves on every sample. `ready` once the window has filled."""

    def __init__(self, size: int = 5) -> None:
        if size < 1:
            raise ValueError(f"moving-average size must be >= 1, got {size}")
        self.size = size
        self._window: deque[np.ndarray] = deque(maxlen=size)

    @property
    def ready(self) -> bool:
        return len(self._window) == self.size

    def update(self, t: float, x: np.ndarray) -> np.ndarray:
        """Add a sample taken at time `t` (unused: the window counts samples) and return the
        mean of the window so far."""
        self._window.append(np.asarray(x, dtype=np.float64))
        return np.mean(self._window, axis=0)

    def reset(self) -> None:
        self._window.clear()
