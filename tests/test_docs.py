"""The design notes in docs/: every citation of them points at a file (and section) that exists,
no citation of the old, absent SPEC remains, and the code in docs/operators.md runs."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
#: Where the project cites its docs (csrc/ is checked for file names only).
CITING = ["python", "tests", "benchmarks", "scripts", "README.md", "docs"]
SOURCE_SUFFIXES = {".py", ".sh", ".md", ".cpp", ".h", ".txt", ".toml"}


def source_files(*places):
    for place in places:
        path = ROOT / place
        candidates = [path] if path.is_file() else sorted(path.rglob("*"))
        for candidate in candidates:
            if candidate.is_file() and candidate.suffix in SOURCE_SUFFIXES and "__pycache__" not in candidate.parts:
                yield candidate


def joined_text(path: Path) -> str:
    """The file with wrapped comment and docstring lines joined, so a citation split over two lines reads whole."""
    return re.sub(r"\s*\n\s*(?:#+|//+|\*)?\s*", " ", path.read_text(encoding="utf-8"))


def headings(doc: Path) -> set[str]:
    lines = doc.read_text().splitlines()
    return {line.lstrip("#").strip().strip("`").lower() for line in lines if line.startswith("## ")}


def citations(text: str):
    """``(file, section or None)`` of every ``docs/<file>.md`` and ``docs/<file>.md, <section>``."""
    for match in re.finditer(r"docs/([\w-]+\.md)(?:, ([A-Za-z_][\w ]*?)(?=[;:,.)`'\"]| [^a-z_]|$))?", text):
        yield match.group(1), match.group(2)


def test_no_citation_of_the_absent_spec():
    needle = "SPEC " + "§"  # spelled apart so that this file does not match itself
    offenders = [str(path.relative_to(ROOT)) for path in source_files(*CITING) if needle in path.read_text()]
    assert offenders == []


def test_cited_docs_and_sections_exist():
    missing = []
    for path in source_files(*CITING, "csrc"):
        for name, section in citations(joined_text(path)):
            doc = DOCS / name
            if not doc.is_file():
                missing.append(f"{path.relative_to(ROOT)}: docs/{name}")
            elif section and path.parts[len(ROOT.parts)] != "csrc":
                for part in section.split(" and "):
                    if part.strip().lower() not in headings(doc):
                        missing.append(f"{path.relative_to(ROOT)}: docs/{name}, {part}")
    assert missing == []


def test_readme_links_every_doc():
    readme = (ROOT / "README.md").read_text()
    for doc in sorted(DOCS.glob("*.md")):
        assert f"(docs/{doc.name})" in readme, doc.name


def test_the_example_of_the_operators_runs():
    pytest.importorskip("asanet.ops")
    blocks = re.findall(r"```python\n(.*?)```", (DOCS / "operators.md").read_text(), flags=re.S)
    assert blocks
    for block in blocks:
        namespace: dict = {}
        exec(compile(block, "docs/operators.md", "exec"), namespace)
        assert namespace["loss"].ndim == 0
        assert namespace["target_depth"].grad is not None and namespace["src_T_tgt"].grad is not None


def test_the_examples_of_the_readme_run(capsys):
    pytest.importorskip("asanet.ops")
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
    assert len(blocks) >= 2
    namespaces = []
    for block in blocks:
        namespace: dict = {}
        exec(compile(block, "README.md", "exec"), namespace)
        namespaces.append(namespace)
    objective = next(ns for ns in namespaces if "objective" in ns)
    assert objective["result"].loss.ndim == 0
    assert all(p.grad is not None for p in objective["depth_net"].parameters() if p.requires_grad)
    assert "photometric" in capsys.readouterr().out
