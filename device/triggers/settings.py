"""The [triggers] config section: what starts a calibration take, and the status LED."""

from typing import Any

from device.config import Key, section
from device.core.errors import ConfigError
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
    return value


section(
    "triggers",
    "What starts a calibration take (besides `facear calibrate` on the control socket):\n"
    "SIGUSR1, a GPIO push-button, a key on an input device. See docs/service.md.",
    (
        Key("signal", True, "SIGUSR1 starts a take (systemctl kill -s USR1 facear)"),
        Key("gpio_chip", None, "GPIO button: the chip, /dev/gpiochipN or gpiochipN; unset = none",
            optional=True),
        Key("gpio_line", None, "GPIO button: line offset (17) or line name (\"GPIO17\")",
            optional=True, check=_check_line),
        Key("gpio_active_low", True, "the button pulls the line to ground (with the pull-up)"),
        Key("gpio_bias", "pull_up", "GPIO button line bias", choices=BIASES),
        Key("gpio_debounce_ms", 50, "GPIO button debounce: edges closer than this are bounce",
            minimum=0, maximum=5000),
        Key("evdev_device", None, "input device with the button: /dev/input/eventN or a stable\n"
            "link (/dev/input/by-id/..., /dev/facear/button); unset = none", optional=True),
        Key("evdev_key", "KEY_F12", "the key that starts a take: a name (KEY_ENTER, BTN_0 ...)\n"
            "or a code number", check=_check_key),
        Key("evdev_grab", False, "grab the device (EVIOCGRAB): its keys reach nothing else"),
        Key("led_chip", None, "status LED: GPIO chip; unset = no LED", optional=True),
        Key("led_line", None, "status LED: line offset or name", optional=True,
            check=_check_line),
        Key("led_active_low", False, "the LED lights when the line is low"),
    ),
)  # fmt: skip
