"""A GPIO push-button and a status LED through the GPIO character device (libgpiod v2, PyPI
`gpiod`): edge events, no sysfs, no polling of the level.

The button's line is requested as an input with edge detection on both edges, the configured
bias (pull-up for a button to ground) and active-low, so a press is a rising edge of the
line's *logical* value. Contacts bounce: the kernel's debounce (`debounce_period`, emulated
in software by gpiolib where the chip cannot) filters most of it, and Debouncer filters again
on the events' own timestamps, so a chip or kernel without debounce still gives one press.

`gpiod_module` lets a test hand in a stand-in for the `gpiod` package at its API boundary
(hw_sim.button.FakeGpiod): the Debian kernel the VM harness boots has no gpio-sim.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from datetime import timedelta
from typing import Any

log = logging.getLogger("facear.triggers")


def chip_path(chip: str) -> str:
    """'gpiochip0' -> '/dev/gpiochip0'; a path stays as it is."""
    return chip if "/" in chip else f"/dev/{chip}"


def _gpiod(module: Any | None) -> Any:
    if module is not None:
        return module
    import gpiod  # noqa: PLC0415 - only a device with a GPIO button or LED needs it

    return gpiod


class Debouncer:
    """A press is an activation edge with no edge of either kind in the `period_ns` before it
    (bounce comes in bursts); timestamps are the events' own (nanoseconds)."""

    def __init__(self, period_ns: int) -> None:
        self.period_ns = period_ns
        self._last_edge: int | None = None

    def edge(self, rising: bool, timestamp_ns: int) -> bool:
        quiet = self._last_edge is None or timestamp_ns - self._last_edge >= self.period_ns
        self._last_edge = timestamp_ns
        return rising and quiet


class GpioButton:
    """Calls `on_press()` on its own thread for each (debounced) press."""

    def __init__(
        self,
        chip: str,
        line: int | str,
        on_press: Callable[[], None],
        *,
        active_low: bool = True,
        bias: str = "pull_up",
        debounce_ms: int = 50,
        gpiod_module: Any | None = None,
        retry_s: float = 5.0,
    ) -> None:
        self.chip = chip_path(chip)
        self.line = line
        self.on_press = on_press
        self.active_low = active_low
        self.bias = bias
        self.debounce_ms = debounce_ms
        self.retry_s = retry_s
        self.name = f"gpio {self.chip} line {line}"
        self.state = "starting"
        self.presses = 0
        self.edges = 0
        self.kernel_debounce = debounce_ms > 0
        self._gpiod = gpiod_module
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._main, name="trigger-gpio", daemon=True)

    def start(self) -> GpioButton:
        self._thread.start()
        return self

    def close(self, timeout: float = 1.0) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)
        self.state = "stopped"

    def describe(self) -> dict[str, object]:
        return {
            "name": self.name,
            "state": self.state,
            "presses": self.presses,
            "edges": self.edges,
            "kernel_debounce": self.kernel_debounce,
        }

    def _settings(self, gpiod: Any, debounce: bool) -> Any:
        Bias, Direction, Edge = gpiod.line.Bias, gpiod.line.Direction, gpiod.line.Edge  # noqa: N806
        kwargs: dict[str, Any] = {
            "direction": Direction.INPUT,
            "edge_detection": Edge.BOTH,
            "bias": getattr(Bias, self.bias.upper()),
            "active_low": self.active_low,
        }
        if debounce:
            kwargs["debounce_period"] = timedelta(milliseconds=self.debounce_ms)
        return gpiod.LineSettings(**kwargs)

    def _request(self, gpiod: Any) -> Any:
        try:
            return gpiod.request_lines(
                self.chip,
                consumer="facear-button",
                config={self.line: self._settings(gpiod, self.kernel_debounce)},
            )
        except OSError:
            if not self.kernel_debounce:
                raise
        # some chips refuse a debounce period: ask without, Debouncer still filters
        self.kernel_debounce = False
        log.info("%s: no kernel debounce; debouncing the events' timestamps only", self.name)
        return gpiod.request_lines(
            self.chip, consumer="facear-button", config={self.line: self._settings(gpiod, False)}
        )

    def _main(self) -> None:
        try:
            gpiod = _gpiod(self._gpiod)
        except ImportError as e:
            self.state = "unavailable"
            log.error("%s: the gpiod package is not installed (%s)", self.name, e)
            return
        warned = False
        while not self._stop.is_set():
            try:
                request = self._request(gpiod)
            except (OSError, ValueError) as e:
                if not warned:
                    log.warning("%s: cannot request the line (%s); retrying", self.name, e)
                    warned = True
                self.state = "waiting"
                self._stop.wait(self.retry_s)
                continue
            warned = False
            self.state = "open"
            log.info(
                "%s: listening (active_low=%s, bias=%s)", self.name, self.active_low, self.bias
            )
            try:
                self._events(gpiod, request)
            except OSError as e:  # the chip went away
                log.warning("%s: %s; re-requesting", self.name, e)
            finally:
                request.release()
        self.state = "stopped"

    def _events(self, gpiod: Any, request: Any) -> None:
        debouncer = Debouncer(self.debounce_ms * 1_000_000)
        rising = gpiod.EdgeEvent.Type.RISING_EDGE
        while not self._stop.is_set():
            if not request.wait_edge_events(timedelta(milliseconds=200)):
                continue
            for event in request.read_edge_events():
                self.edges += 1
                if debouncer.edge(event.event_type == rising, event.timestamp_ns):
                    self.presses += 1
                    log.info("%s: pressed", self.name)
                    self.on_press()


class StatusLed:
    """An LED on a GPIO output line: off, on, blink (calibrating), slow (camera lost)."""

    PERIODS = {"blink": 0.125, "slow": 0.5}  # half-periods, seconds

    def __init__(
        self,
        chip: str,
        line: int | str,
        *,
        active_low: bool = False,
        gpiod_module: Any | None = None,
    ) -> None:
        self.chip = chip_path(chip)
        self.line = line
        self.active_low = active_low
        self.name = f"led {self.chip} line {line}"
        self.pattern = "off"
        self.error: str | None = None
        self._gpiod = gpiod_module
        self._request: Any = None
        self._changed = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._main, name="status-led", daemon=True)

    def start(self) -> StatusLed:
        gpiod = _gpiod(self._gpiod)
        self._value = gpiod.line.Value
        settings = gpiod.LineSettings(
            direction=gpiod.line.Direction.OUTPUT,
            active_low=self.active_low,
            output_value=self._value.INACTIVE,
        )
        self._request = gpiod.request_lines(
            self.chip, consumer="facear-led", config={self.line: settings}
        )
        self._thread.start()
        return self

    def set(self, pattern: str) -> None:
        if pattern not in ("off", "on", *self.PERIODS):
            raise ValueError(f"LED pattern {pattern!r}")
        if pattern != self.pattern:
            self.pattern = pattern
            self._changed.set()

    def _write(self, on: bool) -> None:
        try:
            self._request.set_value(self.line, self._value.ACTIVE if on else self._value.INACTIVE)
        except OSError as e:
            if self.error is None:
                log.warning("%s: %s", self.name, e)
            self.error = str(e)

    def _main(self) -> None:
        lit = False
        while not self._stop.is_set():
            pattern = self.pattern
            half = self.PERIODS.get(pattern)
            lit = (not lit) if half else pattern == "on"
            self._write(lit)
            self._changed.wait(half)  # None: until the pattern changes
            self._changed.clear()
        self._write(False)

    def close(self, timeout: float = 1.0) -> None:
        self._stop.set()
        self._changed.set()
        if self._thread.is_alive():
            self._thread.join(timeout)
        if self._request is not None:
            self._request.release()
            self._request = None
