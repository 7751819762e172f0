"""The layers only point down, and no two modules import each other in a circle.

    schemas  ->  ad_arch  ->  simulator  ->  experiments  ->  bench
                        \\->  skills     -/

A module may import its own package and the layers below it: ``skills`` and ``simulator`` sit
side by side above the framework and never import each other (a skill reads maps and robot
data from ``schemas``, not from the simulator's worlds). Every import counts for the layer rule,
those under ``if TYPE_CHECKING:`` too. For cycles, an import counts if it runs: at module level
or inside a function (a lazy import still ties the two modules together); an import under
``if TYPE_CHECKING:`` never runs, so it cannot close a cycle.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

ALLOWED: dict[str, frozenset[str]] = {
    "schemas": frozenset({"schemas"}),
    "ad_arch": frozenset({"schemas", "ad_arch"}),
    "simulator": frozenset({"schemas", "ad_arch", "simulator"}),
    "skills": frozenset({"schemas", "ad_arch", "skills"}),
    "experiments": frozenset({"schemas", "ad_arch", "simulator", "skills", "experiments"}),
    "bench": frozenset({"schemas", "ad_arch", "simulator", "skills", "experiments", "bench"}),
}


@dataclass(frozen=True)
class Import:
    source: str  # the importing module
    target: str  # the imported project module
    line: int
    type_checking: bool

    def __str__(self) -> str:
        where = " (under TYPE_CHECKING)" if self.type_checking else ""
        return f"{self.source}:{self.line} imports {self.target}{where}"


def module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def project_modules(root: Path, packages: tuple[str, ...]) -> dict[str, Path]:
    modules: dict[str, Path] = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            if "__pycache__" not in path.parts:
                modules[module_name(root, path)] = path
    return modules


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _resolve(name: str, modules: dict[str, Path], script_dir: str | None) -> str | None:
    """The project module that ``name`` names, or its nearest enclosing project module. A
    script folder (no ``__init__.py``, as ``bench/``) imports its neighbours by their bare name."""
    if script_dir is not None and f"{script_dir}.{name}" in modules:
        return f"{script_dir}.{name}"
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def imports_of(module: str, path: Path, modules: dict[str, Path]) -> list[Import]:
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    script_dir = package if not (path.parent / "__init__.py").exists() else None
    found: list[Import] = []

    def visit(node: ast.AST, type_checking: bool) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.body:
                visit(child, True)
            for child in node.orelse:
                visit(child, type_checking)
            return
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            # `from pkg import submodule` imports the submodule; `from mod import name` the module.
            names = [f"{prefix}.{alias.name}" if f"{prefix}.{alias.name}" in modules else prefix
                     for alias in node.names]
        for name in names:
            target = _resolve(name, modules, script_dir)
            if target is not None and target != module:
                imp = Import(module, target, getattr(node, "lineno", 0), type_checking)
                if imp not in found:
                    found.append(imp)
        for child in ast.iter_child_nodes(node):
            visit(child, type_checking)

    visit(tree, False)
    return found


def layer_violations(imports: list[Import]) -> list[str]:
    bad = []
    for imp in imports:
        layer, target_layer = imp.source.split(".")[0], imp.target.split(".")[0]
        if target_layer not in ALLOWED[layer]:
            bad.append(f"{imp}: {layer} may import only {', '.join(sorted(ALLOWED[layer]))}")
    return bad


def cycles(imports: list[Import]) -> list[list[str]]:
    """Every strongly connected group of two or more modules over the imports that run."""
    graph: dict[str, set[str]] = {}
    for imp in imports:
        if not imp.type_checking:
            graph.setdefault(imp.source, set()).add(imp.target)
            graph.setdefault(imp.target, set())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[list[str]] = []

    def connect(node: str) -> None:  # Tarjan's algorithm, iterative over the successors
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        work = [(node, iter(sorted(graph[node])))]
        while work:
            current, successors = work[-1]
            advanced = False
            for nxt in successors:
                if nxt not in index:
                    index[nxt] = low[nxt] = len(index)
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(sorted(graph[nxt]))))
                    advanced = True
                    break
                if nxt in on_stack:
                    low[current] = min(low[current], index[nxt])
            if advanced:
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[current])
            if low[current] == index[current]:
                group = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    group.append(member)
                    if member == current:
                        break
                if len(group) > 1:
                    groups.append(sorted(group))

    for node in sorted(graph):
        if node not in index:
            connect(node)
    return groups


def all_imports(root: Path) -> list[Import]:
    modules = project_modules(root, tuple(ALLOWED))
    return [imp for module, path in modules.items() for imp in imports_of(module, path, modules)]


def test_layers_only_point_down() -> None:
    bad = layer_violations(all_imports(ROOT))
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


def test_no_import_cycles() -> None:
    found = cycles(all_imports(ROOT))
    assert not found, "import cycles:\n" + "\n".join(" <-> ".join(group) for group in found)


# The checker itself, on a small tree made for it: it must be able to fail.
def _tree(root: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    for package in ALLOWED:
        (root / package).mkdir(exist_ok=True)
        if package != "bench":  # a folder of scripts, as the real one
            (root / package / "__init__.py").touch()
    return root


def test_checker_finds_an_upward_import_even_under_type_checking(tmp_path: Path) -> None:
    root = _tree(tmp_path, {
        "ad_arch/core.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from skills.watch import W\n",
        "skills/watch.py": "from simulator.worlds import rooms\n",
        "simulator/worlds.py": "rooms = 1\n",
    })
    bad = layer_violations(all_imports(root))
    assert len(bad) == 2
    assert "ad_arch.core:3 imports skills.watch (under TYPE_CHECKING)" in bad[0]
    assert "skills.watch:1 imports simulator.worlds" in bad[1]


def test_checker_finds_a_lazy_cycle_but_not_a_type_checking_one(tmp_path: Path) -> None:
    root = _tree(tmp_path, {
        "bench/a.py": "from b import f\n",
        "bench/b.py": "import a\n",
        "ad_arch/cli.py": "def main():\n    from .demo import run\n",
        "ad_arch/demo.py": "from ad_arch.cli import main\n",
        "ad_arch/skill.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .server import S\n",
        "ad_arch/server.py": "from . import skill\n",
    })
    assert cycles(all_imports(root)) == [["ad_arch.cli", "ad_arch.demo"], ["bench.a", "bench.b"]]
