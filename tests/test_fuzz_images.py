"""Fuzz: the image header reader (device/imagesize.py) and the image loader behind `facear
track` (device/sources.read_image). Real PNG, JPEG, BMP, WebP, TIFF and PGM/PPM files,
mutated and cut short, and random bytes: the header reader gives a size or HeaderError, the
loader an image or InputError naming the file, nothing else, within 2 s and 500 MB."""

import cv2
import numpy as np
import pytest
from fuzz_budget import Budget  # noqa: E402
from hypothesis import example, given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from device.core.errors import InputError  # noqa: E402
from device.tracking.imagesize import HeaderError, declared_size  # noqa: E402
from device.tracking.sources import read_image  # noqa: E402

budget = Budget()
FORMATS = [".png", ".jpg", ".bmp", ".webp", ".tiff", ".pgm", ".ppm"]


@pytest.fixture(scope="module", autouse=True)
def report():
    yield
    print("\n" + budget.table())


def encoded(ext: str) -> bytes:
    img = np.random.default_rng(len(ext)).integers(0, 255, (21, 34, 3), np.uint8)
    ok, data = cv2.imencode(ext, img[:, :, 0] if ext == ".pgm" else img)
    assert ok
    return data.tobytes()


ORIGINALS = {ext: encoded(ext) for ext in FORMATS}


@st.composite
def image_files(draw) -> tuple[str, bytes]:
    ext = draw(st.sampled_from(FORMATS))
    if draw(st.integers(0, 5)) == 0:
        return ext, draw(st.binary(max_size=400))
    data = bytearray(ORIGINALS[ext])
    for _ in range(draw(st.integers(1, 6))):
        i = draw(st.integers(0, min(len(data) - 1, 80)))  # mostly the header
        data[i] = draw(st.integers(0, 255))
    if draw(st.booleans()):
        data = data[: draw(st.integers(0, len(data)))]
    return ext, bytes(data)


def size_of(data: bytes) -> str:
    try:
        w, h = declared_size(lambda offset, n: data[offset : offset + n])
    except HeaderError:
        return "HeaderError"
    assert isinstance(w, int) and isinstance(h, int) and w >= 0 and h >= 0
    return "a size"


@given(image_files())
@example((".pgm", b"P5 -34 21\n255\n"))  # found by the fuzz profile: a negative width
def test_fuzz_image_headers_give_a_size_or_header_error(case):
    budget.run("image header", lambda: size_of(case[1]))


def load(path) -> str:
    try:
        image = read_image(path)
    except InputError as e:
        assert str(e).startswith(f"{path}: ")
        return "InputError"
    assert image.dtype == np.uint8 and image.ndim in (2, 3) and image.size <= 3 * 50_000_000
    return "an image"


@given(image_files())
def test_fuzz_image_files_load_or_input_error(tmp_path_factory, case):
    ext, data = case
    path = tmp_path_factory.mktemp("img", numbered=True) / f"x{ext}"
    path.write_bytes(data)
    budget.run("image file (track INPUT)", lambda: load(path))


@pytest.mark.parametrize("ext", FORMATS)
def test_unmutated_images_load_at_their_size(tmp_path, ext):
    path = tmp_path / f"x{ext}"
    path.write_bytes(ORIGINALS[ext])
    # colour files stay colour (the mesh backend reads it), a grey PGM stays one channel
    assert read_image(path).shape == ((21, 34) if ext == ".pgm" else (21, 34, 3))
