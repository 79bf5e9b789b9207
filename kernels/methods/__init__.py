"""The registry of detection methods: every module of this package that exports ``METHOD`` is one.

Adding a method is adding one file here (see ``base.Method`` for its hooks and the facts it carries: whether
it is all-pairs, its block sizes, its debug buffers, its kernels' compile examples, its row of the tables).
``METHODS`` lists the names that work on any point cloud, ``TOPOLOGY_METHODS`` those that also need the
cloth's grid, ``GRAPH_METHODS`` those whose frame can be captured as one CUDA graph: the methods of this
package, as found at import.  ``register`` adds a method from elsewhere (a test's, a user's) to ``REGISTRY``,
which ``get``, ``detect``, ``DetectGraph``, ``kernels.detect.block_sizes``, the compile check and the benchmark
read; ``registered`` does it for a ``with`` block only.

The method tables of the README and of ``kernels.detect``'s docstring are generated from the registry
(``method_table``); ``python -m kernels.methods`` rewrites them, and a test fails while either differs.
"""

from __future__ import annotations

import contextlib
import importlib
import pkgutil
import textwrap
from pathlib import Path

from .base import Frame, Method  # noqa: F401

REGISTRY: dict[str, Method] = {}


def _sort_registry() -> None:
    ordered = sorted(REGISTRY.values(), key=lambda m: (m.order, m.name))
    REGISTRY.clear()
    REGISTRY.update((m.name, m) for m in ordered)


def block_defaults() -> dict[str, int]:
    """Every registered method's block-size keys with their defaults (``Method.block_sizes``), in one dict."""
    out: dict[str, int] = {}
    for m in REGISTRY.values():
        out.update(m.block_sizes)
    return out


def register(method: Method) -> Method:
    """Add ``method`` to ``REGISTRY``; ValueError if its name is taken or one of its block-size keys is another
    method's with a different default (``threads_per_block=None`` must mean one size a key)."""
    if not isinstance(method, Method):
        raise TypeError(f"a method is an instance of kernels.methods.Method, got {method!r}")
    if not method.name or method.name in REGISTRY:
        raise ValueError(f"method name {method.name!r} is empty or already registered")
    known = block_defaults()
    clash = {k: (v, known[k]) for k, v in method.block_sizes.items() if k in known and known[k] != v}
    if clash:
        raise ValueError(f"method {method.name!r}: block-size keys {sorted(clash)} have other defaults already "
                         f"(yours, theirs: {clash}); name a key of your own")
    REGISTRY[method.name] = method
    _sort_registry()
    return method


def unregister(name: str) -> Method:
    """Remove the method called ``name`` from ``REGISTRY`` (KeyError if there is none) and return it."""
    return REGISTRY.pop(name)


@contextlib.contextmanager
def registered(method: Method):
    """``with registered(m):`` the method is in the registry inside the block only, however the block ends."""
    register(method)
    try:
        yield method
    finally:
        unregister(method.name)


def _discover() -> None:
    for info in pkgutil.iter_modules(__path__):
        if info.name != "base" and not info.name.startswith("_"):
            method = getattr(importlib.import_module(f"{__name__}.{info.name}"), "METHOD", None)
            if isinstance(method, Method):
                register(method)


_discover()
METHODS: tuple[str, ...] = tuple(name for name, m in REGISTRY.items() if not m.needs_grid)
TOPOLOGY_METHODS: tuple[str, ...] = tuple(name for name, m in REGISTRY.items() if m.needs_grid)
GRAPH_METHODS: tuple[str, ...] = tuple(name for name, m in REGISTRY.items() if m.graphable)


def get(name) -> Method:
    """The method called ``name``, or ValueError listing the choices."""
    if not isinstance(name, str) or name not in REGISTRY:
        raise ValueError(f"method must be one of {tuple(REGISTRY)}, got {name!r}")
    return REGISTRY[name]


def compile_examples() -> dict:
    """{kernel: example arguments} of every registered method's kernels (``Method.compile_examples``); a kernel
    that several methods launch appears once, with the first method's example."""
    out: dict = {}
    for m in REGISTRY.values():
        for kernel, args in m.compile_examples().items():
            out.setdefault(kernel, args)
    return out


# ------------------------------------------------------------------ the generated method tables ----------

COLUMNS = ("method", "count pass", "emit pass", "work")
RST_WIDTHS = (None, 38, 30, 16)  # wrap widths of the columns after the name (reStructuredText)
REGENERATE = "python -m kernels.methods"
ROOT = Path(__file__).resolve().parents[2]
# where a generated table sits: (file, format, the line before it, the line after it)
TABLES = (
    ("README.md", "markdown",
     f"<!-- BEGIN method table: generated from kernels/methods by `{REGENERATE}`; do not edit by hand -->",
     "<!-- END method table -->"),
    ("kernels/detect.py", "rst",
     f".. BEGIN method table: generated from kernels/methods by ``{REGENERATE}``; do not edit by hand",
     ".. END method table"),
)


def _rows() -> list[tuple[str, str, str, str]]:
    return [(m.name, m.count_pass, m.emit_pass, m.work) for m in REGISTRY.values()]


def method_table(fmt: str = "markdown") -> str:
    """The registry's methods as a table: ``fmt`` "markdown" (the README's) or "rst" (a docstring's simple table,
    cells wrapped; the texts' `code` becomes ``code``)."""
    if fmt == "markdown":
        lines = ["| " + " | ".join(COLUMNS) + " |", "| " + " | ".join("---" for _ in COLUMNS) + " |"]
        lines += [f"| `{name}` | " + " | ".join(cells) + " |" for name, *cells in _rows()]
        return "\n".join(lines)
    if fmt != "rst":
        raise ValueError(f"fmt must be 'markdown' or 'rst', got {fmt!r}")
    rows = [(f"``{name}``", *(c.replace("`", "``") for c in cells)) for name, *cells in _rows()]
    widths = [max(len(COLUMNS[0]), *(len(r[0]) for r in rows)), *RST_WIDTHS[1:]]
    rule = "  ".join("=" * w for w in widths)

    def line(cells):
        return "  ".join(c.ljust(w) for c, w in zip(cells, widths)).rstrip()

    lines = [rule, line(COLUMNS), rule]
    for row in rows:
        wrapped = [[row[0]]] + [textwrap.wrap(c, w, break_on_hyphens=False) or [""] for c, w in
                                zip(row[1:], widths[1:])]
        for k in range(max(len(w) for w in wrapped)):
            lines.append(line([w[k] if k < len(w) else "" for w in wrapped]))
    lines.append(rule)
    return "\n".join(lines)


def _with_table(text: str, fmt: str, begin: str, end: str) -> str:
    """``text`` with the lines between ``begin`` and ``end`` replaced by the generated table."""
    lines = text.split("\n")
    if begin not in lines or end not in lines:
        raise ValueError(f"the markers of the generated method table are missing: {begin!r} ... {end!r}")
    first, last = lines.index(begin), lines.index(end)
    table = method_table(fmt).split("\n")
    block = ["", *table, ""] if fmt == "rst" else table  # a reStructuredText comment ends at a blank line
    return "\n".join(lines[:first + 1] + block + lines[last:])


def stale_tables(root: Path = ROOT) -> list[str]:
    """The files (of ``TABLES``) whose method table differs from the registry's."""
    return [path for path, fmt, begin, end in TABLES
            if (root / path).read_text() != _with_table((root / path).read_text(), fmt, begin, end)]


def write_tables(root: Path = ROOT) -> list[str]:
    """Rewrite every generated method table from the registry; returns the files that changed."""
    changed = stale_tables(root)
    for path, fmt, begin, end in TABLES:
        if path in changed:
            (root / path).write_text(_with_table((root / path).read_text(), fmt, begin, end))
    return changed
