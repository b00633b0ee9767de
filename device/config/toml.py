"""Reading a TOML config within limits that stop a hostile file, and the command-line
overrides merged over it."""

import re
import tomllib
from pathlib import Path
from typing import Any

from device.config.errors import ConfigError

DEFAULT_PATH = Path("/etc/facear/config.toml")
# A real config is a few kB and 2 levels deep; the limits stop a hostile file before tomllib
# recurses into it (RecursionError) or spends minutes on one long dotted key.
MAX_BYTES = 1 << 20
MAX_DEPTH = 32
DEFAULTS_SOURCE = "built-in defaults"


def read_document(
    path: str | Path | None, overrides: dict[str, Any] | None = None
) -> tuple[dict[str, Any], str]:
    """The parsed TOML of `path` (None: an empty one) with command-line overrides given as
    {"section.key": value} set over it (None values are ignored), and its source's name."""
    doc: dict[str, Any] = {}
    source = DEFAULTS_SOURCE
    if path is not None:
        p = Path(path)
        source = str(p)
        doc = parse_toml(_read(p), str(p))
    for dotted, value in (overrides or {}).items():
        if value is None:
            continue
        sname, name = dotted.split(".", 1)
        doc.setdefault(sname, {})[name] = value
    return doc, source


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
