"""The typed config: each section a frozen dataclass, composed in device.service.config."""

import dataclasses

import pytest

from device.config import ConfigError
from device.service import config


def test_the_sections_are_the_configs_attributes_in_order():
    names = [f.name for f in dataclasses.fields(config.Config) if f.name != "source"]
    assert names == [sec.NAME for sec in config.SECTIONS]


def test_sections_are_frozen_and_auto_values_resolved_once():
    cfg = config.load(None)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.tracking.detector = "hog"  # type: ignore[misc]
    assert (cfg.tracking.landmarks, cfg.tracking.detector) == ("mesh", "blazeface")
    assert cfg.tracking.wants_color
    seed = config.load(None, {"tracking.profile": "seed"}).tracking
    assert (seed.landmarks, seed.detector, seed.wants_color) == ("dlib", "lbp", False)


def test_a_changed_key_changes_its_section_only():
    old = config.load(None)
    new = dataclasses.replace(old, serial=dataclasses.replace(old.serial, baudrate=9600))
    assert config.changed_sections(old, new) == ["serial"]
    assert config.changed_sections(old, config.load(None)) == []


def test_list_defaults_are_not_shared_between_configs():
    a, b = config.load(None), config.load(None)
    assert a.serial.channels == b.serial.channels
    assert a.serial.channels is not b.serial.channels


def test_a_config_error_keeps_its_exit_status():
    with pytest.raises(ConfigError, match=r"osc.port = 70000 is not accepted") as e:
        config.load(None, {"osc.port": 70000})
    assert e.value.exit_code == 78
