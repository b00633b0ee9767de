"""Colour sources keep their colour: a video file, an image folder and the video played as a
live camera deliver Frame.color (BGR, the size of the grey image), so the mesh backend gets
what its models were trained on; a grey image gives None."""

from pathlib import Path

import cv2
import numpy as np

from device.tracking.sources import ImageFiles, VideoFile
from device.tracking.video_camera import VideoCamera

# four solid quadrants: blue, green, red, white (BGR), large enough to survive the codec
QUADRANTS = np.zeros((64, 96, 3), np.uint8)
QUADRANTS[:32, :48] = (255, 0, 0)
QUADRANTS[:32, 48:] = (0, 255, 0)
QUADRANTS[32:, :48] = (0, 0, 255)
QUADRANTS[32:, 48:] = (255, 255, 255)


def quadrant_means(bgr: np.ndarray) -> np.ndarray:
    """(4, 3) mean B, G, R of each quadrant's inner part (away from the codec's edges)."""
    return np.array(
        [
            bgr[y + 8 : y + 24, x + 8 : x + 40].reshape(-1, 3).mean(axis=0)
            for y in (0, 32)
            for x in (0, 48)
        ]
    )


def write_video(path: Path, frames: int = 3) -> Path:
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (96, 64))
    for _ in range(frames):
        out.write(QUADRANTS)
    out.release()
    return path


def assert_colour(frame) -> None:
    assert frame.color is not None and frame.color.shape == (64, 96, 3)
    assert frame.color.dtype == np.uint8 and frame.gray.shape == (64, 96)
    assert np.abs(quadrant_means(frame.color) - quadrant_means(QUADRANTS)).max() < 12
    np.testing.assert_array_equal(frame.gray, cv2.cvtColor(frame.color, cv2.COLOR_BGR2GRAY))


def test_a_video_file_delivers_colour_frames(tmp_path):
    video = VideoFile(write_video(tmp_path / "quadrants.avi"))
    try:
        frames = list(video.frames())
    finally:
        video.close()
    assert len(frames) == 3
    for frame in frames:
        assert_colour(frame)


def test_the_video_as_a_live_camera_keeps_its_colour(tmp_path):
    camera = VideoCamera(write_video(tmp_path / "quadrants.avi"), realtime=False)
    try:
        frames = list(camera.frames())
    finally:
        camera.close()
    assert [f.seq for f in frames] == [0, 1, 2]
    for frame in frames:
        assert_colour(frame)


def test_colour_images_give_colour_and_grey_ones_none(tmp_path):
    cv2.imwrite(str(tmp_path / "a.png"), QUADRANTS)
    cv2.imwrite(str(tmp_path / "b.pgm"), cv2.cvtColor(QUADRANTS, cv2.COLOR_BGR2GRAY))
    colour, grey = ImageFiles(sorted(tmp_path.iterdir()), str(tmp_path)).frames()
    assert_colour(colour)
    np.testing.assert_array_equal(colour.color, QUADRANTS)  # PNG: exact
    assert grey.color is None and grey.gray.shape == (64, 96)
