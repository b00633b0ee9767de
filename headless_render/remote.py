"""The renderer in a child process.

moderngl keeps Python's GIL while Mesa draws and reads the frame back (on llvmpipe, tens of
milliseconds a frame), so a renderer thread stalls every other thread of the service, the
tracker's included: measured, a pure-Python thread got 27 % of its speed while a renderer
thread ran beside it, 86 % with the renderer in a process of its own. `RemoteRenderer` has
the Renderer's interface (`render`, `gl.describe()`, `release`); frames come back through a
pipe (a 640x480 frame is 0.9 MB: well under a millisecond).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from .blendshapes import RigError

FRAME, ERROR = b"F", b"E"


class _Described:
    def __init__(self, text: str) -> None:
        self.text = text

    def describe(self) -> str:
        return self.text


class RemoteRenderer:
    def __init__(
        self,
        rig_factory: Callable[[], Any],  # picklable (a functools.partial, not a lambda)
        size: tuple[int, int],
        backend: str = "auto",
        samples: int = 4,
        antialias: str = "auto",
        start_timeout: float = 60.0,
    ) -> None:
        width, height = size
        self.shape = (height, width, 3)
        ctx = mp.get_context("spawn")  # never fork a process that has threads and GL
        self.conn, child = ctx.Pipe()
        # the child inherits the calling thread's nice value (RenderLoop lowers it)
        args = (child, rig_factory, size, backend, samples, antialias)
        self.proc = ctx.Process(target=_serve, args=args, name="facear-render", daemon=True)
        self.proc.start()
        child.close()
        if not self.conn.poll(start_timeout):
            self.release()
            raise RuntimeError(f"the renderer process did not start in {start_timeout:g} s")
        try:
            reply = self._reply()
        except RuntimeError:
            self.release()
            raise
        self.gl = _Described(reply.decode())

    def _reply(self) -> bytes:
        try:
            data = self.conn.recv_bytes()
        except EOFError:
            raise RuntimeError(f"the renderer process died (exit {self.proc.exitcode})") from None
        if data[:1] == ERROR:
            raise RuntimeError(data[1:].decode())
        return data[1:]

    def render(self, weights: Mapping[str, float], rotation: tuple[float, float, float]) -> Any:
        self.conn.send((dict(weights), tuple(rotation)))
        return np.frombuffer(self._reply(), np.uint8).reshape(self.shape)

    def release(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.send(None)
        self.proc.join(3)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(2)
        self.conn.close()


def _serve(
    conn: Any,
    rig_factory: Callable[[], Any],
    size: tuple[int, int],
    backend: str,
    samples: int,
    antialias: str,
) -> None:
    """The child: make the renderer, then answer each pose with its frame until told to stop
    (None) or the parent goes away."""
    from .renderer import Renderer  # noqa: PLC0415 - moderngl in the child, not the parent

    try:
        renderer = Renderer(rig_factory(), size, backend, samples, antialias=antialias)
    except RigError as e:  # the parent reports it: "rig: FILE: what is wrong"
        conn.send_bytes(ERROR + f"rig: {e}".encode())
        return
    except Exception as e:
        conn.send_bytes(ERROR + f"{e}".encode())
        return
    conn.send_bytes(FRAME + renderer.gl.describe().encode())
    try:
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                break
            if msg is None:
                break
            try:
                frame = renderer.render(*msg)
            except Exception as e:
                conn.send_bytes(ERROR + f"{type(e).__name__}: {e}".encode())
                continue
            conn.send_bytes(FRAME + np.ascontiguousarray(frame, np.uint8).tobytes())
    finally:
        renderer.release()
