"""Hostile and broken image inputs to `facear track`: an image whose header declares more
than 50 megapixels is refused before it is decoded (naming it, exit 2); an image folder goes
on past files it cannot read, says which and how many, and exits 0; a video cut short says so.
The header reader itself is fuzzed in tests/test_fuzz_images.py."""

import struct
import subprocess
import sys
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from device.core.errors import InputError
from device.tracking.imagesize import HeaderError, declared_size
from device.tracking.sources import MAX_IMAGE_PIXELS, read_image

ROOT = Path(__file__).resolve().parent.parent


def facear(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "device", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )


def reader(data: bytes):
    return lambda offset, n: data[offset : offset + n]


def png_bomb(w: int, h: int) -> bytes:
    """A valid-looking PNG of a few hundred bytes that declares w x h grey pixels."""

    def chunk(kind: bytes, body: bytes) -> bytes:
        crc = zlib.crc32(kind + body) & 0xFFFFFFFF
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", crc)

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    idat = zlib.compress(b"\x00" * 4096)  # the first rows; the rest is "missing"
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


@pytest.mark.parametrize("ext", [".png", ".jpg", ".bmp", ".webp", ".tiff", ".pgm", ".ppm"])
@pytest.mark.parametrize("channels", [1, 3])
def test_the_declared_size_of_each_format_is_read_from_its_header(ext, channels):
    img = np.random.default_rng(0).integers(0, 255, (23, 37, channels), np.uint8)
    if ext == ".pgm" and channels == 3:
        img = img[:, :, 0]
    if ext == ".ppm" and channels == 1:
        img = np.repeat(img, 3, axis=2)
    ok, data = cv2.imencode(ext, img)
    assert ok
    assert declared_size(reader(data.tobytes())) == (37, 23)


def test_headers_that_cannot_tell_are_header_errors():
    for data in (b"", b"GIF89a", b"\x89PNG\r\n\x1a\n", b"\xff\xd8\xff\xd9", b"BM", b"P5 x y"):
        with pytest.raises(HeaderError):
            declared_size(reader(data))
    assert declared_size(reader(png_bomb(30000, 30000))) == (30000, 30000)


def test_an_image_declaring_too_many_pixels_is_refused_before_decoding(tmp_path):
    bomb = tmp_path / "bomb.png"
    bomb.write_bytes(png_bomb(30000, 30000))  # 900 MB decoded; a few hundred bytes here
    assert bomb.stat().st_size < 1000 and MAX_IMAGE_PIXELS < 30000 * 30000
    r = facear("track", str(bomb))
    assert r.returncode == 2, r.stderr
    assert f"{bomb}: declares 30000x30000 pixels, more than the 50 megapixel limit" in r.stderr
    assert "Traceback" not in r.stderr


def test_an_image_opencv_refuses_to_decode_is_an_input_error(tmp_path):
    # within the pixel limit, but wider than OpenCV decodes (2^20): cv2.error, caught
    wide = tmp_path / "wide.bmp"
    header = struct.pack(
        "<2sIHHIIiiHHIIiiII", b"BM", 0, 0, 0, 54, 40, 2**20 + 34, 21, 1, 24, 0, 0, 0, 0, 0, 0
    )
    wide.write_bytes(header + bytes(64))
    with pytest.raises(InputError, match="not a readable image"):
        read_image(wide)


def test_a_folder_goes_on_past_unreadable_images_and_counts_them(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "a.png"), np.zeros((60, 80), np.uint8))
    (folder / "b.png").write_bytes(b"not an image at all")
    (folder / "c.png").write_bytes(png_bomb(20000, 20000))
    cv2.imwrite(str(folder / "d.jpg"), np.full((60, 80), 128, np.uint8))
    r = facear("track", str(folder), "--detector", "haar")
    assert r.returncode == 0, r.stderr  # every frame it could read was processed
    frames = [line for line in r.stdout.splitlines() if line.startswith("{")]
    assert len(frames) == 2 and '"frame": 3' in frames[1]  # d.jpg keeps its place
    assert f"skipping {folder / 'b.png'}: not a readable image" in r.stderr
    assert f"skipping {folder / 'c.png'}: declares 20000x20000 pixels" in r.stderr
    assert "skipped 2 unreadable image(s) of 4" in r.stderr
    # a folder where nothing can be read is still exit 2, and so is one unreadable image
    for name in ("a.png", "d.jpg"):
        (folder / name).write_bytes(b"\x89PNG broken")
    r = facear("track", str(folder), "--detector", "haar")
    assert r.returncode == 2 and "none of its 4 images can be read" in r.stderr, r.stderr
    r = facear("track", str(folder / "b.png"))
    assert r.returncode == 2 and "b.png: not a readable image" in r.stderr


def test_a_video_cut_short_ends_with_a_warning(tmp_path):
    whole, cut = tmp_path / "whole.mkv", tmp_path / "cut.mkv"
    out = cv2.VideoWriter(str(whole), cv2.VideoWriter_fourcc(*"FFV1"), 30.0, (160, 120))
    rng = np.random.default_rng(1)
    for _ in range(60):
        out.write(rng.integers(0, 255, (120, 160, 3), np.uint8))  # noise: big frames
    out.release()
    data = whole.read_bytes()
    cut.write_bytes(data[: len(data) // 3])
    r = facear("track", str(cut), "--detector", "haar", "--profile", "seed", "--out", "/dev/null")
    assert r.returncode == 0, r.stderr  # what it holds is tracked
    assert f"{cut}: the video ended after" in r.stderr and "of the 60 frames" in r.stderr
    r = facear("track", str(whole), "--detector", "haar", "--profile", "seed", "--out", "/dev/null")
    assert r.returncode == 0 and "cut short" not in r.stderr, r.stderr
