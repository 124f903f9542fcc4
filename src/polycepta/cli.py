"""The ``polycepta`` command line: argument parsing into config dataclasses, nothing else.

Each subcommand lives in :mod:`polycepta.commands` as a module with ``add_parser(subparsers)``
and ``run(args) -> int``. Errors a user can act on (:class:`PolyceptaError`) are printed on one
line without a traceback and give exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from polycepta.structures import PolyceptaError

ORT_TELEMETRY_VARIABLE = "ORT_DISABLE_TELEMETRY"
# Order is the order of `polycepta --help`.
COMMANDS = (
    "demo", "track", "track3d", "train", "train-reid", "eval", "eval-reid", "study", "bench",
    "export",
)  # fmt: skip


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("polycepta")
    except PackageNotFoundError:  # running from a source tree that was never installed
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="polycepta",
        description=(
            "Multi-object tracking with learned, recursive per-object appearance states "
            "(Polycepta). Run `polycepta demo` for a self-contained end-to-end example."
        ),
    )
    parser.add_argument("--version", action="version", version=f"polycepta {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        module_name = f"polycepta.commands.{name.replace('-', '_')}"
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:
                continue  # command not built yet
            raise
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    # onnxruntime (1.20 on) writes a device id and a telemetry database under
    # $XDG_CACHE_HOME/Microsoft at import, beside our own cache folder; this turns it off
    # unless the user chose otherwise.
    os.environ.setdefault(ORT_TELEMETRY_VARIABLE, "1")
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
