"""The package's layers, read from its imports: arrows only ever point down, and no two modules
import each other (docs/layout.md). Also: no file of the package, its docs or its examples cites
a document that is not in the repository."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "sot2_drake"

# What each layer may import of ours (besides itself). The CLI and the package's lazy public
# face (sot2_drake/__init__.py) sit on top and may import anything.
ALLOWED = {
    "core": set(),
    "systems": {"core"},
    "scenario": {"systems", "core"},
    "experiments": {"scenario", "systems", "core", "views"},
    "deploy": {"scenario", "systems", "core", "views"},
    "views": {"scenario", "systems", "core"},
}
TOP = {"cli", "__init__"}
MAX_LINES = 600


def module_name(path: Path, package: Path = PACKAGE) -> str:
    parts = list(path.relative_to(package.parent).with_suffix("").parts)
    if parts[-1] == "__init__" and len(parts) > 1:
        parts = parts[:-1]
    return ".".join(parts)


def imported_modules(tree: ast.AST, known: set[str]) -> set[str]:
    """Every module of ours that ``tree`` imports (at any depth, also inside functions)."""
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        else:
            continue
        for name in names:
            if name.split(".")[0] != "sot2_drake":
                continue
            while name not in known and "." in name:
                name = name.rsplit(".", 1)[0]
            if name in known:
                found.add(name)
    return found


def imports_pydrake(tree: ast.AST) -> bool:
    for node in ast.walk(tree):
        if isinstance(node, ast.Import) and any(a.name.split(".")[0] in ("pydrake", "drake")
                                                for a in node.names):
            return True
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in (
            "pydrake", "drake"
        ):
            return True
    return False


def layer_of(module: str) -> str:
    parts = module.split(".")
    return "__init__" if len(parts) == 1 else parts[1]


def import_graph(package: Path = PACKAGE) -> dict[str, tuple[set[str], ast.AST]]:
    files = {module_name(path, package): path for path in package.rglob("*.py")}
    known = set(files)
    graph = {}
    for module, path in files.items():
        tree = ast.parse(path.read_text(), str(path))
        graph[module] = (imported_modules(tree, known) - {module}, tree)
    return graph


def layer_violations(graph: dict[str, tuple[set[str], ast.AST]]) -> list[str]:
    problems = []
    for module, (imports, tree) in sorted(graph.items()):
        layer = layer_of(module)
        if layer in TOP:
            continue
        if layer not in ALLOWED:
            problems.append(f"{module}: not in a known layer {sorted(ALLOWED)}")
            continue
        for target in sorted(imports):
            target_layer = layer_of(target)
            if target_layer != layer and target_layer not in ALLOWED[layer]:
                problems.append(f"{module} ({layer}) imports {target} ({target_layer})")
        if layer == "core" and imports_pydrake(tree):
            problems.append(f"{module} (core) imports pydrake")
    return problems


def mutual_imports(graph: dict[str, tuple[set[str], ast.AST]]) -> list[str]:
    """Modules importing each other directly, and longer import cycles (by depth-first
    search), ignoring a package's ``__init__`` importing its own submodules."""
    edges = {m: {t for t in imports if not m.startswith(t + ".")} for m, (imports, _) in
             graph.items()}
    problems = []
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                cycle = stack[stack.index(nxt):] + [nxt]
                problems.append(" -> ".join(cycle))
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for node in sorted(edges):
        if node not in state:
            visit(node)
    return problems


def test_every_layer_imports_only_the_layers_below_it():
    assert layer_violations(import_graph()) == []


def test_no_import_cycles():
    assert mutual_imports(import_graph()) == []


def test_modules_stay_small():
    long = {module_name(p): n for p in PACKAGE.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert long == {}, f"modules over {MAX_LINES} lines: {long}"


def test_every_layer_has_a_docstring():
    for layer in ALLOWED:
        init = PACKAGE / layer / "__init__.py"
        assert ast.get_docstring(ast.parse(init.read_text())), f"{init} needs a docstring"


# A document that is not in the repository: the package, its docs and its examples cite the
# paper's equation numbers or docs/equations.md instead (issue 25).
UNFOLLOWABLE = ("SPEC §", "SPEC section", "SPEC.md")
CITING = (PACKAGE, PACKAGE.parent / "docs", PACKAGE.parent / "examples",
          PACKAGE.parent / "diagrams")


def unfollowable_references(roots: tuple[Path, ...] = CITING) -> list[str]:
    """``path:line: text`` of every line under ``roots`` that cites one of UNFOLLOWABLE."""
    found = []
    for root in roots:
        for path in sorted(root.rglob("*")):
            if not path.is_file() or "__pycache__" in path.parts:
                continue
            try:
                text = path.read_text(encoding="utf-8")
            except UnicodeDecodeError:  # a binary file (an image)
                continue
            for number, line in enumerate(text.splitlines(), 1):
                if any(word.lower() in line.lower() for word in UNFOLLOWABLE):
                    found.append(f"{path.relative_to(root.parent)}:{number}: {line.strip()}")
    return found


def test_no_file_cites_a_document_outside_the_repository():
    assert unfollowable_references() == []


def test_a_spec_reference_is_caught(tmp_path):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "a.py").write_text('"""The law (SPEC §2)."""\n')
    (tmp_path / "pkg" / "b.md").write_text("see spec Section 4\nfine: TIMESPEC\n")
    assert unfollowable_references((tmp_path / "pkg",)) == [
        "pkg/a.py:1: \"\"\"The law (SPEC §2).\"\"\"", "pkg/b.md:1: see spec Section 4"]


def write_package(root: Path, files: dict[str, str]) -> Path:
    package = root / "sot2_drake"
    for name, text in files.items():
        path = package / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return package


@pytest.mark.parametrize(
    ("files", "expected"),
    [
        ({"core/a.py": "from sot2_drake.systems.b import X\n", "systems/b.py": "X = 1\n"},
         "sot2_drake.core.a (core) imports sot2_drake.systems.b (systems)"),
        ({"core/a.py": "import pydrake.systems\n"}, "sot2_drake.core.a (core) imports pydrake"),
        ({"systems/a.py": "def f():\n    from sot2_drake.scenario import wiring\n",
          "scenario/wiring.py": "Y = 2\n"},
         "sot2_drake.systems.a (systems) imports sot2_drake.scenario.wiring (scenario)"),
    ],
)
def test_a_wrong_import_is_caught(tmp_path, files, expected):
    graph = import_graph(write_package(tmp_path, files))
    assert expected in layer_violations(graph)


def test_a_cycle_is_caught(tmp_path):
    package = write_package(tmp_path, {
        "core/a.py": "from sot2_drake.core import b\n",
        "core/b.py": "def f():\n    from sot2_drake.core.a import g\n",
    })
    assert mutual_imports(import_graph(package)) == [
        "sot2_drake.core.a -> sot2_drake.core.b -> sot2_drake.core.a"
    ]
