"""Calibration triggers: a GPIO push-button (gpio.GpioButton), a key on an evdev input device
(evdev.EvdevKey), SIGUSR1 (handled by the service's signal handler) and `facear calibrate`
over the control socket (device.service.control). Each hardware trigger runs its own thread and
calls `on_press(source)`; the service turns that into a take on its processing thread.

Config: [triggers] (device/triggers/settings.py); docs/service.md.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from device.config import ConfigError
from device.triggers.evdev import EvdevKey, key_code
from device.triggers.gpio import Debouncer, GpioButton, StatusLed
from device.triggers.settings import TriggerSettings


class Trigger(Protocol):
    name: str

    def start(self) -> Any: ...

    def close(self, timeout: float = 1.0) -> None: ...

    def describe(self) -> dict[str, object]: ...


def check_config(t: TriggerSettings) -> None:
    """What the per-key validation cannot see: a chip needs its line, and the other way."""
    _pair(t, "gpio_chip", "gpio_line")
    _pair(t, "led_chip", "led_line")


def build_triggers(
    t: TriggerSettings, on_press: Callable[[str], None], gpiod_module: Any | None = None
) -> list[Trigger]:
    """The hardware triggers [triggers] asks for (not started)."""
    _pair(t, "gpio_chip", "gpio_line")
    out: list[Trigger] = []
    if t.gpio_chip is not None and t.gpio_line is not None:  # _pair: both or neither
        out.append(
            GpioButton(
                t.gpio_chip,
                t.gpio_line,
                lambda: on_press("gpio"),
                active_low=t.gpio_active_low,
                bias=t.gpio_bias,
                debounce_ms=t.gpio_debounce_ms,
                gpiod_module=gpiod_module,
            )
        )
    if t.evdev_device:
        out.append(
            EvdevKey(t.evdev_device, t.evdev_key, lambda: on_press("evdev"), grab=t.evdev_grab)
        )
    return out


def _pair(t: TriggerSettings, chip: str, line: str) -> None:
    """A chip without a line (or a line without a chip) is a config error."""
    for have, need in ((chip, line), (line, chip)):
        value = getattr(t, have)
        if value is not None and getattr(t, need) is None:
            raise ConfigError(
                f"triggers.{need}", None, f"a value: triggers.{have} is set ({value!r})"
            )


def build_led(t: TriggerSettings, gpiod_module: Any | None = None) -> StatusLed | None:
    _pair(t, "led_chip", "led_line")
    if t.led_chip is None or t.led_line is None:  # _pair: both or neither
        return None
    return StatusLed(t.led_chip, t.led_line, active_low=t.led_active_low, gpiod_module=gpiod_module)


__all__ = [
    "Debouncer",
    "EvdevKey",
    "GpioButton",
    "StatusLed",
    "Trigger",
    "build_led",
    "build_triggers",
    "check_config",
    "key_code",
]
