"""The project's structure, read from its source (nothing is imported): one package per concern, arrows one way.

The floors, bottom up (a module may import its own floor and those below, never above):

    kernels          the device code: detection kernels, the method registry, the cloth's kernels
    validation       references, ground truth, checks, frames, grids, the shared command-line checks
    validation.sim   the cloth a user steps (model, state, driver, scenes, float64 twin)
    validation.bench the benchmark, peers, profiling, compile and PTX checks, GPU run scripts
    validation.report the validation report
    lessons          the lessons and puzzles, which read everything above

and, across all of it: no import cycle between modules (imports inside functions count: they are imports
too), no private name (a leading underscore) of one package used by another, no source file over 700
lines, and every package listed in ``pyproject.toml``.
"""

from __future__ import annotations

import ast
import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("kernels", "validation", "lessons")
FLOORS = ("kernels", "validation", "validation.sim", "validation.bench", "validation.report", "lessons")
MAX_LINES = 700


def source_files() -> list[Path]:
    return sorted(p for top in PACKAGES for p in (ROOT / top).rglob("*.py") if "__pycache__" not in p.parts)


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def package_of(module: str, path: Path | None = None) -> str:
    """The package a module belongs to: its folder (``lessons`` as one package: its helper modules are the lessons'
    own)."""
    if module.startswith("lessons"):
        return "lessons"
    if path is not None and path.name == "__init__.py":
        return module
    return module.rpartition(".")[0] or module


def floor_of(module: str) -> int:
    return max(i for i, f in enumerate(FLOORS) if module == f or module.startswith(f + "."))


class Imports(ast.NodeVisitor):
    """Every import of a module, wherever it stands: (module imported, names taken from it, line)."""

    def __init__(self, module: str, is_package: bool):
        self.module, self.is_package, self.found = module, is_package, []

    def resolve(self, node: ast.ImportFrom) -> str:
        if not node.level:
            return node.module or ""
        base = self.module.split(".") if self.is_package else self.module.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        return ".".join(base + ([node.module] if node.module else []))

    def visit_Import(self, node):
        for a in node.names:
            self.found.append((a.name, [], node.lineno))

    def visit_ImportFrom(self, node):
        self.found.append((self.resolve(node), [a.name for a in node.names], node.lineno))


def project_module(name: str, known: set[str]) -> str | None:
    """The longest project module that ``name`` names (or lies inside), or None for a third-party import."""
    while name:
        if name in known:
            return name
        name = name.rpartition(".")[0]
    return None


def read_tree():
    files = source_files()
    modules = {module_name(p): p for p in files}
    known = set(modules)
    trees = {m: ast.parse(p.read_text(), str(p)) for m, p in modules.items()}
    edges = {}  # module -> [(imported project module, names, line)]
    for m, tree in trees.items():
        v = Imports(m, modules[m].name == "__init__.py")
        v.visit(tree)
        out = []
        for target, names, line in v.found:
            for name in (names or [None]):
                # ``from pkg import mod`` imports the module pkg.mod
                full = f"{target}.{name}" if name and f"{target}.{name}" in known else target
                hit = project_module(full, known)
                if hit is not None and hit != m:
                    out.append((hit, name, line))
        edges[m] = out
    return modules, trees, edges


MODULES, TREES, EDGES = read_tree()


def test_the_floors_are_as_documented():
    assert set(FLOORS[1:-1]) <= set(MODULES), "a floor named in this file is not a package"
    for f in FLOORS:
        assert (ROOT / f.replace(".", "/") / "__init__.py").exists(), f


def test_no_arrow_runs_back_up():
    upward = [f"{m}:{line} imports {t} (floor {FLOORS[floor_of(t)]} above {FLOORS[floor_of(m)]})"
              for m, out in EDGES.items() for t, _, line in out if floor_of(t) > floor_of(m)]
    assert not upward, "\n".join(upward)


def find_cycles(edges) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan's), each a circle of imports."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in {t for t, _, _ in edges.get(v, [])}:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def package_edges():
    """Imports with a package's ``__init__`` set aside: a package importing its own modules to re-export them, and
    those modules importing their siblings through the package, is one module in two files, not a circle."""
    return {m: [(t, n, line) for t, n, line in out if not (MODULES[t].name == "__init__.py" and m.startswith(t + "."))
                and not (MODULES[m].name == "__init__.py" and t.startswith(m + "."))]
            for m, out in EDGES.items()}


def test_no_import_cycle():
    cycles = find_cycles(package_edges())
    assert not cycles, "import cycles (imports inside functions included):\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_the_cycle_finder_finds_a_planted_cycle():
    edges = {"a": [("b", None, 1)], "b": [("c", None, 1)], "c": [("a", None, 1)], "d": [("a", None, 1)]}
    assert find_cycles(edges) == [["a", "b", "c"]]
    assert find_cycles({"a": [("b", None, 1)], "b": []}) == []


def private(name: str | None) -> bool:
    return bool(name) and name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_definitions(trees, modules) -> dict[str, set[str]]:
    """Per package, the private names its modules define: functions, classes, module globals and attributes
    set on ``self``."""
    found = {}
    for m, tree in trees.items():
        names = found.setdefault(package_of(m, modules[m]), set())
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and private(node.name):
                names.add(node.name)
            elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store) and private(node.attr) \
                    and isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"):
                names.add(node.attr)
            elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store) and private(node.id):
                names.add(node.id)
    return found


def private_crossings(trees=TREES, modules=MODULES, edges=EDGES, extra=None) -> list[str]:
    """Each use, in one package, of a private name of another: imported (``from m import _x``, a private module),
    or read as an attribute (``obj._x``, ``module._x``) where only another package defines it.  ``extra``: more
    private names by package, for the planted test."""
    defined = private_definitions(trees, modules)
    for pkg, names in (extra or {}).items():
        defined[pkg] = defined.get(pkg, set()) | names
    bad = []
    for m, out in edges.items():
        here = package_of(m, modules[m])
        for target, name, line in out:
            there = package_of(target, modules[target])
            if there == here:
                continue
            if private(name) or any(private(part) for part in target.split(".")):
                bad.append(f"{m}:{line} imports {target}{'.' + name if name else ''}")
    for m, tree in trees.items():
        here = package_of(m, modules[m])
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and private(node.attr) and node.attr not in defined.get(here, set()) \
                    and not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
                owners = sorted(p for p, names in defined.items() if node.attr in names)
                if owners:
                    bad.append(f"{m}:{node.lineno} reads .{node.attr}, private to {', '.join(owners)}")
    return bad


def test_no_private_name_crosses_a_package():
    bad = private_crossings()
    assert not bad, "make what another package needs public:\n" + "\n".join(bad)


def test_the_private_name_rule_sees_a_planted_crossing():
    """Planted: a validation module that imports a private function of kernels, and reads a private attribute
    that only kernels defines; the same lines inside kernels are its own business."""
    planted = ast.parse("from kernels.frame import _check_rows\n"
                        "def f(g):\n    return g._planted_attribute\n")
    for name, path, expected in (("validation.planted", ROOT / "validation" / "planted.py", 2),
                                 ("kernels.planted", ROOT / "kernels" / "planted.py", 0)):
        bad = [b for b in private_crossings({**TREES, name: planted}, {**MODULES, name: path},
                                            {**EDGES, name: [("kernels.frame", "_check_rows", 1)]},
                                            extra={"kernels": {"_planted_attribute"}})
               if b.startswith(name)]
        assert len(bad) == expected, bad


def test_no_source_file_over_700_lines():
    over = {str(p.relative_to(ROOT)): n for p in source_files() if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not over, f"files over {MAX_LINES} lines: {over}"


def test_every_package_is_listed_in_pyproject():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    on_disk = {module_name(p) for p in source_files() if p.name == "__init__.py" and not module_name(p).startswith("lessons")}
    assert listed == on_disk, f"listed but absent: {sorted(listed - on_disk)}; present but unlisted: {sorted(on_disk - listed)}"


@pytest.mark.parametrize("doc", ["README.md"])
def test_the_layout_table_names_files_that_exist(doc):
    paths = re.findall(r"`((?:kernels|validation|lessons)/[\w/]+\.(?:py|sh))`", (ROOT / doc).read_text())
    missing = sorted({p for p in paths if not (ROOT / p).exists()})
    assert paths and not missing, f"{doc} names files that do not exist: {missing}"
