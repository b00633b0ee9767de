"""The width and height an image file declares, read from its header without decoding it:
PNG, JPEG, BMP, WebP, TIFF and PGM/PPM (the formats `facear track` takes). OpenCV has no
header-only API, and a small file may declare a huge image (a 30000x30000 PNG of a few kB
decodes to 900 MB), so the size is checked before cv2.imread is allowed near it.

Pure over `read(offset, n)`, which returns up to n bytes at offset (b"" past the end)."""

import struct
from collections.abc import Callable

Read = Callable[[int, int], bytes]


class HeaderError(ValueError):
    """The header is not one of the formats above, or is cut short or malformed."""


def declared_size(read: Read) -> tuple[int, int]:
    """(width, height) the header declares; HeaderError when it cannot tell."""
    head = read(0, 32)
    if head.startswith(b"\x89PNG\r\n\x1a\n"):
        return _png(head)
    if head.startswith(b"\xff\xd8"):
        return _jpeg(read)
    if head.startswith(b"BM"):
        return _bmp(read(0, 26))
    if head.startswith(b"RIFF") and head[8:12] == b"WEBP":
        return _webp(head)
    if head[:4] in (b"II*\x00", b"MM\x00*"):
        return _tiff(read, "<" if head[:2] == b"II" else ">")
    if len(head) >= 2 and head[0:1] == b"P" and head[1:2] in b"123456":
        return _pnm(read(0, 4096))
    raise HeaderError("not a PNG, JPEG, BMP, WebP, TIFF, PGM or PPM header")


def _need(data: bytes, n: int) -> bytes:
    if len(data) < n:
        raise HeaderError("header cut short")
    return data


def _png(head: bytes) -> tuple[int, int]:
    _need(head, 24)
    if head[12:16] != b"IHDR":
        raise HeaderError("PNG without IHDR first")
    w, h = struct.unpack(">II", head[16:24])
    return w, h


# the SOFn markers that carry the frame size (not DHT C4, JPG C8, DAC CC)
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
_JPEG_MAX_SEGMENTS = 10_000  # an APPn chain longer than this is not a camera's JPEG


def _jpeg(read: Read) -> tuple[int, int]:
    pos = 2
    for _ in range(_JPEG_MAX_SEGMENTS):
        marker = read(pos, 2)
        if len(marker) < 2 or marker[0] != 0xFF:
            raise HeaderError("JPEG segment without a marker")
        kind = marker[1]
        if kind == 0xFF:  # fill byte
            pos += 1
            continue
        if kind in (0x01, *range(0xD0, 0xD8)):  # standalone markers: no length
            pos += 2
            continue
        if kind in (0xD9, 0xDA):  # end of image, start of scan: no frame header before it
            raise HeaderError("JPEG without a frame header")
        seg = _need(read(pos + 2, 7), 2)
        length = struct.unpack(">H", seg[:2])[0]
        if length < 2:
            raise HeaderError("JPEG segment of length < 2")
        if kind in _SOF:
            _need(seg, 7)
            h, w = struct.unpack(">HH", seg[3:7])
            return w, h
        pos += 2 + length
    raise HeaderError("JPEG with too many segments before its frame header")


def _bmp(head: bytes) -> tuple[int, int]:
    _need(head, 18)
    dib = struct.unpack("<I", head[14:18])[0]
    if dib == 12:  # BITMAPCOREHEADER: 16-bit sizes
        w, h = struct.unpack("<HH", _need(head, 22)[18:22])
        return w, h
    w, h = struct.unpack("<ii", _need(head, 26)[18:26])
    return abs(w), abs(h)  # a negative height is a top-down bitmap


def _webp(head: bytes) -> tuple[int, int]:
    _need(head, 30)
    chunk = head[12:16]
    if chunk == b"VP8X":
        w = int.from_bytes(head[24:27], "little") + 1
        h = int.from_bytes(head[27:30], "little") + 1
        return w, h
    if chunk == b"VP8L":
        if head[20] != 0x2F:
            raise HeaderError("WebP lossless without its signature")
        bits = int.from_bytes(head[21:25], "little")
        return (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1
    if chunk == b"VP8 ":
        if head[23:26] != b"\x9d\x01\x2a":
            raise HeaderError("WebP lossy without its start code")
        w, h = struct.unpack("<HH", head[26:30])
        return w & 0x3FFF, h & 0x3FFF
    raise HeaderError("WebP without a VP8, VP8L or VP8X chunk")


def _tiff(read: Read, order: str) -> tuple[int, int]:
    """The first image file directory's ImageWidth (256) and ImageLength (257)."""
    offset = struct.unpack(order + "I", _need(read(4, 4), 4))[0]
    count = struct.unpack(order + "H", _need(read(offset, 2), 2))[0]
    entries = _need(read(offset + 2, 12 * count), 12 * count)
    size: dict[int, int] = {}
    for i in range(count):
        tag, kind = struct.unpack(order + "HH", entries[12 * i : 12 * i + 4])
        if tag in (256, 257):
            value = entries[12 * i + 8 : 12 * i + 12]
            if kind == 3:  # SHORT
                size[tag] = struct.unpack(order + "H", value[:2])[0]
            elif kind == 4:  # LONG
                size[tag] = struct.unpack(order + "I", value)[0]
            else:
                raise HeaderError("TIFF image size of an unexpected type")
    if 256 not in size or 257 not in size:
        raise HeaderError("TIFF without ImageWidth and ImageLength")
    return size[256], size[257]


def _pnm(head: bytes) -> tuple[int, int]:
    tokens: list[bytes] = []
    for line in head[2:].splitlines():
        tokens += line.split(b"#", 1)[0].split()
        if len(tokens) >= 2:
            break
    try:
        w, h = int(tokens[0]), int(tokens[1])
    except (IndexError, ValueError):
        raise HeaderError("PGM/PPM without a width and height") from None
    if w < 0 or h < 0:
        raise HeaderError("PGM/PPM with a negative width or height")
    return w, h
