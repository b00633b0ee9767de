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
        mean: np.ndarray = np.mean(self._window, axis=0)
        return mean

    def reset(self) -> None:
        self._window.clear()


class OneEuro:
    """The One Euro filter (Casiez, Roussel and Vogel, CHI 2012) on arrays of any shape: a
    low-pass whose cut-off rises with the signal's speed, so a still signal is smoothed hard
    (little jitter) while a fast one passes with little lag.

    cutoff = min_cutoff + beta * |filtered derivative|, each element on its own; timestamps
    in seconds come from the frames, so offline and live runs filter alike."""

    def __init__(self, min_cutoff: float = 1.0, beta: float = 0.0, d_cutoff: float = 1.0) -> None:
        if min_cutoff <= 0 or d_cutoff <= 0 or beta < 0:
            raise ValueError("One Euro needs min_cutoff > 0, d_cutoff > 0 and beta >= 0")
        self.min_cutoff = min_cutoff
        self.beta = beta
        self.d_cutoff = d_cutoff
        self._x: np.ndarray | None = None
        self._dx: np.ndarray | None = None
        self._t = 0.0

    @property
    def ready(self) -> bool:
        return self._x is not None

    @staticmethod
    def _alpha(cutoff: np.ndarray | float, dt: float) -> np.ndarray | float:
        # a float stays a float: the same double arithmetic as a 0-d array, without numpy's
        # per-operation cost
        tau = 1.0 / (2.0 * np.pi * cutoff)
        return 1.0 / (1.0 + tau / dt)

    def update(self, t: float, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        if self._x is None or self._dx is None:
            self._x, self._dx, self._t = x.copy(), np.zeros_like(x), t
            return x.copy()
        dt = t - self._t
        if dt <= 0:  # a repeated timestamp: nothing new to filter
            return self._x.copy()
        dx = (x - self._x) / dt
        self._dx = self._dx + self._alpha(self.d_cutoff, dt) * (dx - self._dx)
        cutoff = self.min_cutoff + self.beta * np.abs(self._dx)
        self._x = self._x + self._alpha(cutoff, dt) * (x - self._x)
        self._t = t
        return self._x.copy()

    def reset(self) -> None:
        self._x = self._dx = None
