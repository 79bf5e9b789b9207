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
* a ``lesson.cell("title", "point")`` call at the top of a code cell becomes that cell's heading and
  point (in a terminal the same call prints them; in the kernel it prints nothing);
* a hidden first cell gives the lesson the ``sys.argv`` it would have from the command line (the
  kernel's own argv is the kernel's), the folder its ``from _common import`` needs, its ``__doc__``,
  and ``--out`` pointing at a folder beside the page.

On a machine without a CUDA GPU the kernels run in the CUDA simulator (set for the kernel's process
here, before anything imports Numba); with one they run on it, at the lessons' GPU sizes.
"""

from __future__ import annotations

import argparse
import ast
import html
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LESSONS_DIR = ROOT / "lessons"
DEFAULT_OUT = ROOT / "build" / "lessons"
SETUP_TAG = "lessons-build-setup"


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


def _cell_heading(source: str) -> tuple[str, str, str] | None:
    """(title, point, the source without that call) if the cell opens with ``lesson.cell("..", "..")``."""
    try:
        body = ast.parse(source).body
    except SyntaxError:
        return None
    if not body:
        return None
    first = body[0]
    call = first.value if isinstance(first, ast.Expr) else None
    if not (isinstance(call, ast.Call) and isinstance(call.func, ast.Attribute) and call.func.attr == "cell"
            and isinstance(call.func.value, ast.Name) and call.func.value.id == "lesson"):
        return None
    title, point = (ast.literal_eval(a) for a in call.args)
    lines = source.splitlines()
    rest = "\n".join(lines[:first.lineno - 1] + lines[first.end_lineno:]).strip("\n")
    return title, point, rest


def _markdown_from_docstring(doc: str) -> str:
    title, _, rest = doc.strip().partition("\n")
    return f"# {title}\n\n{rest.strip()}\n"


def lesson_notebook(path: Path, figures: Path):
    """The lesson as a notebook ready to execute: docstring as prose, cell() calls as headings, a setup cell."""
    import jupytext
    import nbformat

    nb = jupytext.read(path)
    cells = []
    doc = ""
    for index, cell in enumerate(nb.cells):
        if cell.cell_type == "code" and index == 0 and (found := _docstring_only(cell.source)) is not None:
            doc = found
            cells.append(nbformat.v4.new_markdown_cell(_markdown_from_docstring(doc)))
            continue
        if cell.cell_type == "code" and (heading := _cell_heading(cell.source)) is not None:
            title, point, rest = heading
            cells.append(nbformat.v4.new_markdown_cell(f"## {title}\n\n{point}"))
            cell.source = rest
            if not rest.strip():
                continue
        cell.metadata.pop("title", None)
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


def render(path: Path, out: Path, cell_timeout: int) -> dict:
    """Execute one lesson in a fresh kernel and write ``<stem>.html`` (and the executed ``.ipynb``)."""
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError
    from nbconvert import HTMLExporter

    figures = out / "figures" / path.stem
    figures.mkdir(parents=True, exist_ok=True)
    nb, doc = lesson_notebook(path, figures)
    client = NotebookClient(nb, timeout=cell_timeout, kernel_name="python3",
                            extra_arguments=["--IPKernelApp.log_level=ERROR"],  # no TCP warning per lesson
                            resources={"metadata": {"path": str(ROOT)}})
    start = time.perf_counter()
    error = None
    try:
        client.execute()
    except CellExecutionError as exc:
        error = str(exc).strip().splitlines()[-1] if str(exc).strip() else repr(exc)
    seconds = time.perf_counter() - start
    nb.cells = [c for c in nb.cells if SETUP_TAG not in c.metadata.get("tags", [])]
    for cell in nb.cells:  # number the cells as the reader sees them, without the hidden setup cell
        if cell.cell_type == "code" and cell.get("execution_count"):
            cell.execution_count -= 1
    nbformat.write(nb, out / f"{path.stem}.ipynb")
    body, _ = HTMLExporter(template_name="lab").from_notebook_node(nb, resources={"metadata": {"name": path.stem}})
    (out / f"{path.stem}.html").write_text(body, encoding="utf-8")
    return {"stem": path.stem, "title": doc.strip().splitlines()[0] if doc.strip() else path.stem,
            "learn": _what_you_learn(doc), "seconds": seconds, "error": error}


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
        rows.append(f'<tr><td><a href="{p["stem"]}.html">{html.escape(p["title"])}</a><ul>{learn}</ul></td>'
                    f"<td>{status}</td></tr>")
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
    ap = argparse.ArgumentParser(description="Render every lesson (lessons/NN_*.py) as an HTML page with its "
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
    failed = [p["stem"] for p in pages if p["error"]]
    print(f"{len(files)} page(s) in {time.perf_counter() - total:.0f} s: {args.out / 'index.html'}"
          + (f"; FAILED: {', '.join(failed)}" if failed else ""))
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
