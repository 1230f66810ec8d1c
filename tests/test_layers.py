"""The package's layers run one way (docs: STYLE, "Layers run one way"): no module of asanet
imports a module that imports it back, and ``asanet.metrics`` is a leaf.

The import graph is read from the source, not from a running interpreter: every ``import`` and
``from ... import`` of every module counts, at module level or inside a function (a
function-local import that dodges a cycle is a cycle), and so does a string naming a module of
the package (``importlib.import_module("asanet.demo.commands")``). Importing ``a.b.c`` also
loads the packages ``a.b`` (their ``__init__``), so an edge to a module is an edge to each
package above it too, except the packages that hold the importing module itself.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import asanet

PACKAGE_ROOT = Path(asanet.__file__).resolve().parent
#: The layers from the bottom up (the package docstring's list): a module may import modules of
#: its own layer and of the layers before it. The private helpers (``asanet._*``) lie below all.
LAYERS = (
    ("asanet.geometry",),
    ("asanet.ops",),
    ("asanet.metrics",),
    ("asanet.networks",),
    ("asanet.losses",),
    ("asanet.data",),
    ("asanet.train",),
    ("asanet.eval",),
    ("asanet.demo",),
    ("asanet.ablation",),
    ("asanet.cli", "asanet.bench"),
)


def module_files() -> dict[str, Path]:
    """``{"asanet.train.trainer": path}`` for every Python module of the package."""
    modules = {}
    for path in sorted(PACKAGE_ROOT.rglob("*.py")):
        parts = ("asanet",) + path.relative_to(PACKAGE_ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    return modules


def is_package(module: str, modules: dict[str, Path]) -> bool:
    return modules[module].name == "__init__.py"


def resolve(module: str, level: int, name: str, modules: dict[str, Path]) -> str:
    """The absolute name of ``from <level dots><name> import ...`` written in ``module``."""
    if level == 0:
        return name
    package = module if is_package(module, modules) else module.rpartition(".")[0]
    base = package.split(".")[: len(package.split(".")) - (level - 1)]
    return ".".join(base + ([name] if name else []))


def imported_names(module: str, modules: dict[str, Path]) -> set[str]:
    """Every asanet module that ``module`` names in an import, anywhere in its file."""
    tree = ast.parse(modules[module].read_text(encoding="utf-8"), str(modules[module]))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = resolve(module, node.level, node.module or "", modules)
            for alias in node.names:
                submodule = f"{base}.{alias.name}"
                names.add(submodule if submodule in modules else base)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in modules:
            names.add(node.value)
    return {name for name in names if name in modules}


def import_graph() -> dict[str, set[str]]:
    """Module -> the asanet modules that importing it loads directly (packages above included)."""
    modules = module_files()
    graph = {}
    for module in modules:
        own_packages = {".".join(module.split(".")[:end]) for end in range(1, module.count(".") + 1)}
        edges = set()
        for target in imported_names(module, modules):
            parts = target.split(".")
            edges.update(".".join(parts[:end]) for end in range(2, len(parts) + 1))
        graph[module] = {target for target in edges if target != module and target not in own_packages}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str]:
    """One cycle ``[a, b, ..., a]`` of ``graph``, or ``[]`` when it has none (iterative DFS)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    for start in sorted(graph):
        if state.get(start):
            continue
        path, iterators = [start], [iter(sorted(graph[start]))]
        state[start] = 1
        while path:
            target = next(iterators[-1], None)
            if target is None:
                state[path.pop()] = 2
                iterators.pop()
            elif state.get(target) == 1:
                return path[path.index(target):] + [target]
            elif not state.get(target):
                state[target] = 1
                path.append(target)
                iterators.append(iter(sorted(graph[target])))
    return []


def test_the_graph_reader_sees_function_local_imports_and_packages_above():
    graph = import_graph()
    assert "asanet.metrics" in graph and "asanet.train.trainer" in graph
    # cli.py names the command modules as strings; the trainer imports the system of networks.
    assert "asanet.train.commands" in graph["asanet.cli"]
    assert {"asanet.networks", "asanet.networks.system"} <= graph["asanet.train.trainer"]
    # eval/commands.py imports the odometry protocol inside a function.
    assert "asanet.eval.odometry" in graph["asanet.eval.commands"]


def test_find_cycle_finds_one_and_only_one_that_is_there():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) == []
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]


def test_no_module_imports_a_module_that_imports_it_back():
    cycle = find_cycle(import_graph())
    assert not cycle, "import cycle: " + " -> ".join(cycle)


def test_metrics_import_nothing_else_of_asanet():
    # The package's parent, asanet itself (its __init__ imports nothing), is loaded by any import.
    script = (
        "import sys; import asanet.metrics; "
        "print('\\n'.join(sorted(name for name in sys.modules if name.startswith('asanet'))))"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600,
                            env={"PYTHONPATH": str(PACKAGE_ROOT.parent), "PATH": "/usr/bin:/bin"})
    assert result.returncode == 0, result.stderr
    loaded = result.stdout.split()
    others = [name for name in loaded if name != "asanet" and not name.startswith("asanet.metrics")]
    assert "asanet.metrics.depth" in loaded and others == []


def layer_of(module: str) -> int:
    """The index of ``module``'s layer in :data:`LAYERS`; -1 for the private helpers and the package itself."""
    for index, roots in enumerate(LAYERS):
        if any(module == root or module.startswith(root + ".") for root in roots):
            return index
    assert module == "asanet" or module.split(".")[1].startswith("_"), f"{module} belongs to no layer"
    return -1


def test_layers_import_only_the_layers_below_them():
    upward = [
        f"{module} -> {target}"
        for module, targets in sorted(import_graph().items())
        for target in sorted(targets)
        if layer_of(target) > layer_of(module)
    ]
    assert upward == []
