"""One validated TOML config. Every key is declared once here (name, default, what is
accepted, a comment), which gives validation, `facear config --print-default` and the
command-line overrides the same source of truth.

Other parts of the device add their sections with `section(...)` at import time.
"""

import math
import re
import tomllib
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from device.core.errors import ConfigError

DEFAULT_PATH = Path("/etc/facear/config.toml")
# A real config is a few kB and 2 levels deep; the limits stop a hostile file before tomllib
# recurses into it (RecursionError) or spends minutes on one long dotted key.
MAX_BYTES = 1 << 20
MAX_DEPTH = 32


@dataclass(frozen=True)
class Key:
    name: str
    default: Any
    doc: str
    choices: tuple[Any, ...] | None = None
    minimum: float | None = None
    maximum: float | None = None
    optional: bool = False  # may be absent (None); written commented out in the default
    check: Callable[[Any, str], Any] | None = None  # custom validator: value, key -> value

    def accepted(self) -> str:
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        kind = _kind_name(self.default)
        if self.minimum is not None or self.maximum is not None:
            lo = "-inf" if self.minimum is None else f"{self.minimum:g}"
            hi = "inf" if self.maximum is None else f"{self.maximum:g}"
            return f"{_article(kind)} {kind} in [{lo}, {hi}]"
        return f"{_article(kind)} {kind}"

    def validate(self, value: Any, where: str) -> Any:
        key = f"{where}.{self.name}"
        if value is None and self.optional:
            return None
        if self.check is not None:
            return self.check(value, key)
        if self.choices is not None:
            if value not in self.choices:
                raise ConfigError(key, value, self.accepted())
            return value
        expected = type(self.default) if self.default is not None else str
        if expected is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if type(value) is not expected:
            raise ConfigError(key, value, self.accepted())
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(key, value, self.accepted())
        if self.minimum is not None and value < self.minimum:
            raise ConfigError(key, value, self.accepted())
        if self.maximum is not None and value > self.maximum:
            raise ConfigError(key, value, self.accepted())
        return value


def _article(word: str) -> str:
    return "an" if word[:1] in "aeiou" else "a"


def _kind_name(default: Any) -> str:
    return {bool: "boolean", int: "integer", float: "number", str: "string", list: "list"}.get(
        type(default), "string"
    )


@dataclass(frozen=True)
class Section:
    name: str
    doc: str
    keys: tuple[Key, ...]
    # fills in values that depend on other keys of the section (an "auto" default), in place
    resolve: Callable[[dict[str, Any]], None] | None = None


SECTIONS: dict[str, Section] = {}


def section(
    name: str, doc: str, keys: Iterable[Key],
    resolve: Callable[[dict[str, Any]], None] | None = None,
) -> Section:  # fmt: skip
    """Declare a config section (once per name)."""
    if name in SECTIONS:
        raise ValueError(f"config section [{name}] declared twice")
    SECTIONS[name] = Section(name, doc, tuple(keys), resolve)
    return SECTIONS[name]


class Config(dict[str, dict[str, Any]]):
    """Validated values: cfg["tracking"]["detector"]."""

    source: str = "built-in defaults"


def defaults() -> Config:
    cfg = Config({s.name: {k.name: k.default for k in s.keys} for s in SECTIONS.values()})
    return cfg


def validate(doc: dict[str, Any], source: str) -> Config:
    _load_sections()
    cfg = defaults()
    cfg.source = source
    for sname, values in doc.items():
        sec = SECTIONS.get(sname)
        if sec is None:
            raise ConfigError(
                sname,
                "[section]",
                "one of " + ", ".join(sorted(SECTIONS)),
                source,
                text=f"[{sname}] is not a known section; expected one of "
                + ", ".join(sorted(SECTIONS)),
            )
        if not isinstance(values, dict):
            raise ConfigError(sname, values, "a [table]", source)
        keys = {k.name: k for k in sec.keys}
        for name, value in values.items():
            key = keys.get(name)
            if key is None:
                raise ConfigError(
                    f"{sname}.{name}", value, "a key of [" + sname + "]: " + ", ".join(keys), source
                )
            try:
                cfg[sname][name] = key.validate(value, sname)
            except ConfigError as e:
                raise ConfigError(e.key, e.value, e.accepted, source) from None
    for sec in SECTIONS.values():
        if sec.resolve is not None:
            sec.resolve(cfg[sec.name])
    return cfg


def load(path: str | Path | None, overrides: dict[str, Any] | None = None) -> Config:
    """Read and validate `path` (None: the built-in defaults), then apply command-line
    overrides given as {"section.key": value} (None values are ignored)."""
    doc: dict[str, Any] = {}
    source = "built-in defaults"
    if path is not None:
        p = Path(path)
        source = str(p)
        doc = parse_toml(_read(p), str(p))
    for dotted, value in (overrides or {}).items():
        if value is None:
            continue
        sname, name = dotted.split(".", 1)
        doc.setdefault(sname, {})[name] = value
    return validate(doc, source)


def _read(p: Path) -> str:
    try:
        with open(p, "rb") as f:
            data = f.read(MAX_BYTES + 1)  # /dev/zero is not read to the end
        if len(data) > MAX_BYTES:
            raise ConfigError("--config", str(p), f"a TOML file of at most {MAX_BYTES} bytes")
        return data.decode()
    except FileNotFoundError:
        raise ConfigError("--config", str(p), "an existing TOML file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError("--config", str(p), f"a readable TOML file ({e})") from None


def parse_toml(text: str, where: str) -> dict[str, Any]:
    """tomllib.loads within the nesting limit: ConfigError naming `where`, nothing else."""
    if toml_depth(text) > MAX_DEPTH:
        raise ConfigError(
            "--config", where, f"TOML nested at most {MAX_DEPTH} levels (arrays, tables, keys)"
        )
    try:
        return tomllib.loads(text)
    except ValueError as e:  # TOMLDecodeError; an integer of 5000 digits
        raise ConfigError("--config", where, f"valid TOML ({e})") from None
    except RecursionError:  # a nesting the scan under-counted: still only a ConfigError
        raise ConfigError("--config", where, f"TOML nested at most {MAX_DEPTH} levels") from None


def toml_depth(text: str) -> int:
    """An upper bound of how deep a TOML text nests, without parsing it: open brackets and
    braces, plus the dots of the longest dotted key (tomllib recurses into the former and
    takes quadratic time in the latter). Strings and comments are skipped; stops counting
    past MAX_DEPTH."""
    depth = deepest = dots = 0
    for match in _TOML_TOKENS.finditer(text):
        token = match[0]
        if token in _OPEN:
            depth += 1
        elif token in _CLOSE:
            depth = max(0, depth - 1)
        if token == ".":
            dots += 1
        elif token in _KEY_END:  # a key ends at "=", a table header at "]"
            dots = 0
        deepest = max(deepest, depth + dots)
        if deepest > MAX_DEPTH:
            break
    return deepest


# strings (the four kinds), comments, then the one-character tokens toml_depth counts
_TOML_TOKENS = re.compile(
    r'"""(?:[^\\]|\\.)*?"""'  # multi-line basic
    r"|'''[\s\S]*?'''"  # multi-line literal
    r'|"(?:[^"\\\n]|\\.)*"'  # basic
    r"|'[^'\n]*'"  # literal
    r"|#[^\n]*"  # comment
    r"|[\[\]{}=,.\n]"
)
_OPEN, _CLOSE, _KEY_END = {"[", "{"}, {"]", "}"}, {"[", "]", "{", "}", "=", ",", "\n"}


def default_toml() -> str:
    """The commented default config (`facear config --print-default`)."""
    _load_sections()
    lines = ["# FaceAR device configuration (TOML). Every key is optional; shown are defaults.", ""]
    for sec in SECTIONS.values():
        lines += [f"# {line}" for line in sec.doc.splitlines()]
        lines.append(f"[{sec.name}]")
        for key in sec.keys:
            lines += [f"# {line}" for line in key.doc.splitlines()]
            lines.append(f"# accepted: {key.accepted()}")
            if key.default is None:
                lines.append(f"# {key.name} = ")
            else:
                lines.append(f"{key.name} = {_toml_value(key.default)}")
        lines.append("")
    return "\n".join(lines)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def _load_sections() -> None:
    """Import the modules that declare sections, so every section is known."""
    from device.tracking import settings  # noqa: F401, PLC0415
