"""Weights and head rotation to engines over UDP: VMC or plain OSC (python-osc), or the Unreal
Live Link Face packet. One datagram (an OSC bundle) per frame, or one per message."""

import datetime
import logging
import socket
import time
import uuid
from typing import Any

from device.outputs import engines
from device.outputs.sample import Sample
from device.outputs.settings import OSC_PROTOCOLS, OscSettings
from device.outputs.worker import ThreadedOutput

log = logging.getLogger(__name__)

PROTOCOLS = OSC_PROTOCOLS
DEFAULT_PORTS = {"vmc": 39539, "plain": 9000, "livelink": 11111}


class OscOutput(ThreadedOutput):
    def __init__(self, settings: OscSettings, mirror: bool = False) -> None:
        """Sends to settings.host (which must be set); `mirror` swaps Left/Right names."""
        super().__init__()
        s = settings
        if s.host is None:
            raise ValueError("an OSC output needs osc.host")
        if s.protocol not in PROTOCOLS:
            raise ValueError(f"OSC protocol {s.protocol!r}; expected one of {', '.join(PROTOCOLS)}")
        self.host = s.host
        self.port = s.port or DEFAULT_PORTS[s.protocol]
        self.protocol = s.protocol
        self.name = f"{s.protocol} {s.host}:{self.port}"
        self.names = s.names
        self.name_table = dict(s.name_table)
        self.use_bundle = s.bundle
        self.mirror = mirror
        self.subject = s.livelink_subject
        # 36 characters like the app's UUID: some third-party decoders assume that length
        self.device_id = s.livelink_device_id or str(
            uuid.uuid5(uuid.NAMESPACE_DNS, socket.gethostname())
        )
        self.fps = s.livelink_fps
        self._sent_names: set[str] = set()
        self._sock: socket.socket | None = None
        self._address: tuple[Any, ...] | None = None
        self._retry_at = 0.0

    def _run(self) -> None:
        while not self.stopping:
            sample = self.mailbox.take(0.2)
            if sample is not None and not self.stopping:
                sent = self.counters.sent
                self._send_all(self._datagrams(sample))
                if self.counters.sent > sent:
                    self.delivered(sample)
        if self.protocol == "vmc" and self._sent_names:
            self._send_all(self._pack(engines.vmc_neutral(sorted(self._sent_names))))
        if self._sock is not None:
            self._sock.close()

    def _datagrams(self, sample: Sample) -> list[bytes]:
        if self.protocol == "livelink":
            if not sample.face:
                return []
            now = datetime.datetime.now()
            since_midnight = now.hour * 3600 + now.minute * 60 + now.second + now.microsecond / 1e6
            frames = since_midnight * self.fps
            return [
                engines.livelink_packet(
                    sample,
                    self.subject,
                    self.device_id,
                    int(frames),
                    frames % 1.0,
                    self.fps,
                    self.mirror,
                )
            ]
        if self.protocol == "vmc":
            msgs = engines.vmc_messages(sample, self.names, self.name_table, self.mirror)
            self._sent_names.update(
                str(m.params[0]) for m in msgs if m.address == "/VMC/Ext/Blend/Val"
            )
        else:
            msgs = engines.plain_messages(sample, self.names, self.name_table)
        return self._pack(msgs)

    def _pack(self, msgs: list[Any]) -> list[bytes]:
        if not msgs:
            return []
        if self.use_bundle:
            return [engines.bundle(msgs)]
        return [m.dgram for m in msgs]

    def _send_all(self, datagrams: list[bytes]) -> None:
        for data in datagrams:
            if not self._ensure_socket():
                self.counters.dropped += 1
                continue
            try:
                assert self._sock is not None and self._address is not None
                self._sock.sendto(data, self._address)
            except OSError as e:  # e.g. ECONNREFUSED from an earlier ICMP, no route
                self.counters.write_errors += 1
                self.counters.dropped += 1
                log.debug("%s: send failed (%s)", self.name, e)
                continue
            self.counters.sent += 1
            self.counters.bytes += len(data)

    def _ensure_socket(self) -> bool:
        if self._sock is not None:
            return True
        if time.monotonic() < self._retry_at:  # name lookups can block: not every frame
            return False
        try:
            family, _, _, _, address = socket.getaddrinfo(
                self.host, self.port, type=socket.SOCK_DGRAM
            )[0]
            self._sock = socket.socket(family, socket.SOCK_DGRAM)
            self._address = address
        except OSError as e:
            self._retry_at = time.monotonic() + 5.0
            self.counters.open_failures += 1
            if self.counters.open_failures == 1:
                log.warning("%s: cannot resolve or open a socket (%s)", self.name, e)
            return False
        return True

    def stats(self) -> dict[str, Any]:
        d = super().stats()
        d.update(host=self.host, port=self.port, protocol=self.protocol)
        return d
