"""Servo pulses over a serial port (pyserial: a path such as /dev/ttyACM0 or a pyserial URL
such as loop:// or socket://host:port), in one of three wire protocols.

The writer thread sends at `rate_hz` (and on every new sample), so slew limits and the
failsafe keep moving the servos even when the pipeline sends nothing. A port that refuses to
open or goes away (USB unplug) is re-opened with exponential backoff; the pipeline never waits.
What is queued in the driver is discarded when a port is opened and before a lost one is
closed; once a write has timed out (the controller stopped reading: the queue is full of old
poses) it is discarded before every write until the port is re-opened, so at most the newest
frame waits there. The servos never play seconds of old poses when the port drains (counters
"discards" and "discarded_bytes"). On a link that keeps up, nothing is queued by the next
write and nothing is lost.
"""

import contextlib
import logging
import time
from collections.abc import Callable, Sequence
from typing import Any

import serial

from device.config import ConfigError
from device.core.retry import Backoff
from device.outputs import wire
from device.outputs.channels import ChannelMixer, ChannelSpec, Command, parse_channels
from device.outputs.settings import SerialSettings
from device.outputs.worker import ThreadedOutput

log = logging.getLogger(__name__)

Opener = Callable[[], Any]  # returns an open pyserial-like object (write, flush, close)


def open_serial(url: str, baudrate: int, write_timeout: float) -> Any:
    kwargs: dict[str, Any] = {"baudrate": baudrate, "timeout": 0, "write_timeout": write_timeout}
    if "://" not in url:
        kwargs["exclusive"] = True  # one writer per servo controller
    return serial.serial_for_url(url, **kwargs)


class SerialOutput(ThreadedOutput):
    def __init__(
        self,
        settings: SerialSettings,
        *,
        opener: Opener | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        """Writes to settings.port (which must be set), unless `opener` gives the port."""
        super().__init__()
        s = settings
        if s.port is None:
            raise ConfigError("serial.port", None, "a serial port for a serial output")
        port, protocol, channels = s.port, s.protocol, parse_channels(s.channels)
        check_protocol_fit(protocol, channels, s.maestro_model)
        self.name = f"serial {port}"
        self.port_name = port
        self.protocol = protocol
        self.maestro_model = s.maestro_model
        self.ssc32_time_ms = s.ssc32_time_ms
        self.period = 1.0 / s.rate_hz
        self.shutdown_s = min(s.shutdown_s, 1.0)
        self.backoff = Backoff(s.reconnect_min_s, s.reconnect_max_s)
        self.mixer = ChannelMixer(channels, s.failsafe_hold_s, s.failsafe_ease_s)
        self._opener = opener or (lambda: open_serial(port, s.baudrate, s.write_timeout_s))
        self._clock = clock
        self._port: Any = None
        self._ever_opened = False
        self._next_retry = 0.0
        self._timeout_streak = 0
        self._blocked = False  # a write timed out since the port was opened
        self._seq = 0

    # -- the writer thread --

    def _run(self) -> None:
        while not self.stopping:
            sample = self.mailbox.take(self.period)
            if self.stopping:
                break
            now = self._clock()
            command = self.mixer.update(now, sample)
            self._ensure_open(now)
            sent = self.counters.sent
            self._write(self._encode(command.pulses, command))
            if sample is not None and self.counters.sent > sent:  # a new frame's bytes
                self.delivered(sample)
        self._shutdown()

    def _shutdown(self) -> None:
        """Ramp to neutral within shutdown_s, send neutral once more, close the port."""
        if self._port is None:
            self._ensure_open(self._clock())
        if self._port is not None:
            for pulses in self.mixer.shutdown_ramp(self.shutdown_s, self.period):
                if self._port is None:
                    break
                self._write(self._encode(pulses, None))
                time.sleep(self.period)
            if self._port is not None:
                self._write(self._encode(self.mixer.positions, None))
        self._close_port()

    def _encode(self, pulses: Sequence[float], command: Command | None) -> bytes:
        by_channel = {spec.channel: p for spec, p in zip(self.mixer.specs, pulses, strict=True)}
        if self.protocol == "maestro":
            return wire.encode_maestro(by_channel, self.maestro_model)
        if self.protocol == "ssc32":
            return wire.encode_ssc32(by_channel, self.ssc32_time_ms)
        if command is None:  # shutting down: failsafe
            flags = wire.FLAG_FAILSAFE
        else:
            flags = wire.flags_byte(command.face, command.calibrating, command.failsafe)
        self._seq = (self._seq + 1) & 0xFF
        return wire.encode_facear(self._seq, flags, wire.facear_values(by_channel))

    # -- the port --

    def _ensure_open(self, now: float) -> None:
        if self._port is not None or now < self._next_retry:
            return
        try:
            self._port = self._opener()
        except (serial.SerialException, OSError, ValueError) as e:
            self.counters.open_failures += 1
            level = logging.WARNING if self.counters.open_failures == 1 else logging.DEBUG
            log.log(
                level,
                "%s: cannot open (%s); retrying every %.1f-%.1f s",
                self.name,
                e,
                self.backoff.first,
                self.backoff.last,
            )
            self._next_retry = now + self.backoff.delay
            self.backoff.grow()
            return
        # a previous writer's frames, or ours from before a blocked port was re-opened
        self._discard("re-opened" if self._ever_opened else "")
        self._blocked = False
        if self._ever_opened:
            self.counters.reconnects += 1
            log.info("%s: re-opened (reconnect %d)", self.name, self.counters.reconnects)
        else:
            log.info("%s: open (%s protocol)", self.name, self.protocol)
        self._ever_opened = True
        self.backoff.reset()
        self._timeout_streak = 0

    def _write(self, data: bytes) -> None:
        if self._port is None:
            self.counters.dropped += 1
            return
        if self._blocked:  # what still waits there is older than this frame
            self._discard("blocked")
        try:
            n = self._port.write(data)
        except serial.SerialTimeoutException:
            self.counters.timeouts += 1
            self.counters.dropped += 1
            self._blocked = True
            self._timeout_streak += 1
            if self._timeout_streak * self.period > 1.0:  # stuck for a second: start over
                log.warning("%s: writes keep timing out; re-opening", self.name)
                self._lost()
            return
        except (serial.SerialException, OSError) as e:
            self.counters.write_errors += 1
            self.counters.dropped += 1
            log.warning("%s: write failed (%s); re-opening with backoff", self.name, e)
            self._lost()
            return
        self._timeout_streak = 0
        self.counters.sent += 1
        self.counters.bytes += n if isinstance(n, int) else len(data)

    def _discard(self, why: str) -> None:
        """Throw away what the driver still queues for the controller (reset_output_buffer:
        tcflush on a tty); a port that cannot is left as it is."""
        port = self._port
        if port is None or not hasattr(port, "reset_output_buffer"):
            return
        try:
            queued = int(getattr(port, "out_waiting", 0) or 0)
            port.reset_output_buffer()
        except (serial.SerialException, OSError, ValueError) as e:
            log.debug("%s: cannot discard the queued output (%s)", self.name, e)
            return
        if why or queued:  # the first open's reset is counted only when it threw bytes away
            self.counters.discards += 1
            self.counters.discarded_bytes += queued
            if why != "blocked" or queued:
                log.debug("%s: %s: discarded the queued output (%d bytes)", self.name, why, queued)

    def _lost(self) -> None:
        self._discard("lost")  # a blocked tty's close would wait for it to drain
        self._close_port()
        self._next_retry = self._clock()  # first retry at once, then back off

    def _close_port(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                port.close()

    def stats(self) -> dict[str, Any]:
        d = super().stats()
        d.update(port=self.port_name, protocol=self.protocol, open=self._port is not None)
        return d


def check_protocol_fit(protocol: str, channels: Sequence[ChannelSpec], maestro_model: str) -> None:
    """Channel numbers and pulse ranges that the chosen protocol or board cannot carry."""
    if protocol not in wire.PROTOCOLS:
        raise ConfigError("serial.protocol", protocol, "one of " + ", ".join(wire.PROTOCOLS))
    lo, hi = wire.PULSE_LIMITS[protocol]
    for i, spec in enumerate(channels):
        where = f"serial.channels[{i}]"
        if spec.min_us < lo or spec.max_us > hi:
            raise ConfigError(
                f"{where}.min_us/max_us",
                (spec.min_us, spec.max_us),
                f"a range within [{lo:g}, {hi:g}] us for the {protocol} protocol",
            )
        if protocol == "maestro" and spec.channel >= wire.MAESTRO_CHANNELS[maestro_model]:
            raise ConfigError(
                f"{where}.channel",
                spec.channel,
                f"a channel below {wire.MAESTRO_CHANNELS[maestro_model]} on a "
                f"{maestro_model} Maestro",
            )
