"""The console's address (with its token) as a QR code: in the terminal for
`facear web-token --qr`, and as an image for an attached display (the framebuffer sink)."""

from __future__ import annotations

import io

import cv2
import numpy as np


def _code(text: str):  # noqa: ANN202 - segno's QRCode
    import segno  # noqa: PLC0415 - only where a QR code is drawn

    return segno.make(text, error="m")


def terminal(text: str) -> str:
    """The QR code in block characters (two modules per character row), dark on light."""
    out = io.StringIO()
    _code(text).terminal(out=out, compact=True)
    return out.getvalue()


def image(text: str, caption: str | None = None, module_px: int = 4) -> np.ndarray:
    """An RGB image: the code with its quiet zone (black on white), the caption under it."""
    code = _code(text)
    modules = np.array([list(row) for row in code.matrix], dtype=bool)
    quiet = 4
    grid = np.pad(modules, quiet, constant_values=False)
    pixels = np.where(grid, 0, 255).astype(np.uint8)
    pixels = np.kron(pixels, np.ones((module_px, module_px), np.uint8))
    rgb = np.repeat(pixels[:, :, None], 3, axis=2)
    if caption:
        rgb = _with_caption(rgb, caption)
    return rgb


def _with_caption(rgb: np.ndarray, caption: str) -> np.ndarray:
    font, scale, thick = cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1
    (tw, th), base = cv2.getTextSize(caption, font, scale, thick)
    width = max(rgb.shape[1], tw + 8)
    band = np.full((th + base + 8, width, 3), 255, np.uint8)
    cv2.putText(band, caption, (4, th + 4), font, scale, (0, 0, 0), thick, cv2.LINE_AA)
    top = np.full((rgb.shape[0], width, 3), 255, np.uint8)
    x0 = (width - rgb.shape[1]) // 2
    top[:, x0 : x0 + rgb.shape[1]] = rgb
    return np.vstack([top, band])
