"""Config fields that carry their command-line help, read by ``commands/options.py``."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import field
from typing import Any


def option_field(
    default: Any,
    help_text: str,
    choices: tuple[str, ...] | None = None,
    aliases: dict[str, Any] | None = None,
):
    """A dataclass field with the help (and choices) its ``--field-name`` option shows.

    ``aliases`` maps other option spellings to the value each one sets (``{"--no-orth":
    False}``), for spellings older than the derived option.
    """
    metadata = {"help": help_text, "choices": choices, "aliases": aliases or {}}
    return field(default=default, metadata=metadata)


def checked_json_values(cls: type, values: dict) -> dict:
    """``values`` (fields of the dataclass ``cls`` read from JSON) checked against the field
    types: bools must be true/false, numbers finite numbers, strings strings, ``X | None`` may
    be null, ``tuple[float, float]`` a list of two numbers (returned as a tuple). Fields of
    other types pass unchecked. Raises ValueError naming the first bad field."""
    types = {f.name: str(f.type) for f in dataclasses.fields(cls)}
    out = dict(values)
    for name, value in values.items():
        declared = types.get(name, "")
        kind = declared.replace(" | None", "")
        if value is None and declared.endswith("| None"):
            continue
        if kind == "tuple[float, float]":
            if not (isinstance(value, list | tuple) and len(value) == 2
                    and all(_is_number(v) for v in value)):  # fmt: skip
                raise ValueError(f"{name}: two numbers, got {value!r}")
            out[name] = tuple(float(v) for v in value)
        elif kind in _JSON_CHECKS and not _JSON_CHECKS[kind](value):
            raise ValueError(f"{name}: {_JSON_WORDS[kind]}, got {value!r}")
    return out


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


_JSON_CHECKS = {
    "bool": lambda v: isinstance(v, bool),
    "int": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "float": _is_number,
    "str": lambda v: isinstance(v, str),
}
_JSON_WORDS = {"bool": "true or false", "int": "a whole number", "float": "a finite number",
               "str": "a string"}  # fmt: skip
