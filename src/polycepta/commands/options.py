"""Command-line options derived from a config dataclass, so defaults are written once.

Every field becomes ``--field-name`` with the field's ``metadata["help"]`` (and
``metadata["choices"]``) and its default shown in ``--help``; a tuple
field takes as many values as its default has (``--input-size 256 128``), or any number when
its default is an empty or variable-length tuple of floats. ``metadata["aliases"]`` (see
:func:`polycepta.fields.option_field`) adds older spellings that set a fixed value.

Options left out stay out of the parsed namespace, so :func:`config_from_args` can take them
from a base config (a named preset) instead of the dataclass defaults.
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any


def _option(name: str) -> str:
    return "--" + name.replace("_", "-")


def _dest(prefix: str, name: str) -> str:
    return f"{prefix}_{name}" if prefix else name


def add_config_args(
    parser: argparse.ArgumentParser,
    config_type: type,
    skip: set[str] | frozenset[str] = frozenset(),
    title: str = "defaults are the shipped recipe",
    defaults: Any = None,
    prefix: str = "",
) -> None:
    """One option per field of ``config_type`` (a dataclass) not in ``skip``; ``--help`` shows
    the values of ``defaults`` (default: the dataclass defaults), the ``base`` that
    :func:`config_from_args` should then be given. ``prefix`` names the options
    ``--PREFIX-FIELD`` (for a config beside another one)."""
    defaults = config_type() if defaults is None else defaults
    group = parser.add_argument_group(f"{config_type.__name__} ({title})")
    for field in dataclasses.fields(config_type):
        if field.name in skip:
            continue
        default = getattr(defaults, field.name)
        text = field.metadata.get("help", field.name.replace("_", " "))
        text = f"{text} (default: {_shown(default)})"
        dest = _dest(prefix, field.name)
        common = {"dest": dest, "default": argparse.SUPPRESS, "help": text}
        option = _option(dest)
        if isinstance(default, bool):
            group.add_argument(option, type=_boolean, metavar="{yes,no}", **common)
        elif isinstance(default, tuple):
            kind = type(default[0]) if default else float
            nargs = len(default) if field.name.endswith("size") else "*"
            group.add_argument(option, type=kind, nargs=nargs, **common)
        else:
            choices = field.metadata.get("choices")
            group.add_argument(option, type=type(default), choices=choices, **common)
        for alias, value in field.metadata.get("aliases", {}).items():
            group.add_argument(
                alias, dest=dest, action="store_const", const=value,
                default=argparse.SUPPRESS, help=f"same as {option} {_shown(value)}",
            )  # fmt: skip


def config_from_args(
    args: argparse.Namespace,
    config_type: type,
    skip: set[str] | frozenset[str] = frozenset(),
    base: Any = None,
    prefix: str = "",
) -> Any:
    """The dataclass built from the options :func:`add_config_args` added (with the same
    ``prefix``); fields whose option was not given come from ``base`` (default: the dataclass
    defaults)."""
    base = config_type() if base is None else base
    values = {}
    for field in dataclasses.fields(config_type):
        if field.name in skip:
            continue
        value = getattr(args, _dest(prefix, field.name), getattr(base, field.name))
        values[field.name] = tuple(value) if isinstance(value, list) else value
    return dataclasses.replace(base, **values)


def shown_options(values: dict[str, Any]) -> str:
    """Field values as the options that set them: ``--max-gap 5 --symmetric-loss yes``."""
    return " ".join(f"{_option(name)} {_shown(value)}" for name, value in values.items())


def _shown(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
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
