"""Reading a rig's files without trusting them (docs/rendering.md, "Rig files").

A rig may come from anywhere, so what it names is read only if it is a regular file inside
the rig's folder, or a data: URI, and within the size limits below; the loaders check the
sizes a file declares against what is really there before they allocate anything.

- `read_regular(path)`: a device (/dev/zero), FIFO or socket is refused before it is
  opened (os.stat), and again on the open file (opened O_NONBLOCK, so a FIFO swapped in
  meanwhile cannot hang the reader); a file over the limit is refused unread.
- `resolve_relative(folder, uri)`: a URI that is not a plain relative name (an absolute
  path, `..`, a scheme such as file: or http:) is refused.
- `decode_data_uri(uri)`: at most MAX_DATA_URI characters, base64 (or percent-encoded).
"""

from __future__ import annotations

import base64
import binascii
import math
import os
import re
import stat
from pathlib import Path, PurePosixPath
from urllib.parse import unquote, unquote_to_bytes

import numpy as np

from .blendshapes import RigError

MAX_FILE = 256 << 20  # bytes of any one rig file (.glb, .bin, .obj)
MAX_JSON = 32 << 20  # bytes of glTF JSON (a .gltf file, or a GLB's JSON chunk)
MAX_DATA_URI = 24 << 20  # characters of one data: URI
MAX_VERTICES = 2_000_000  # vertices of a whole rig
MAX_VALUES = 16_000_000  # numbers in one accessor, and targets x vertices of a rig

_SCHEME = re.compile(r"[A-Za-z][A-Za-z0-9+.-]*:")
_KINDS = (
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISSOCK, "a socket"),
    (stat.S_ISDIR, "a folder"),
)


def _kind(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def _mib(n: int) -> str:
    return f"{n / (1 << 20):g} MiB"


def read_regular(path: Path, limit: int = MAX_FILE, what: str = "") -> bytes:
    """The bytes of `path`, a regular file of at most `limit` bytes (RigError otherwise)."""
    label, _ = _stat_regular(path, what, limit)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
    except OSError as e:
        raise RigError(f"{label}: cannot read ({e.strerror})") from None
    with os.fdopen(fd, "rb") as f:
        st = os.fstat(fd)
        _check_regular(label, st, limit)  # the file opened is the file checked
        try:
            data = f.read(st.st_size + 1)  # (read(n) allocates n bytes up front)
        except OSError as e:
            raise RigError(f"{label}: cannot read ({e.strerror})") from None
    if len(data) > st.st_size:
        raise RigError(f"{label}: changed while it was read")
    return data


def _check_regular(label: str, st: os.stat_result, limit: int) -> None:
    if not stat.S_ISREG(st.st_mode):
        raise RigError(f"{label}: {_kind(st.st_mode)}, not a regular file")
    if st.st_size > limit:
        raise RigError(f"{label}: {st.st_size} bytes; a rig file may have at most {_mib(limit)}")


def file_size(path: Path, what: str = "") -> int:
    """The size of a regular file (RigError for anything else): checked before reading."""
    return _stat_regular(path, what, MAX_FILE)[1].st_size


def _stat_regular(path: Path, what: str, limit: int) -> tuple[str, os.stat_result]:
    """The label errors name `path` by, and its stat (RigError unless a regular file of at
    most `limit` bytes)."""
    label = f"{what} {path}" if what else str(path)
    try:
        st = os.stat(path)
    except OSError as e:
        raise RigError(f"{label}: cannot read ({e.strerror})") from None
    _check_regular(label, st, limit)
    return label, st


def resolve_relative(folder: Path, uri: str, what: str) -> Path:
    """`uri` as a file inside `folder`: a relative name without `..` (percent-escapes
    decoded), nothing else."""
    name = unquote(uri)
    if _SCHEME.match(uri) or name.startswith(("/", "\\")) or "\\" in name or "\x00" in name:
        raise RigError(
            f"{what} uri {uri[:80]!r}: only data: URIs and file names relative to the "
            "rig's folder are read"
        )
    parts = PurePosixPath(name).parts
    if not parts or ".." in parts:
        raise RigError(f"{what} uri {uri[:80]!r}: must name a file inside the rig's folder")
    return folder.joinpath(*parts)


def decode_data_uri(uri: str, what: str) -> bytes:
    if len(uri) > MAX_DATA_URI:
        raise RigError(
            f"{what}: a data: URI of {len(uri)} characters; at most {_mib(MAX_DATA_URI)} "
            "(put the buffer in a .bin file beside the .gltf, or use .glb)"
        )
    header, comma, payload = uri[5:].partition(",")
    if not comma:
        raise RigError(f"{what}: a data: URI without a comma")
    try:
        if header.endswith(";base64"):
            return base64.b64decode(payload, validate=True)
        return unquote_to_bytes(payload)
    except (binascii.Error, ValueError):
        raise RigError(f"{what}: a data: URI that is not valid base64") from None


def check_finite(label: str, positions: np.ndarray, deltas: np.ndarray, names: list[str]) -> None:
    """NaN or Inf vertices would draw nothing (a blank frame): refused, naming the first.
    Checked as the 32-bit floats the rig is drawn with (a 64-bit value past their range,
    a node translation of 3.4e38 say, becomes Inf there)."""
    with np.errstate(over="ignore"):
        positions, deltas = positions.astype(np.float32), deltas.astype(np.float32)
    bad = ~np.isfinite(positions).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise RigError(
            f"{label}: vertex {i} is not finite ({', '.join(f'{v:g}' for v in positions[i])}): "
            "NaN, Inf or beyond 32-bit floats: it cannot be drawn"
        )
    for name, d in zip(names, deltas, strict=False):
        bad = ~np.isfinite(d).all(axis=1)
        if bad.any():
            raise RigError(
                f"{label}: target {name}: vertex {int(np.argmax(bad))} moves by "
                "a non-finite amount (NaN or Inf)"
            )


def finite_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
