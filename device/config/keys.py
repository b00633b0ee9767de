"""Config keys and sections: a section is a frozen dataclass whose fields are made with
`key(...)`, so each key's default, doc and checks sit on the field they describe."""

import copy
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any, ClassVar, Self

from device.config.errors import ConfigError

KEY = "facear.key"  # the field metadata entry that holds a field's Key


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
        if isinstance(value, int | float) and not self._in_range(value):
            raise ConfigError(key, value, self.accepted())
        return value

    def _in_range(self, value: float) -> bool:
        """Finite and within minimum..maximum (where given)."""
        if not math.isfinite(value):
            return False
        if self.minimum is not None and value < self.minimum:
            return False
        return self.maximum is None or value <= self.maximum


def _article(word: str) -> str:
    return "an" if word[:1] in "aeiou" else "a"


def _kind_name(default: Any) -> str:
    return {bool: "boolean", int: "integer", float: "number", str: "string", list: "list"}.get(
        type(default), "string"
    )


def key(
    default: Any,
    doc: str,
    *,
    choices: Sequence[Any] | None = None,
    minimum: float | None = None,
    maximum: float | None = None,
    optional: bool = False,
    check: Callable[[Any, str], Any] | None = None,
) -> Any:
    """A section field with its Key (the name is the field's). Typed Any so that
    `port: int = key(8080, ...)` reads as the field's own type."""
    k = Key(
        "", default, doc, tuple(choices) if choices else None, minimum, maximum, optional, check
    )
    if isinstance(default, list | dict):  # each instance its own copy
        return field(default_factory=lambda: copy.deepcopy(default), metadata={KEY: k})
    return field(default=default, metadata={KEY: k})


@dataclass(frozen=True)
class Section:
    """The base of a section's dataclass: NAME is its [table], DOC its comment."""

    NAME: ClassVar[str]
    DOC: ClassVar[str]

    @classmethod
    def config_keys(cls) -> tuple[Key, ...]:
        return tuple(
            replace(f.metadata[KEY], name=f.name) for f in fields(cls) if KEY in f.metadata
        )

    def resolved(self) -> Self:
        """The section with its "auto" values filled in from its other keys (the one place
        that does it; this one has none)."""
        return self


def validate(
    doc: Mapping[str, Any], source: str, sections: Sequence[type[Section]]
) -> dict[str, Section]:
    """Each of `sections` (by NAME) from the parsed TOML `doc`: unknown sections and keys and
    values not accepted are a ConfigError naming `source`; missing keys take defaults."""
    by_name = {s.NAME: s for s in sections}
    known = ", ".join(sorted(by_name))
    values: dict[str, dict[str, Any]] = {name: {} for name in by_name}
    for sname, table in doc.items():
        sec = by_name.get(sname)
        if sec is None:
            raise ConfigError(
                sname,
                "[section]",
                "one of " + known,
                source,
                text=f"[{sname}] is not a known section; expected one of " + known,
            )
        if not isinstance(table, dict):
            raise ConfigError(sname, table, "a [table]", source)
        keys = {k.name: k for k in sec.config_keys()}
        for name, value in table.items():
            k = keys.get(name)
            if k is None:
                raise ConfigError(
                    f"{sname}.{name}", value, "a key of [" + sname + "]: " + ", ".join(keys), source
                )
            try:
                values[sname][name] = k.validate(value, sname)
            except ConfigError as e:
                raise ConfigError(e.key, e.value, e.accepted, source) from None
    return {name: sec(**values[name]).resolved() for name, sec in by_name.items()}
