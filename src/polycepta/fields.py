"""Config fields that carry their command-line help, read by ``commands/options.py``."""

from __future__ import annotations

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
