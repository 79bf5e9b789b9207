"""Render every lesson as a page: its prose, each cell's code, printed output and figures, in one HTML file.

    python -m lessons.build                 # every lessons/NN_*.py into build/lessons/ (untracked)
    python -m lessons.build --out DIR       # somewhere else
    python -m lessons.build --only 03 05    # some lessons (by number or file stem)

Each lesson script (jupytext's "percent" format: ``# %%`` code cells, ``# %% [markdown]`` prose) is
read as a notebook by jupytext, executed cell by cell in a fresh Jupyter kernel by nbclient (a fresh
process per lesson, because Numba picks the GPU or the CUDA simulator once per process), and written
as HTML by nbconvert, figures embedded, with an ``index.html`` that lists the lessons.

What the build changes on the way, and why:

* the module docstring (title and "what you will learn") becomes the page's opening text;
* a ``lesson.cell(title, point)`` call at the top of a code cell becomes that cell's heading and
  point (in a terminal the same call prints them; in the kernel it prints nothing).  Literal strings
  become the heading as they stand; any other expression (an f-string naming a constant, say) is
  evaluated in the kernel, in a cell of its own just before the code, and its value becomes the heading;
* a hidden first cell gives the lesson the ``sys.argv`` it would have from the command line (the
  kernel's own argv is the kernel's), the folder its ``from _common import`` needs, its ``__doc__``,
  and ``--out`` pointing at a folder beside the page.

A lesson that cannot be built (a ``lesson.cell`` call the build cannot turn into a heading, a cell that
raises, a cell past ``--cell-timeout``, a kernel that dies) is reported by its file and line, marked
FAILED in the index, and the build goes on to the next lesson and exits 1: no lesson is skipped silently.

On a machine without a CUDA GPU the kernels run in the CUDA simulator (set for the kernel's process
here, before anything imports Numba); with one they run on it, at the lessons' GPU sizes.
"""

from __future__ import annotations

import argparse
import ast
import html
import os
import re
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LESSONS_DIR = ROOT / "lessons"
DEFAULT_OUT = ROOT / "build" / "lessons"
SETUP_TAG = "lessons-build-setup"
HEADING_TAG = "lessons-build-heading"  # a cell's heading (Markdown, or code that evaluates it in the kernel)
HEADING_FORMAT = "## {}\n\n{}"  # a cell's heading and its point, as Markdown
ANSI_COLOUR = re.compile(r"\x1b\[[0-9;]*m")
LINE_KEY = "lessons_build_line"  # a code cell's first line in the lesson's file


def lesson_files() -> list[Path]:
    return sorted(LESSONS_DIR.glob("[0-9][0-9]_*.py"))


def _docstring_only(source: str) -> str | None:
    """The string if ``source`` is nothing but a docstring, else None."""
    try:
        body = ast.parse(source).body
    except SyntaxError:
        return None
    if len(body) == 1 and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
            and isinstance(body[0].value.value, str):
        return body[0].value.value
    return None


class LessonError(Exception):
    """A lesson the build cannot turn into a page; the message names its file and line."""


def _is_cell_call(node) -> bool:
    return (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "cell"
            and isinstance(node.func.value, ast.Name) and node.func.value.id == "lesson")


def _heading_args(call: ast.Call) -> tuple[ast.expr, ast.expr] | None:
    """The (title, point) expressions of ``lesson.cell(title, point)``, positional or by keyword; None if the
    call has any other shape."""
    if any(isinstance(a, ast.Starred) for a in call.args) or any(k.arg is None for k in call.keywords):
        return None
    named = dict(zip(("title", "point"), call.args))
    if len(call.args) > 2:
        return None
    for k in call.keywords:
        if k.arg in named or k.arg not in ("title", "point"):
            return None
        named[k.arg] = k.value
    if set(named) != {"title", "point"}:
        return None
    return named["title"], named["point"]


def _cell_heading(source: str, where: str = "the cell", first_line: int = 1):
    """``(title, point, rest, expr)`` if the cell opens with ``lesson.cell(title, point)``, else None.

    ``rest`` is the cell's source without the call.  When both arguments are literal strings they are
    ``title`` and ``point``, and ``expr`` is None; otherwise ``title`` and ``point`` are None and ``expr`` is
    the source of a tuple ``(title, point)`` for the kernel to evaluate where the call stood.  ``where`` (the
    lesson's file) and ``first_line`` (the cell's first line in it) place a ``LessonError``, raised for a
    ``lesson.cell`` call that is not its cell's first statement or that lacks a title or a point: the page
    would lose that heading.
    """
    try:
        tree = ast.parse(source)
    except SyntaxError:
        return None  # the kernel reports it, with its line, when the cell runs
    body = tree.body
    first = body[0] if body else None
    leading = first.value if isinstance(first, ast.Expr) and _is_cell_call(first.value) else None
    for node in ast.walk(tree):
        if _is_cell_call(node) and node is not leading:
            raise LessonError(f"{where}:{first_line + node.lineno - 1}: lesson.cell(...) is not the first "
                              "statement of its cell, so the page would lose its heading; start a new "
                              "'# %%' cell with it")
    if leading is None:
        return None
    line = first_line + first.lineno - 1
    args = _heading_args(leading)
    if args is None:
        raise LessonError(f"{where}:{line}: lesson.cell(...) must be given a title and a point, got "
                          f"{ast.get_source_segment(source, leading) or ast.unparse(leading)}")
    lines = source.splitlines()
    rest = "\n".join(lines[:first.lineno - 1] + lines[first.end_lineno:]).strip("\n")
    try:
        title, point = (ast.literal_eval(a) for a in args)
    except (ValueError, TypeError):  # not literals (an f-string, a name): the kernel evaluates them where the call stood
        expr = "(" + ", ".join(ast.get_source_segment(source, a) or ast.unparse(a) for a in args) + ")"
        return None, None, rest, expr
    if not (isinstance(title, str) and isinstance(point, str)):
        raise LessonError(f"{where}:{line}: lesson.cell(...) needs strings, got {title!r}, {point!r}")
    return title, point, rest, None


def _heading_markdown(title: str, point: str) -> str:
    return HEADING_FORMAT.format(title, point)


def _heading_code(expr: str) -> str:
    """A cell that evaluates ``(title, point)`` in the kernel and displays the heading as Markdown; after the
    run the build replaces the cell by that Markdown, so the page shows a heading, not this code."""
    return ("__import__('IPython.display', fromlist=['display']).display("
            f"{{'text/markdown': {HEADING_FORMAT!r}.format(*{expr})}}, raw=True)")


def _code_cell_lines(path: Path, cells) -> list[int | None]:
    """Each cell's first line in the lesson's file (code cells; None for Markdown), for error messages."""
    text = path.read_text(encoding="utf-8")
    offsets, cursor = [], 0
    for cell in cells:
        first = next((ln for ln in cell.source.splitlines() if ln.strip()), None)
        if cell.cell_type != "code" or first is None or (at := text.find(first, cursor)) < 0:
            offsets.append(None)
            continue
        offsets.append(text.count("\n", 0, at) + 1)
        cursor = at + len(first)
    return offsets


def _markdown_from_docstring(doc: str) -> str:
    title, _, rest = doc.strip().partition("\n")
    return f"# {title}\n\n{rest.strip()}\n"


def lesson_notebook(path: Path, figures: Path):
    """The lesson as a notebook ready to execute: docstring as prose, cell() calls as headings, a setup cell.

    Raises ``LessonError`` (naming the file and line) for a ``lesson.cell`` call that cannot become a heading.
    Each code cell keeps its first line in the file as ``metadata[LINE_KEY]``, for the build's error messages.
    """
    import jupytext
    import nbformat

    nb = jupytext.read(path)
    where = str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)
    cells = []
    doc = ""
    for index, (cell, line) in enumerate(zip(nb.cells, _code_cell_lines(path, nb.cells))):
        cell.metadata.pop("title", None)
        if cell.cell_type != "code":
            cells.append(cell)
            continue
        if index == 0 and (found := _docstring_only(cell.source)) is not None:
            doc = found
            cells.append(nbformat.v4.new_markdown_cell(_markdown_from_docstring(doc)))
            continue
        if line is not None:
            cell.metadata[LINE_KEY] = line
        heading = _cell_heading(cell.source, where, line or 1)
        if heading is not None:
            title, point, rest, expr = heading
            if expr is None:
                shown = nbformat.v4.new_markdown_cell(_heading_markdown(title, point))
            else:
                shown = nbformat.v4.new_code_cell(_heading_code(expr))
                if line is not None:
                    shown.metadata[LINE_KEY] = line
            shown.metadata["tags"] = [HEADING_TAG]
            cells.append(shown)
            cell.source = rest
            if not rest.strip():
                continue
        cells.append(cell)
    setup = "\n".join([
        "import sys",
        f"sys.argv = [{str(path)!r}, '--no-pause', '--out', {str(figures)!r}]",
        f"sys.path.insert(0, {str(LESSONS_DIR)!r})",
        f"__file__ = {str(path)!r}",
        f"__doc__ = {doc!r}",
    ])
    setup_cell = nbformat.v4.new_code_cell(setup)
    setup_cell.metadata["tags"] = [SETUP_TAG]
    nb.cells = [setup_cell] + cells
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    return nb, doc


def _resolve_headings(nb) -> None:
    """Replace each evaluated heading cell by the Markdown it displayed (one that raised stays, error shown)."""
    import nbformat

    for k, cell in enumerate(nb.cells):
        if cell.cell_type != "code" or HEADING_TAG not in cell.metadata.get("tags", []):
            continue
        shown = [o["data"]["text/markdown"] for o in cell.get("outputs", [])
                 if o.get("output_type") == "display_data" and "text/markdown" in o.get("data", {})]
        if shown:
            nb.cells[k] = nbformat.v4.new_markdown_cell(shown[0], metadata={"tags": [HEADING_TAG]})


def _cell_place(where: str, cell) -> str:
    """``file:line`` of a code cell (its first line in the lesson), or the file alone if unknown."""
    line = cell.metadata.get(LINE_KEY) if cell is not None else None
    return f"{where}:{line}" if line else where


def render(path: Path, out: Path, cell_timeout: int) -> dict:
    """Execute one lesson in a fresh kernel and write ``<stem>.html`` (and the executed ``.ipynb``).

    Never raises for the lesson's own faults: the returned ``error`` names the file and line and says what
    went wrong (None when the page built), and ``seconds`` is the whole build of the page (notebook, kernel
    start, every cell, HTML export)."""
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError, CellTimeoutError, DeadKernelError
    from nbconvert import HTMLExporter

    start = time.perf_counter()
    where = str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)
    page = {"stem": path.stem, "title": path.stem, "learn": [], "error": None}
    figures = out / "figures" / path.stem
    figures.mkdir(parents=True, exist_ok=True)
    try:
        nb, doc = lesson_notebook(path, figures)
    except Exception as exc:  # noqa: BLE001  (LessonError, or jupytext unable to read the file)
        for stale in (out / f"{path.stem}.html", out / f"{path.stem}.ipynb"):  # the index must not link an old page
            stale.unlink(missing_ok=True)
        error = str(exc) if isinstance(exc, LessonError) else f"{where}: {type(exc).__name__}: {exc}"
        return dict(page, error=error, seconds=time.perf_counter() - start)
    page.update(title=doc.strip().splitlines()[0] if doc.strip() else path.stem, learn=_what_you_learn(doc))
    client = NotebookClient(nb, timeout=cell_timeout, kernel_name="python3",
                            extra_arguments=["--IPKernelApp.log_level=ERROR"],  # no TCP warning per lesson
                            resources={"metadata": {"path": str(ROOT)}})
    running = {"cell": None}  # the cell the kernel is on, to name it when the run stops there

    def on_cell_start(cell, cell_index, **_):
        running["cell"] = cell

    client.on_cell_start = on_cell_start
    error = None
    try:
        client.execute()
    except CellTimeoutError:
        error = f"{_cell_place(where, running['cell'])}: the cell ran past --cell-timeout {cell_timeout} s"
    except CellExecutionError as exc:
        message = ANSI_COLOUR.sub("", str(exc)).strip()  # the kernel colours its traceback; not in the index
        last = message.splitlines()[-1] if message else repr(exc)
        error = f"{_cell_place(where, running['cell'])}: {last}"
    except DeadKernelError as exc:
        error = f"{_cell_place(where, running['cell'])}: the kernel died ({exc})"
    except Exception as exc:  # noqa: BLE001  (the kernel would not start, say): this lesson fails, the build goes on
        error = f"{where}: {type(exc).__name__}: {exc}"
    _resolve_headings(nb)
    nb.cells = [c for c in nb.cells if SETUP_TAG not in c.metadata.get("tags", [])]
    shown = 0
    for cell in nb.cells:  # number the cells as the reader sees them, without the hidden ones
        cell.metadata.pop(LINE_KEY, None)
        if cell.cell_type == "code" and cell.get("execution_count"):
            shown += 1
            cell.execution_count = shown
            for output in cell.get("outputs", []):
                if output.get("output_type") == "execute_result":
                    output["execution_count"] = shown
    nbformat.write(nb, out / f"{path.stem}.ipynb")
    try:
        body, _ = HTMLExporter(template_name="lab").from_notebook_node(nb, resources={"metadata": {"name": path.stem}})
        (out / f"{path.stem}.html").write_text(body, encoding="utf-8")
    except Exception as exc:  # noqa: BLE001
        error = error or f"{where}: the HTML export failed: {type(exc).__name__}: {exc}"
    return dict(page, error=error, seconds=time.perf_counter() - start)


def _what_you_learn(doc: str) -> list[str]:
    """The bullet points under "What you will learn", joined line by line."""
    items: list[str] = []
    for line in doc.splitlines():
        s = line.strip()
        if s.startswith("* "):
            items.append(s[2:])
        elif items and s and line.startswith("  "):
            items[-1] += " " + s
    return items


def write_index(out: Path, pages: list[dict], device: str):
    rows = []
    for p in pages:
        if p["error"]:
            status = f"<b>FAILED</b>: {html.escape(p['error'])}"
        else:
            status = "(an earlier build)" if p["seconds"] != p["seconds"] else f"{p['seconds']:.0f} s"
        learn = "".join(f"<li>{html.escape(item)}</li>" for item in p["learn"])
        title = html.escape(p["title"])
        if (out / f"{p['stem']}.html").exists():  # a lesson that failed before it ran has no page to link
            title = f'<a href="{p["stem"]}.html">{title}</a>'
        rows.append(f"<tr><td>{title}<ul>{learn}</ul></td><td>{status}</td></tr>")
    (out / "index.html").write_text(f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>Particle self-collision: the lessons</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:2em auto}}td{{vertical-align:top;padding:.4em}}
li{{font-size:90%}}</style></head><body>
<h1>Particle-based cloth self-collision on the GPU (Ji &amp; Liu 2011): the lessons</h1>
<p>Each page is a lesson run from top to bottom: its prose, each cell's code, what the cell printed and the
figures it drew. Built on: {html.escape(device)}. Rebuild with <code>python -m lessons.build</code>.</p>
<table><tr><th>lesson</th><th>build time</th></tr>
{''.join(rows)}
</table>
<h2>Then write the kernels yourself</h2>
<p><code>python -m lessons.puzzles</code> lists and checks the collision puzzles (<code>lessons/puzzles/</code>):
fill in each kernel's body, and the checker compares it with its numpy spec on a small visible case and on
fresh random sizes, and prints each thread's memory reads and writes.</p>
</body></html>
""", encoding="utf-8")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lessons.build",  # not "build.py", argparse's guess under -m
                                 description="Render every lesson (lessons/NN_*.py) as an HTML page with its "
                                             "prose, code, printed output and figures, plus an index.")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT,
                    help=f"folder for the pages (default {DEFAULT_OUT.relative_to(ROOT)}/, which git ignores)")
    ap.add_argument("--only", nargs="+", metavar="LESSON",
                    help="lessons to build, by number (03) or file stem (03_unbalanced_count); default all")
    ap.add_argument("--cell-timeout", type=int, default=1800,
                    help="seconds one cell may run before the build gives up on that lesson (default 1800)")
    args = ap.parse_args(argv)
    files = lesson_files()
    if args.only:
        wanted = set(args.only)
        unknown = wanted - {p.stem for p in files} - {p.stem[:2] for p in files}
        if unknown:
            ap.error(f"--only: no lesson {', '.join(sorted(unknown))} (have {', '.join(p.stem[:2] for p in files)})")
        files = [p for p in files if p.stem in wanted or p.stem[:2] in wanted]
    if args.cell_timeout < 1:
        ap.error(f"--cell-timeout must be at least 1 second, got {args.cell_timeout}")
    if args.out.exists() and not args.out.is_dir():
        ap.error(f"--out {args.out} is a file, not a folder")
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        ap.error(f"--out {args.out}: cannot create the folder ({exc.strerror})")
    try:
        import jupytext  # noqa: F401
        import nbclient  # noqa: F401
        import nbconvert  # noqa: F401
        import ipykernel  # noqa: F401  (the kernel each lesson runs in)
    except ImportError as exc:
        ap.error(f"the page build needs the docs extra ({exc.name} is missing): pip install -e '.[docs]'")

    sys.path.insert(0, str(ROOT))
    from kernels import backend  # decides GPU or simulator, and sets NUMBA_ENABLE_CUDASIM for the kernels

    device = backend.backend_description()
    print(device)
    if backend.IS_SIMULATOR:
        os.environ["NUMBA_ENABLE_CUDASIM"] = "1"  # inherited by every lesson's kernel process
    pages = []
    total = time.perf_counter()
    for k, path in enumerate(files, 1):
        print(f"[{k}/{len(files)}] {path.stem} ...", end=" ", flush=True)
        page = render(path, args.out, args.cell_timeout)
        pages.append(page)
        print(f"{page['seconds']:.1f} s" + (f"  FAILED: {page['error']}" if page["error"] else ""), flush=True)
    if args.only and (args.out / "index.html").exists():
        pages = _merge_with_existing(args.out, pages)
    write_index(args.out, pages, device)
    failed = [p for p in pages if p["error"]]
    print(f"{len(files)} page(s) in {time.perf_counter() - total:.0f} s: {args.out / 'index.html'}"
          + (f"; FAILED: {', '.join(p['stem'] for p in failed)}" if failed else ""))
    for p in failed:  # again at the end, where a long build's reader looks, and on stderr
        print(f"FAILED {p['stem']}: {p['error']}", file=sys.stderr)
    return 1 if failed else 0


def _merge_with_existing(out: Path, pages: list[dict]) -> list[dict]:
    """A partial build keeps the other lessons' rows in the index when their pages are there."""
    built = {p["stem"]: p for p in pages}
    merged = []
    for path in lesson_files():
        if path.stem in built:
            merged.append(built[path.stem])
        elif (out / f"{path.stem}.html").exists():
            nb_doc = _docstring_only(path.read_text(encoding="utf-8").split("# %%")[0]) or path.stem
            merged.append({"stem": path.stem, "title": nb_doc.strip().splitlines()[0],
                           "learn": _what_you_learn(nb_doc), "seconds": float("nan"), "error": None})
    return merged


if __name__ == "__main__":
    sys.exit(main())
