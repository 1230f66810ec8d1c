"""No function of the package is longer than a screen (docs: STYLE, "Small parts").

A function's length is the lines from its ``def`` to its last line, docstring and comments
included (decorators not); methods and nested functions count on their own, and a nested
function's lines count in the function around it too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import asanet

PACKAGE_ROOT = Path(asanet.__file__).resolve().parent
#: The most lines a function may have.
MAX_FUNCTION_LINES = 60


def function_lengths(source: str) -> list[tuple[str, int]]:
    """``(qualified name, lines)`` of every function and method in ``source``."""
    lengths = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = prefix + child.name
                lengths.append((name, child.end_lineno - child.lineno + 1))
                visit(child, name + ".")
            elif isinstance(child, ast.ClassDef):
                visit(child, prefix + child.name + ".")
            else:
                visit(child, prefix)

    visit(ast.parse(source), "")
    return lengths


def test_lengths_count_from_def_to_the_last_line():
    source = (
        "class A:\n    @staticmethod\n    def f():\n        '''Doc.'''\n\n        return 1\n"
        "\n\ndef g():\n    pass\n"
    )
    assert function_lengths(source) == [("A.f", 4), ("g", 2)]
    nested = "def outer():\n    def inner():\n        return 1\n    return inner\n"
    assert function_lengths(nested) == [("outer", 4), ("outer.inner", 2)]


def test_no_function_is_longer_than_a_screen():
    too_long = [
        f"{path.relative_to(PACKAGE_ROOT.parent)}:{name}:{lines}"
        for path in sorted(PACKAGE_ROOT.rglob("*.py"))
        for name, lines in function_lengths(path.read_text(encoding="utf-8"))
        if lines > MAX_FUNCTION_LINES
    ]
    assert not too_long, f"functions longer than {MAX_FUNCTION_LINES} lines (file:function:lines): " + ", ".join(
        too_long
    )
