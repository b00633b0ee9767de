"""The rendered face as an MJPEG stream (/stream.mjpg) and a snapshot (/frame.jpg) on the
HTTP server (device/web/http_server.py)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from device.web.http_head import HttpError
from device.web.http_request import Request


def encode_jpeg(frame: np.ndarray, quality: int = 85) -> bytes:
    ok, buf = cv2.imencode(
        ".jpg", np.ascontiguousarray(frame[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
    )
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


class MjpegStream:
    """A newest-frame slot served as multipart/x-mixed-replace.

    `publish` stores the frame and returns at once. Each client's handler thread waits for
    a frame newer than the one it sent last and writes that: a slow client skips frames
    (counted in `dropped`), it never holds up the producer or other clients. Frames are
    JPEG-encoded once, on the first client thread that needs them.
    """

    BOUNDARY = "facearframe"

    def __init__(
        self,
        quality: int = 85,
        max_fps: float = 0.0,
        keepalive: float = 5.0,
        prepare: Callable[[Any], np.ndarray] | None = None,
    ) -> None:
        self.quality = quality
        self.prepare = prepare  # published item -> RGB frame, on the client thread
        self.max_fps = max_fps
        self.keepalive = keepalive
        self._cond = threading.Condition()
        self._seq = 0
        self._frame: Any = None
        self._jpeg: tuple[int, bytes] | None = None
        self._encode_lock = threading.Lock()
        self.clients = 0
        self.sent = 0
        self.dropped = 0
        self.published = 0
        self.last_snapshot = 0.0  # monotonic time of the last /frame.jpg

    @property
    def watched(self) -> bool:
        """A client streams, or fetched a snapshot in the last few seconds."""
        return self.clients > 0 or time.monotonic() - self.last_snapshot < 5.0

    def publish(self, frame: Any) -> None:
        """An RGB (H, W, 3) uint8 frame, ready JPEG bytes, or what `prepare` turns into a
        frame (drawn only when a client needs it: nothing is drawn while nobody watches)."""
        with self._cond:
            self._frame = frame
            self._seq += 1
            self.published += 1
            self._cond.notify_all()

    def _wait(self, after: int, timeout: float) -> int:
        with self._cond:
            self._cond.wait_for(lambda: self._seq > after, timeout)
            return self._seq

    def jpeg(self) -> tuple[int, bytes] | None:
        with self._cond:
            seq, frame = self._seq, self._frame
        if frame is None:
            return None
        with self._encode_lock:
            if self._jpeg is not None and self._jpeg[0] >= seq:
                return self._jpeg
            if isinstance(frame, bytes):
                data = frame
            else:
                rgb = self.prepare(frame) if self.prepare is not None else frame
                data = encode_jpeg(rgb, self.quality)
            self._jpeg = (seq, data)
            return self._jpeg

    def handle(self, req: Request) -> None:
        """The /stream.mjpg route."""
        out = req.start_stream(f"multipart/x-mixed-replace; boundary={self.BOUNDARY}")
        req.connection.settimeout(req.server.client_timeout)
        with self._cond:
            self.clients += 1
        last = 0
        last_sent_t = 0.0
        try:
            while not req.stopping:
                seq = self._wait(last, 0.5)
                if seq == last:
                    if time.monotonic() - last_sent_t < self.keepalive or self._frame is None:
                        continue
                    last = 0  # resend the current frame: keeps proxies and players alive
                got = self.jpeg()
                if got is None:
                    continue
                seq, data = got
                if last and seq > last + 1:
                    self.dropped += seq - last - 1
                last = seq
                out.write(
                    f"--{self.BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
                    f"Content-Length: {len(data)}\r\n\r\n".encode()
                    + data
                    + b"\r\n"
                )
                out.flush()
                self.sent += 1
                last_sent_t = time.monotonic()
                if self.max_fps > 0:
                    time.sleep(1.0 / self.max_fps)
        except (TimeoutError, BrokenPipeError, ConnectionResetError, OSError):
            pass
        finally:
            with self._cond:
                self.clients -= 1

    def handle_snapshot(self, req: Request) -> None:
        """The /frame.jpg route: the newest frame as one JPEG."""
        self.last_snapshot = time.monotonic()
        got = self.jpeg()
        if got is None:
            raise HttpError(503, "no frame rendered yet")
        req.send(200, got[1], "image/jpeg")
