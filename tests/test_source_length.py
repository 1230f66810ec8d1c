"""No C++ source file in csrc/ is longer than MAX_FILE_LINES, and no C++ function longer than
MAX_FUNCTION_LINES (docs: STYLE, "Small parts"; tests/test_function_length.py holds the Python
limits).

The scan is lexical, not a C++ parser. Comments, string and character literals and preprocessor
lines are blanked first (line breaks kept); then every ``{`` opens a block whose header is the code
since the last ``;`` (outside parentheses), ``{`` or ``}``. A block is a function body when its header ends with the
``)`` of a parameter list (optionally followed by ``const``, ``noexcept``, ``override``,
``mutable``, ``-> type`` or ``__attribute__((...))``, or by a constructor's initializer list) or
with the ``]`` of a lambda's capture, and does not start with a control keyword (``if``, ``for``,
``while``, ``switch``, ``catch``) or ``else``. Lambdas count on their own and their lines count in
the function around them too. A function's length is the lines from the first line of its header
(a ``template <...>`` line included, the comment above it not) to its closing brace.
"""

from __future__ import annotations

import re
from pathlib import Path

CSRC = Path(__file__).resolve().parents[1] / "csrc"
#: The most lines a C++ source file (.h or .cpp) may have.
MAX_FILE_LINES = 500
#: The most lines a C++ function may have.
MAX_FUNCTION_LINES = 80

_LEXEMES = re.compile(
    r"//[^\n]*"  # line comment
    r"|/\*.*?\*/"  # block comment
    r'|"(?:\\.|[^"\\\n])*"'  # string literal
    r"|'(?:\\.|[^'\\\n])*'"  # character literal
    r"|^[ \t]*#(?:[^\n]*\\\n)*[^\n]*",  # preprocessor directive, with its continuation lines
    re.DOTALL | re.MULTILINE,
)
_CONTROL = re.compile(r"^(?:if|for|while|switch|catch|else|do|namespace|extern)\b")
_TRAILER = r"(?:\s|const\b|noexcept\b|override\b|final\b|mutable\b|->[^{};()]*|__attribute__\s*\(\(.*?\)\))*"
_FUNCTION_HEADER = re.compile(r"(?:\)" + _TRAILER + r"|\)\s*:.*\)" + r"|\]" + _TRAILER + r")$", re.DOTALL)


def blank_non_code(source: str) -> str:
    """``source`` with comments, literals and preprocessor lines replaced by spaces (same lines)."""
    return _LEXEMES.sub(lambda match: re.sub(r"[^\n]", " ", match.group(0)), source)


def function_lengths(source: str) -> list[tuple[str, int]]:
    """``(header, lines)`` of every function body and lambda in C++ ``source``, in order of their
    closing braces; ``header`` is the header's text squeezed to one line."""
    code = blank_non_code(source)
    lengths = []
    stack: list[tuple[bool, str, int, int]] = []  # (is a function, header, its first line, parentheses)
    header_start = 0
    parentheses = 0  # open ones in the current block: a ";" inside them (a for loop's) ends no header
    for index, char in enumerate(code):
        if char in "()":
            parentheses += 1 if char == "(" else -1
        elif char == "{":
            header = code[header_start:index]
            stripped = header.strip()
            first_line = code.count("\n", 0, header_start + len(header) - len(header.lstrip()))
            is_function = bool(stripped) and not _CONTROL.match(stripped) and bool(_FUNCTION_HEADER.search(stripped))
            stack.append((is_function, " ".join(stripped.split()), first_line, parentheses))
            header_start, parentheses = index + 1, 0
        elif char == "}":
            if stack:
                is_function, header, first_line, parentheses = stack.pop()
                if is_function:
                    lengths.append((header, code.count("\n", 0, index) - first_line + 1))
            header_start = index + 1
        elif char == ";" and parentheses == 0:
            header_start = index + 1
    return lengths


def test_the_scan_counts_functions_lambdas_and_constructors():
    source = (
        "// a comment with { braces }\n"
        "template <typename T>\n"
        "T twice(T value) {\n"
        '  const char* text = "}";\n'
        "  auto f = [&](int x) __attribute__((always_inline)) {\n"
        "    return x;\n"
        "  };\n"
        "  for (int i = 0; i < 2; ++i) {\n"
        "    value += value;\n"
        "  }\n"
        "  return value;\n"
        "}\n"
        "struct Cells {\n"
        "  Cells(int n) : size_(n), data_(n) {}\n"
        "  int size() const { return size_; }\n"
        "  int size_, data_;\n"
        "};\n"
        "#define TABLE(x) { x }\n"
        "int g() { return AT_DISPATCH([&] {\n  return 1;\n}); }\n"
    )
    lengths = function_lengths(source)
    assert [lines for _, lines in lengths] == [3, 11, 1, 1, 3, 3]
    assert lengths[1][0].startswith("template <typename T> T twice(T value)")
    assert lengths[2][0].startswith("Cells(int n) : size_(n)")


def test_a_long_function_is_found():
    body = "".join(f"  total += {i};\n" for i in range(MAX_FUNCTION_LINES))
    source = f"int sum() {{\n  int total = 0;\n{body}  return total;\n}}\n"
    assert [lines for _, lines in function_lengths(source)] == [MAX_FUNCTION_LINES + 4]


def sources() -> list[Path]:
    return sorted(path for path in CSRC.rglob("*") if path.suffix in (".h", ".cpp"))


def test_the_sources_are_found():
    names = {path.name for path in sources()}
    assert {"registration.cpp", "bilinear.h", "inverse_warp_kernels.cpp"} <= names


def test_no_source_file_is_longer_than_the_limit():
    too_long = [
        f"{path.relative_to(CSRC.parent)}:{lines}"
        for path in sources()
        if (lines := len(path.read_text(encoding="utf-8").splitlines())) > MAX_FILE_LINES
    ]
    assert not too_long, f"C++ files longer than {MAX_FILE_LINES} lines (file:lines): " + ", ".join(too_long)


def test_no_function_is_longer_than_the_limit():
    too_long = [
        f"{path.relative_to(CSRC.parent)}: {header[:80]} ({lines} lines)"
        for path in sources()
        for header, lines in function_lengths(path.read_text(encoding="utf-8"))
        if lines > MAX_FUNCTION_LINES
    ]
    assert not too_long, f"C++ functions longer than {MAX_FUNCTION_LINES} lines: " + "; ".join(too_long)
