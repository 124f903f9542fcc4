"""Command-line options derived from a config dataclass, so defaults are written once.

Every field becomes ``--field-name`` with the field's ``metadata["help"]`` (and
``metadata["choices"]``) and its default shown in ``--help``; a tuple
field takes as many values as its default has (``--input-size 256 128``), or any number when
its default is an empty or variable-length tuple of floats.
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any


def _option(name: str) -> str:
    return "--" + name.replace("_", "-")


def add_config_args(
    parser: argparse.ArgumentParser,
    config_type: type,
    skip: set[str] | frozenset[str] = frozenset(),
) -> None:
    """One option per field of ``config_type`` (a dataclass) not in ``skip``."""
    defaults = config_type()
    group = parser.add_argument_group(f"{config_type.__name__} (defaults are the shipped recipe)")
    for field in dataclasses.fields(config_type):
        if field.name in skip:
            continue
        default = getattr(defaults, field.name)
        text = field.metadata.get("help", field.name.replace("_", " "))
        text = f"{text} (default: {_shown(default)})"
        choices = field.metadata.get("choices")
        if isinstance(default, bool):
            group.add_argument(
                _option(field.name), type=_boolean, default=default, metavar="{yes,no}", help=text
            )
        elif isinstance(default, tuple):
            kind = type(default[0]) if default else float
            nargs = len(default) if field.name.endswith("size") else "*"
            group.add_argument(
                _option(field.name), type=kind, nargs=nargs, default=list(default), help=text
            )
        else:
            group.add_argument(
                _option(field.name), type=type(default), default=default, choices=choices,
                help=text,
            )  # fmt: skip


def config_from_args(
    args: argparse.Namespace, config_type: type, skip: set[str] | frozenset[str] = frozenset()
) -> Any:
    """The dataclass built from the options :func:`add_config_args` added."""
    values = {}
    for field in dataclasses.fields(config_type):
        if field.name in skip:
            continue
        value = getattr(args, field.name)
        values[field.name] = tuple(value) if isinstance(value, list) else value
    return config_type(**values)


def _shown(value: Any) -> str:
    if isinstance(value, tuple):
        return " ".join(str(v) for v in value) or "none"
    return str(value)


def _boolean(text: str) -> bool:
    lowered = text.strip().lower()
    if lowered in {"yes", "true", "1", "on"}:
        return True
    if lowered in {"no", "false", "0", "off"}:
        return False
    raise argparse.ArgumentTypeError(f"expected yes or no, got {text!r}")
