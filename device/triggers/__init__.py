"""Calibration triggers: a GPIO push-button (gpio.GpioButton), a key on an evdev input device
(evdev.EvdevKey), SIGUSR1 (handled by the service's signal handler) and `facear calibrate`
over the control socket (device.service.control). Each hardware trigger runs its own thread and
calls `on_press(source)`; the service turns that into a take on its processing thread.

Config: [triggers] (device/triggers/settings.py); docs/service.md.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from device.core.errors import ConfigError
from device.triggers.evdev import EvdevKey, key_code
from device.triggers.gpio import Debouncer, GpioButton, StatusLed


class Trigger(Protocol):
    name: str

    def start(self) -> Any: ...

    def close(self, timeout: float = 1.0) -> None: ...

    def describe(self) -> dict[str, object]: ...


def check_config(cfg: Any) -> None:
    """What the per-key validation cannot see: a chip needs its line, and the other way."""
    t = cfg["triggers"]
    _pair(t, "gpio_chip", "gpio_line")
    _pair(t, "led_chip", "led_line")


def build_triggers(
    cfg: Any, on_press: Callable[[str], None], gpiod_module: Any | None = None
) -> list[Trigger]:
    """The hardware triggers [triggers] asks for (not started)."""
    t = cfg["triggers"]
    _pair(t, "gpio_chip", "gpio_line")
    out: list[Trigger] = []
    if t["gpio_chip"] is not None:
        out.append(
            GpioButton(
                t["gpio_chip"],
                t["gpio_line"],
                lambda: on_press("gpio"),
                active_low=t["gpio_active_low"],
                bias=t["gpio_bias"],
                debounce_ms=t["gpio_debounce_ms"],
                gpiod_module=gpiod_module,
            )
        )
    if t["evdev_device"]:
        out.append(
            EvdevKey(
                t["evdev_device"], t["evdev_key"], lambda: on_press("evdev"), grab=t["evdev_grab"]
            )
        )
    return out


def _pair(t: dict[str, Any], chip: str, line: str) -> None:
    """A chip without a line (or a line without a chip) is a config error."""
    for have, need in ((chip, line), (line, chip)):
        if t[have] is not None and t[need] is None:
            raise ConfigError(
                f"triggers.{need}", None, f"a value: triggers.{have} is set ({t[have]!r})"
            )


def build_led(cfg: Any, gpiod_module: Any | None = None) -> StatusLed | None:
    t = cfg["triggers"]
    _pair(t, "led_chip", "led_line")
    if t["led_chip"] is None:
        return None
    return StatusLed(
        t["led_chip"], t["led_line"], active_low=t["led_active_low"], gpiod_module=gpiod_module
    )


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
