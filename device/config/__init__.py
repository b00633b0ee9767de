"""One validated TOML config, the machinery only: keys and sections (keys.py), reading a
file within its limits (toml.py) and the commented default (default.py). It imports
nothing else of the device: each component declares its section as a dataclass beside
itself, and device.service.config composes them into the whole config."""

from device.config.default import default_toml
from device.config.errors import ConfigError
from device.config.keys import Key, Section, key, validate
from device.config.toml import (
    DEFAULT_PATH,
    DEFAULTS_SOURCE,
    MAX_BYTES,
    MAX_DEPTH,
    parse_toml,
    read_document,
    toml_depth,
)

__all__ = [
    "DEFAULTS_SOURCE",
    "DEFAULT_PATH",
    "MAX_BYTES",
    "MAX_DEPTH",
    "ConfigError",
    "Key",
    "Section",
    "default_toml",
    "key",
    "parse_toml",
    "read_document",
    "toml_depth",
    "validate",
]
