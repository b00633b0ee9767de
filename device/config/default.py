"""The commented default config (`facear config --print-default`)."""

from collections.abc import Sequence
from typing import Any

from device.config.keys import Section


def default_toml(sections: Sequence[type[Section]]) -> str:
    """Every key of `sections`, in their order, with its doc, what it accepts and its
    default (an optional key without one commented out)."""
    lines = ["# FaceAR device configuration (TOML). Every key is optional; shown are defaults.", ""]
    for sec in sections:
        lines += [f"# {line}" for line in sec.DOC.splitlines()]
        lines.append(f"[{sec.NAME}]")
        for key in sec.config_keys():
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
