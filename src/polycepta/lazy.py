"""Lazy package attributes: ``import polycepta.x`` loads no heavy dependency until a name that
needs it is used (the CLI's ``--help`` and configuration-only imports stay fast)."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping


def lazy_getattr(package: str, public: Mapping[str, str]) -> Callable[[str], object]:
    """A module ``__getattr__`` that imports ``public[name]`` (a module path) on first use."""

    def __getattr__(name: str):
        if name in public:
            return getattr(importlib.import_module(public[name]), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
