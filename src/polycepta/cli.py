"""The ``polycepta`` command line: argument parsing into config dataclasses, nothing else.

Each subcommand lives in :mod:`polycepta.commands` as a module with ``add_parser(subparsers)``
and ``run(args) -> int``. Errors a user can act on (:class:`PolyceptaError`) are printed on one
line without a traceback and give exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from polycepta.structures import PolyceptaError

# Order is the order of `polycepta --help`.
COMMANDS = ("demo", "track", "track3d", "train", "eval", "study", "bench", "export")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="polycepta",
        description=(
            "Multi-object tracking with learned, recursive per-object appearance states "
            "(Polycepta). Run `polycepta demo` for a self-contained end-to-end example."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"polycepta.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"polycepta.commands.{name}":
                continue  # command not built yet
            raise
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except PolyceptaError as exc:
        print(f"polycepta {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"polycepta {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
