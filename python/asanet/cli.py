"""The ``asanet`` command.

Each area of the library contributes its subcommands through a module with a
``register(subparsers)`` function that adds parsers and sets ``run=<callable(args) -> int>``.
Argument types shared by the commands live here: :func:`parse_size`, :func:`parse_path`,
:func:`positive_int`, :func:`positive_number`.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
from pathlib import Path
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


def parse_size(text: str, *, multiple: int = 1, minimum: int = 0) -> tuple[int, int]:
    """``"640x192"`` -> ``(640, 192)``: an image size ``WIDTHxHEIGHT`` given on a command line.

    For ``argparse``'s ``type=`` (with ``functools.partial`` for the keywords).

    Args:
        text: ``WIDTHxHEIGHT``, two whole numbers (``x`` or ``X`` between them).
        multiple: both sides must be multiples of this (32 for the networks).
        minimum: both sides must be at least this.

    Raises:
        argparse.ArgumentTypeError: ``text`` is not such a size.

    Example:
        >>> parse_size("640x192")
        (640, 192)
    """
    width, separator, height = text.lower().partition("x")
    if not separator or not width.isdigit() or not height.isdigit():
        raise argparse.ArgumentTypeError(f"size must look like WIDTHxHEIGHT (e.g. 640x192), got {text!r}")
    size = int(width), int(height)
    if any(side % multiple or side < minimum for side in size):
        rule = f"multiples of {multiple} and at least {minimum}" if multiple > 1 else f"at least {minimum}"
        raise argparse.ArgumentTypeError(f"width and height must be {rule}, got {text!r}")
    return size


def _positive(text: str, convert, noun: str):
    try:
        value = convert(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive {noun}, got {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a positive {noun}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """``"4"`` -> ``4``: a whole number ``>= 1`` (for ``argparse``'s ``type=``)."""
    return _positive(text, int, "integer")


def positive_number(text: str) -> float:
    """``"2.5"`` -> ``2.5``: a finite number ``> 0`` (for ``argparse``'s ``type=``)."""
    return _positive(text, float, "number")


def parse_path(text: str) -> str:
    """A file or folder given on a command line: any text but an empty one.

    For ``argparse``'s ``type=``: an empty path (``--out ""``, an unset shell variable) would
    otherwise mean the current folder, where a command would then read or write.

    Raises:
        argparse.ArgumentTypeError: ``text`` is empty or only spaces.
    """
    if not text.strip():
        raise argparse.ArgumentTypeError(f"a path must not be empty, got {text!r}")
    return text


def path_argument(text: str) -> Path:
    """:func:`parse_path` as a :class:`~pathlib.Path` (for ``argparse``'s ``type=``)."""
    return Path(parse_path(text))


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
