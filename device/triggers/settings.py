"""The [triggers] config section: what starts a calibration take, and the status LED."""

from dataclasses import dataclass
from typing import Any, ClassVar

from device.config import ConfigError, Section, key
from device.triggers.evdev import key_code

BIASES = ("as_is", "disabled", "pull_up", "pull_down")


def _check_line(value: Any, key: str) -> int | str:
    if isinstance(value, bool) or not isinstance(value, int | str):
        raise ConfigError(key, value, "a line offset (integer >= 0) or a line name (string)")
    if isinstance(value, int) and value < 0:
        raise ConfigError(key, value, "a line offset (integer >= 0) or a line name (string)")
    if isinstance(value, str) and not value.strip():
        raise ConfigError(key, value, "a line offset (integer >= 0) or a line name (string)")
    return value


def _check_key(value: Any, key: str) -> str | int:
    try:
        key_code(value)
    except ValueError as e:
        raise ConfigError(key, value, str(e)) from None
    accepted: str | int = value
    return accepted


@dataclass(frozen=True)
class TriggerSettings(Section):
    NAME: ClassVar[str] = "triggers"
    DOC: ClassVar[str] = (
        "What starts a calibration take (besides `facear calibrate` on the control socket):\n"
        "SIGUSR1, a GPIO push-button, a key on an input device. See docs/service.md."
    )

    signal: bool = key(True, "SIGUSR1 starts a take (systemctl kill -s USR1 facear)")
    gpio_chip: str | None = key(
        None, "GPIO button: the chip, /dev/gpiochipN or gpiochipN; unset = none", optional=True
    )
    gpio_line: int | str | None = key(
        None,
        'GPIO button: line offset (17) or line name ("GPIO17")',
        optional=True,
        check=_check_line,
    )
    gpio_active_low: bool = key(True, "the button pulls the line to ground (with the pull-up)")
    gpio_bias: str = key("pull_up", "GPIO button line bias", choices=BIASES)
    gpio_debounce_ms: int = key(
        50, "GPIO button debounce: edges closer than this are bounce", minimum=0, maximum=5000
    )
    evdev_device: str | None = key(
        None,
        "input device with the button: /dev/input/eventN or a stable\n"
        "link (/dev/input/by-id/..., /dev/facear/button); unset = none",
        optional=True,
    )
    evdev_key: str | int = key(
        "KEY_F12",
        "the key that starts a take: a name (KEY_ENTER, BTN_0 ...)\nor a code number",
        check=_check_key,
    )
    evdev_grab: bool = key(False, "grab the device (EVIOCGRAB): its keys reach nothing else")
    led_chip: str | None = key(None, "status LED: GPIO chip; unset = no LED", optional=True)
    led_line: int | str | None = key(
        None, "status LED: line offset or name", optional=True, check=_check_line
    )
    led_active_low: bool = key(False, "the LED lights when the line is low")
