"""What people use to reach the running service: the control socket (`facear calibrate`),
the hardware triggers (GPIO, evdev) and the status LED."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from device.service.config import Config
from device.service.control import ControlServer
from device.triggers import build_led, build_triggers

log = logging.getLogger("facear.run")


class Controls:
    def __init__(
        self,
        handle_control: Callable[[dict[str, Any]], dict[str, Any]],
        on_press: Callable[[str], None],
        gpiod_module: Any | None = None,
    ) -> None:
        self.handle_control = handle_control  # a request on the socket (its thread)
        self.on_press = on_press  # a trigger's name (its thread)
        self.gpiod_module = gpiod_module
        self.control: ControlServer | None = None
        self.control_path: Path | None = None
        self.triggers: list[Any] = []
        self.led: Any = None

    def start_control(self, path: Path | None) -> None:
        self.control_path = path
        if path is not None:
            self.control = ControlServer(path, self.handle_control).start()

    def move_control(self, path: Path | None) -> None:
        """A reload: the socket moves when its path changed."""
        if path == self.control_path:
            return
        if self.control is not None:
            self.control.close()
            self.control = None
        self.start_control(path)

    def start_triggers(self, cfg: Config) -> None:
        self.triggers = build_triggers(cfg.triggers, self.on_press, self.gpiod_module)
        for t in self.triggers:
            t.start()
        led = build_led(cfg.triggers, self.gpiod_module)
        if led is not None:
            try:
                self.led = led.start()
            except (OSError, ValueError, ImportError) as e:
                log.warning("status LED off: %s", e)

    def restart_triggers(self, cfg: Config) -> None:
        for part in (*self.triggers, self.led):
            if part is not None:
                part.close()
        self.triggers, self.led = [], None
        self.start_triggers(cfg)

    def show(self, pattern: str) -> None:
        """The LED's pattern: on, slow or blink."""
        if self.led is not None:
            self.led.set(pattern)

    def describe(self) -> list[dict[str, object]]:
        return [t.describe() for t in self.triggers]

    def close(self) -> None:
        """On the way out: every part closed, whatever one of them raises."""
        for part in (*self.triggers, self.control, self.led):
            if part is not None:
                with contextlib.suppress(Exception):
                    part.close()
