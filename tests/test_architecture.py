"""The house rules of the source tree, checked on its import graph (every import counts: module level,
inside functions, under ``TYPE_CHECKING``):

- one installed name: code imports ``scrbench.*``, never the bare folder names;
- data flows one way: datasets -> methods -> benchmark (methods never import benchmark, scoring
  never imports methods, datasets import neither);
- benchmark/ stands on floors, and a floor imports only the floors below it: ``scoring`` (pure
  figures of poses) < ``results`` (the store and what is computed from stored runs) < ``execution``
  (running jobs, which records results) < ``presentation`` (tables, plots, the report, which read
  results); ``commands`` and ``cli`` are on top and nothing below imports them;
- no import cycles between modules (a package's ``__init__`` importing its own submodules is how a
  package exposes them, not a cycle).

The command line loads its commands by string (``cli.COMMANDS``, so ``--help`` imports none of them);
those strings are edges of the graph too, and each must name a command that imports.
"""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import click
import pytest

from scrbench.benchmark.cli import COMMANDS

REPO = Path(__file__).resolve().parents[1]
ROOTS = {"src/scrbench": "scrbench", "benchmark": "scrbench.benchmark", "methods": "scrbench.methods",
         "datasets": "scrbench.datasets", "results/reference": "scrbench.reference"}


def _modules() -> dict[str, Path]:
    found = {}
    for folder, package in ROOTS.items():
        root = REPO / folder
        for path in root.rglob("*.py"):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join([package, *parts])] = path
    return found


MODULES = _modules()


def _imported_names(node: ast.Import | ast.ImportFrom, module: str, is_package: bool) -> list[str]:
    """The absolute names one import statement of ``module`` names: relative imports resolved, and a
    name imported from a package taken as the package's submodule when one exists by that name."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    base = node.module or ""
    if node.level:
        anchor = module.split(".") if is_package else module.split(".")[:-1]
        anchor = anchor[: len(anchor) - (node.level - 1)]
        base = ".".join([*anchor, base] if base else anchor)
    return [f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base for alias in node.names]


def _tree_module(name: str) -> str:
    """The module of the tree a dotted name lies in ('' for a name outside the tree)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name


def _imports(module: str, path: Path) -> set[str]:
    """Modules of the tree that ``module`` imports (a name imported from a package counts as the
    package's submodule when one exists by that name)."""
    is_package = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            for name in map(_tree_module, _imported_names(node, module, is_package)):
                if name and name != module:
                    out.add(name)
    return out


def _command_module(target: str) -> str:
    """The module of a ``cli.COMMANDS`` entry (``"module:attribute"`` under benchmark.commands)."""
    return f"scrbench.benchmark.commands.{target.partition(':')[0]}"


GRAPH = {module: _imports(module, path) for module, path in MODULES.items()}
# the string-loaded commands are imports of the command line, as the architecture sees it
GRAPH["scrbench.benchmark.cli"] |= {_command_module(target) for target, _ in COMMANDS.values()}

#: benchmark/'s floors, lowest first: a module imports its own floor and the ones below, never above.
FLOORS = ("scrbench.benchmark.scoring", "scrbench.benchmark.results", "scrbench.benchmark.execution",
          "scrbench.benchmark.presentation")
#: The top: what the user calls. Nothing of the floors, perf/ or suites/ imports it.
TOP = ("scrbench.benchmark.commands", "scrbench.benchmark.cli")


def _raw_imports(path: Path) -> list[str]:
    names = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            names.append(node.module)
    return names


def test_the_tree_is_found():
    assert {"scrbench", "scrbench.benchmark.cli", "scrbench.methods.base", "scrbench.datasets.scene"} <= set(GRAPH)


@pytest.mark.parametrize("folder", ["src/scrbench", "benchmark", "methods", "datasets", "tests"])
def test_code_imports_scrbench_never_the_bare_folder_names(folder):
    bad = [f"{path.relative_to(REPO)}: {name}" for path in (REPO / folder).rglob("*.py")
           for name in _raw_imports(path) if name.split(".")[0] in ("benchmark", "methods", "datasets")]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize(("layer", "forbidden"), [
    ("scrbench.datasets", ("scrbench.methods", "scrbench.benchmark")),
    ("scrbench.methods", ("scrbench.benchmark",)),
    ("scrbench.benchmark.scoring", ("scrbench.methods",)),
])
def test_data_flows_one_way(layer, forbidden):
    bad = [f"{m} imports {d}" for m, deps in GRAPH.items() if m == layer or m.startswith(layer + ".")
           for d in deps if any(d == f or d.startswith(f + ".") for f in forbidden)]
    assert not bad, "\n".join(sorted(bad))


def _in(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def _floor(module: str) -> int | None:
    return next((i for i, floor in enumerate(FLOORS) if _in(module, floor)), None)


def test_the_floors_are_found():
    for floor in FLOORS:
        assert floor in MODULES and any(_in(m, floor) and m != floor for m in MODULES), floor


def test_floors_import_downwards_only():
    bad = [f"{m} imports {d} (a higher floor)" for m, deps in GRAPH.items() if _floor(m) is not None
           for d in deps if _floor(d) is not None and _floor(d) > _floor(m)]
    assert not bad, "\n".join(sorted(bad))


def test_nothing_below_the_commands_imports_them():
    bad = [f"{m} imports {d}" for m, deps in GRAPH.items() if not any(_in(m, top) for top in TOP)
           for d in deps if any(_in(d, top) for top in TOP)]
    assert not bad, "\n".join(sorted(bad))


def test_the_graph_sees_the_string_loaded_commands():
    """Every entry of the lazy command table names a module of the tree, and the graph has the edge."""
    for name, (target, _) in COMMANDS.items():
        assert _command_module(target) in MODULES, f"{name}: {target} names no module of benchmark/commands"
        assert _command_module(target) in GRAPH["scrbench.benchmark.cli"], name


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_each_string_loaded_command_imports(name):
    """The string resolves: its module imports and its attribute is the click command of that name."""
    module, _, attr = COMMANDS[name][0].partition(":")
    command = getattr(importlib.import_module(f"scrbench.benchmark.commands.{module}"), attr)
    assert isinstance(command, click.Command), name
    assert command.name == name, f"{name} loads the command {command.name!r}"


def _is_own_submodule(module: str, dep: str) -> bool:
    return MODULES[module].name == "__init__.py" and dep.startswith(module + ".")


def _cycles(graph: dict[str, set[str]]) -> list[str]:
    """Every cycle a depth-first walk of ``graph`` meets, as ``a -> b -> a``."""
    cycles, state, stack = [], dict.fromkeys(graph, 0), []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(graph[node]):
            if state[dep] == 1:
                cycles.append(" -> ".join([*stack[stack.index(dep):], dep]))
            elif state[dep] == 0:
                visit(dep)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if state[node] == 0:
            visit(node)
    return cycles


def test_no_import_cycles():
    graph = {m: {d for d in deps if not _is_own_submodule(m, d)} for m, deps in GRAPH.items()}
    cycles = _cycles(graph)
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


def _top_level_imports(module: str, path: Path) -> set[str]:
    """Modules of the tree that importing ``module`` runs: the imports at its top (not inside functions
    nor under ``TYPE_CHECKING``), each with the packages above it, whose ``__init__`` runs first."""
    is_package = path.name == "__init__.py"
    out: set[str] = set()

    def walk(body: list[ast.stmt]) -> None:
        for node in body:
            if isinstance(node, ast.If):
                if not (isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"):
                    walk(node.body)
                    walk(node.orelse)
            elif isinstance(node, ast.Try):
                walk(node.body)
                for handler in node.handlers:
                    walk(handler.body)
            elif isinstance(node, (ast.Import, ast.ImportFrom)):
                out.update(_imported_names(node, module, is_package))

    walk(ast.parse(path.read_text(), str(path)).body)
    own = {module.rsplit(".", i)[0] for i in range(1, module.count(".") + 1)}
    found = set()
    for name in map(_tree_module, out):
        while name:
            if name != module and name not in own:
                found.add(name)
            name = name.rpartition(".")[0]
    return found


def test_no_cycles_when_modules_load():
    """Importing a module runs its top-level imports, and importing ``a.b.c`` from outside ``a.b`` runs
    ``a/b/__init__`` first: no chain of these may come back to where it started (it would meet a
    partly initialised module; an import inside a function is how such a chain is cut)."""
    graph = {m: _top_level_imports(m, p) for m, p in MODULES.items()}
    cycles = _cycles(graph)
    assert not cycles, "cycles at load time:\n" + "\n".join(cycles)


def test_the_house_map_names_every_folder_and_floor():
    """docs/README.md's map of the house lists every package folder of benchmark/ and the layers, and
    every folder it names exists (a moved folder makes the map wrong, and this test says so)."""
    text = (REPO / "docs" / "README.md").read_text()
    house = text.split("## The house", 1)[1]
    named = {m.rstrip("/") for m in re.findall(r"`((?:src/scrbench|benchmark|methods|datasets|results|tests)[\w/]*/)`",
                                                  house)}
    packages = {f"benchmark/{p.name}" for p in (REPO / "benchmark").iterdir() if (p / "__init__.py").is_file()}
    assert packages | {"src/scrbench", "datasets", "methods", "results/reference"} <= named, sorted(packages - named)
    assert all((REPO / folder).is_dir() for folder in named), sorted(f for f in named if not (REPO / f).is_dir())
    for floor in FLOORS:
        assert floor.rsplit(".", 1)[1] in house.split("```")[1], f"the import diagram lacks {floor}"


def test_the_layers_are_reachable_as_files_under_src():
    """A static reader (mypy, an editor) finds every ``scrbench.*`` module as a file under src/: the
    layers are links there (docs/README.md, "Why links")."""
    for link, target in {"benchmark": "benchmark", "methods": "methods", "datasets": "datasets",
                         "reference": "results/reference"}.items():
        path = REPO / "src" / "scrbench" / link
        assert path.is_symlink() and path.resolve() == (REPO / target).resolve(), path
    for module, path in MODULES.items():
        under_src = REPO / "src" / Path(*module.split(".")) / ("__init__.py" if path.name == "__init__.py" else "")
        if path.name != "__init__.py":
            under_src = under_src.with_suffix(".py")
        assert under_src.resolve() == path.resolve(), module
