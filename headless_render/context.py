"""OpenGL contexts without a display: moderngl through EGL, or through OSMesa as the fallback.

EGL is glcontext's own `egl` backend (Mesa's llvmpipe here, the board's GPU driver on the
device). OSMesa has no glcontext backend, but moderngl accepts any object with a
`load_opengl_function(name)` method as its loader: `OSMesaGetProcAddress` gives the
functions once an OSMesa context is current. Both render into framebuffer objects; the
OSMesa context's own buffer is only the 1x1 surface it needs to be made current.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import moderngl

log = logging.getLogger(__name__)

BACKENDS = ("egl", "osmesa")
GL_REQUIRE = 330

# osmesa.h
_OSMESA_FORMAT = 0x22
_OSMESA_RGBA = 0x1908
_OSMESA_DEPTH_BITS = 0x30
_OSMESA_STENCIL_BITS = 0x31
_OSMESA_PROFILE = 0x33
_OSMESA_CORE_PROFILE = 0x34
_OSMESA_CONTEXT_MAJOR_VERSION = 0x36
_OSMESA_CONTEXT_MINOR_VERSION = 0x37
_GL_UNSIGNED_BYTE = 0x1401

_OSMESA_NAMES = ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so")


class ContextError(RuntimeError):
    """No OpenGL context could be made with the requested backend."""


@dataclass
class GLContext:
    """A moderngl context and where it came from."""

    ctx: moderngl.Context
    backend: str  # "egl" or "osmesa"
    renderer: str
    version: str
    vendor: str
    _keep: list[Any] = field(default_factory=list, repr=False)  # OSMesa handles and buffer

    def describe(self) -> str:
        return f"{self.backend}: {self.renderer} ({self.version})"

    def release(self) -> None:
        try:
            self.ctx.release()
        finally:
            for item in self._keep:
                release = getattr(item, "destroy", None)
                if release is not None:
                    release()
            self._keep.clear()


def create_context(backend: str = "auto") -> GLContext:
    """An OpenGL >= 3.3 core context. `backend`: "egl", "osmesa" or "auto" (EGL, then
    OSMesa). The context is current in the calling thread; use it from that thread."""
    if backend == "auto":
        errors = []
        for name in BACKENDS:
            try:
                return create_context(name)
            except ContextError as e:
                errors.append(str(e))
                log.debug("%s", e)
        raise ContextError("no OpenGL backend works: " + "; ".join(errors))
    if backend == "egl":
        return _egl()
    if backend == "osmesa":
        return _osmesa()
    raise ValueError(f"unknown OpenGL backend {backend!r}; expected auto, egl or osmesa")


def _describe(ctx: moderngl.Context, backend: str, keep: list[Any]) -> GLContext:
    info = ctx.info
    return GLContext(
        ctx=ctx,
        backend=backend,
        renderer=str(info.get("GL_RENDERER", "?")),
        version=str(info.get("GL_VERSION", "?")),
        vendor=str(info.get("GL_VENDOR", "?")),
        _keep=keep,
    )


# the run-time libraries' sonames (libgl1, libegl1): glcontext 2.x (with moderngl 5.8.2, the
# release aarch64 has wheels for) asks for the unversioned libGL.so/libEGL.so by default,
# which only Debian's -dev packages provide
_EGL_LIBS = {"libgl": "libGL.so.1", "libegl": "libEGL.so.1"}


def _egl() -> GLContext:
    try:
        # Any: moderngl's stub types each of **settings as a dict
        settings: dict[str, Any] = {"backend": "egl", **_EGL_LIBS}
        ctx = moderngl.create_context(standalone=True, require=GL_REQUIRE, **settings)
    except Exception as e:  # glcontext raises plain Exceptions for a missing libEGL etc.
        raise ContextError(f"egl: {e}") from None
    return _describe(ctx, "egl", [])


class _OSMesaLib:
    _lock = threading.Lock()
    _lib: ctypes.CDLL | None = None

    @classmethod
    def get(cls) -> ctypes.CDLL:
        with cls._lock:
            if cls._lib is None:
                cls._lib = cls._load()
            return cls._lib

    @staticmethod
    def _load() -> ctypes.CDLL:
        names = list(_OSMESA_NAMES)
        env = os.environ.get("FACEAR_OSMESA_LIB")
        if env:
            names.insert(0, env)
        found = ctypes.util.find_library("OSMesa")
        if found:
            names.append(found)
        last: OSError | None = None
        for name in names:
            try:
                lib = ctypes.CDLL(name)
            except OSError as e:
                last = e
                continue
            lib.OSMesaCreateContextAttribs.restype = ctypes.c_void_p
            lib.OSMesaCreateContextAttribs.argtypes = [
                ctypes.POINTER(ctypes.c_int),
                ctypes.c_void_p,
            ]
            lib.OSMesaMakeCurrent.restype = ctypes.c_ubyte
            lib.OSMesaMakeCurrent.argtypes = [
                ctypes.c_void_p,
                ctypes.c_void_p,
                ctypes.c_uint,
                ctypes.c_int,
                ctypes.c_int,
            ]
            lib.OSMesaGetProcAddress.restype = ctypes.c_void_p
            lib.OSMesaGetProcAddress.argtypes = [ctypes.c_char_p]
            lib.OSMesaDestroyContext.restype = None
            lib.OSMesaDestroyContext.argtypes = [ctypes.c_void_p]
            return lib
        raise OSError(f"libOSMesa not found (install Debian's libosmesa6): {last}")


class OSMesaLoader:
    """An OSMesa core-profile context; moderngl's loader protocol on top of it."""

    def __init__(self) -> None:
        self.lib = _OSMesaLib.get()
        attrs = (ctypes.c_int * 13)(
            _OSMESA_FORMAT,
            _OSMESA_RGBA,
            _OSMESA_DEPTH_BITS,
            24,
            _OSMESA_STENCIL_BITS,
            8,
            _OSMESA_PROFILE,
            _OSMESA_CORE_PROFILE,
            _OSMESA_CONTEXT_MAJOR_VERSION,
            3,
            _OSMESA_CONTEXT_MINOR_VERSION,
            3,
            0,
        )
        self.handle = self.lib.OSMesaCreateContextAttribs(attrs, None)
        if not self.handle:
            raise OSError("OSMesaCreateContextAttribs failed (no OpenGL 3.3 core profile?)")
        self.buffer = (ctypes.c_ubyte * 4)()  # a 1x1 RGBA surface; rendering goes to FBOs
        self.make_current()

    def make_current(self) -> None:
        if not self.lib.OSMesaMakeCurrent(self.handle, self.buffer, _GL_UNSIGNED_BYTE, 1, 1):
            raise OSError("OSMesaMakeCurrent failed")

    # moderngl's loader protocol
    def load_opengl_function(self, name: str) -> int:
        return self.lib.OSMesaGetProcAddress(name.encode()) or 0

    def __enter__(self) -> None:
        self.make_current()

    def __exit__(self, *exc: object) -> None:
        pass

    def release(self) -> None:
        pass

    def destroy(self) -> None:
        if self.handle:
            self.lib.OSMesaDestroyContext(self.handle)
            self.handle = None


def _osmesa() -> GLContext:
    try:
        loader = OSMesaLoader()
        # Any: moderngl's stubs have neither its C module (mgl) nor the private fields below
        ctx: Any = moderngl.Context.__new__(moderngl.Context)
        mgl: Any = moderngl.mgl  # type: ignore[attr-defined]
        ctx.mglo, ctx.version_code = mgl.create_context(context=loader)
    except Exception as e:
        raise ContextError(f"osmesa: {e}") from None
    # What moderngl.create_context(standalone=True) sets on a new Context.
    ctx._info = None
    ctx._extensions = None
    ctx.extra = None
    ctx._gc_mode = None
    ctx._objects = deque()
    ctx._screen = None
    ctx.fbo = None
    if ctx.version_code < GL_REQUIRE:
        loader.destroy()
        raise ContextError(f"osmesa: OpenGL {ctx.version_code} < {GL_REQUIRE}")
    return _describe(ctx, "osmesa", [loader])


def probe(backend: str) -> dict[str, Any]:
    """Try one backend (for `facear check`): {"backend", "ok", "renderer", "version",
    "error"}."""
    try:
        gl = create_context(backend)
    except ContextError as e:
        return {"backend": backend, "ok": False, "error": str(e)}
    try:
        return {
            "backend": gl.backend,
            "ok": True,
            "renderer": gl.renderer,
            "version": gl.version,
            "vendor": gl.vendor,
        }
    finally:
        gl.release()
