import tomllib

import numpy as np
import pytest

from device.config import ConfigError
from device.service import config
from device.tracking.detect import largest, make_detector
from hw_sim import synth


def test_default_config_text_is_valid_toml_equal_to_defaults():
    text = config.default_toml()
    doc = tomllib.loads(text)
    assert config.validate(doc, "default") == config.load(None)
    assert "# accepted: one of 'auto', 'lbp', 'haar', 'hog', 'blazeface'" in text
    # the article follows the kind: "an integer", "a number"
    assert "# accepted: an integer in [1, 65535]" in text and "a integer" not in text


def test_an_unknown_section_reads_as_one(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[bad]\nx = 1\n")
    with pytest.raises(ConfigError) as e:
        config.load(path)
    assert str(e.value).startswith(f"{path}: [bad] is not a known section; expected one of ")
    assert "'[section]'" not in str(e.value)


def test_help_texts_show_no_format_escapes():
    """argparse %-formats help strings, not descriptions: a '%%' there reaches the user."""
    from device.cli.main import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.choices and "accuracy" in a.choices)
    for name, p in sub.choices.items():
        assert "%%" not in p.format_help(), name
    assert "% of the inter-ocular distance" in sub.choices["accuracy"].format_help()


@pytest.mark.parametrize(
    "toml, key",
    [
        ('[tracking]\nprofile = "fancy"', "tracking.profile"),
        ("[tracking]\nscale_factor = 5.0", "tracking.scale_factor"),
        ('[tracking]\nmirror = "yes"', "tracking.mirror"),
        ("[tracking]\nbogus = 1", "tracking.bogus"),
        ("[nosuch]\nx = 1", "nosuch"),
        ("[calibration]\nsamples = 0", "calibration.samples"),
        ("[camera]\nhorizontal_fov = 5", "camera.horizontal_fov"),
        ('[camera]\nhorizontal_fov = "wide"', "camera.horizontal_fov"),
    ],
)
def test_bad_config_names_key_value_and_what_is_accepted(tmp_path, toml, key):
    path = tmp_path / "c.toml"
    path.write_text(toml)
    with pytest.raises(ConfigError) as e:
        config.load(path)
    assert e.value.exit_code == 78
    assert key in str(e.value) and str(path) in str(e.value) and "expected" in str(e.value)


def test_unparsable_toml(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[tracking\n")
    with pytest.raises(ConfigError, match="valid TOML"):
        config.load(path)


def test_flags_override_the_file(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('[tracking]\ndetector = "haar"\nprofile = "seed"\n')
    cfg = config.load(path, {"tracking.detector": "hog", "tracking.profile": None})
    assert cfg.tracking.detector == "hog" and cfg.tracking.profile == "seed"


@pytest.mark.parametrize("name", ["lbp", "haar", "hog"])
def test_each_detector_finds_the_photo_face(name):
    face = synth.base_face()
    gray = face.image.mean(axis=2).astype(np.uint8)
    box = largest(make_detector(name).detect(gray))
    assert box is not None
    x, y, w, h = box
    cx, cy = face.landmarks[30]  # the nose tip lies inside the box
    assert x < cx < x + w and y < cy < y + h


def test_largest_face_wins():
    assert largest([(0, 0, 10, 10), (5, 5, 40, 30), (1, 1, 20, 20)]) == (5, 5, 40, 30)
    assert largest([]) is None
