"""The models' input crops (device/mesh.py crop_tensor): each model reads the crop's grey level
in all three channels, scaled to its own range (Face Mesh and Iris 0..1, BlazeFace -1..1),
whichever way the crop is computed."""

import cv2
import numpy as np
import pytest

from device.tracking import mesh


@pytest.mark.parametrize(("lo", "hi"), [(0.0, 1.0), (-1.0, 1.0)])
@pytest.mark.parametrize("flip", [False, True])
def test_the_crop_is_the_grey_level_scaled_to_the_models_range(lo, hi, flip):
    gray = np.random.default_rng(3).integers(0, 256, (120, 160), dtype=np.uint8)
    roi = mesh.Roi(60.0, 50.0, 130.0, 0.2)
    got = mesh.crop_tensor(gray, roi, 64, lo, hi, flip)
    crop = cv2.warpAffine(
        gray,
        roi.to_crop(64, flip),
        (64, 64),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    want = crop.astype(np.float32) * np.float32((hi - lo) / 255.0) + np.float32(lo)
    assert got.shape == (64, 64, 3) and got.dtype == np.float32
    for channel in range(3):
        assert np.array_equal(got[:, :, channel], want)
    assert lo <= got.min() < got.max() <= hi
