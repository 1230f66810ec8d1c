"""The ``asanet`` command.

Each area of the library contributes its subcommands through a module with a
``register(subparsers)`` function that adds parsers and sets ``run=<callable(args) -> int>``
(:data:`COMMAND_MODULES`); the argument types those modules share are in
:mod:`asanet._arguments`, below them, so that no command module imports this one back.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Optional, Sequence

#: Modules that add subcommands, in the order they appear in ``asanet --help``.
COMMAND_MODULES: list[str] = [
    "asanet.demo.commands",
    "asanet.data.commands",
    "asanet.train.commands",
    "asanet.eval.commands",
    "asanet.ablation.commands",
    "asanet.bench",
]

#: What a command raises for a problem with its inputs (bad values, missing or unreadable files):
#: printed as one line, exit status 1. Anything else (TypeError, AttributeError, ...) is a bug and
#: keeps its traceback.
USER_ERRORS = (ValueError, OSError)  # FileNotFoundError and PermissionError are OSErrors


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="asanet",
        description="Self-supervised monocular depth and ego-motion in dynamic scenes (ASANet).",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module_name in COMMAND_MODULES:
        importlib.import_module(module_name).register(subparsers)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "run", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args.run(args) or 0)
    except USER_ERRORS as error:
        print(f"asanet {args.command}: error: {error}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
