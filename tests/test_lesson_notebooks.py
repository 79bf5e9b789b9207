"""Every lesson becomes a page: each lessons/NN_*.py is read as a notebook with a heading for every
``lesson.cell`` (no kernel, a fraction of a second each), and the fastest lessons (05, whose last heading is
an f-string the kernel evaluates, and 06) are built to HTML end to end.

Lesson 03's page is checked in detail in test_lesson_pages.py; the two files are separate so that
``pytest -n auto --dist loadfile`` can give them to two workers.  On a machine without the docs extra (the GPU
machines) these tests are skipped, not failed."""

import ast
import importlib.util
import html
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import subprocess_env
from lessons import build

DOCS_EXTRA = "the lesson pages need the docs extra (pip install -e '.[docs]')"
# each test skips, saying which module is missing (a skip at collection would give its reason to no test)
_MISSING = next((m for m in ("jupytext", "nbformat", "nbclient", "nbconvert", "ipykernel")
                 if importlib.util.find_spec(m) is None), None)
pytestmark = pytest.mark.skipif(_MISSING is not None, reason=f"{DOCS_EXTRA}: {_MISSING} is not installed")
if _MISSING is None:
    import jupytext

ROOT = Path(__file__).resolve().parents[1]
LESSONS = build.lesson_files()
# measured in the simulator on 2 cores: `python -m lessons.build --only 05 06` (two kernel starts, both lessons, the
# HTML) took 6 s (5 s of CPU), 11 s while other jobs shared the cores, 19 s inside a suite on a machine at load 8;
# the timeout is ten times the first
BUILD_05_06_S = 6


def cell_calls(tree: ast.AST) -> list[ast.Call]:
    """Every ``lesson.cell(...)`` call in the parsed source, in order."""
    return sorted((node for node in ast.walk(tree) if isinstance(node, ast.Call)
                   and isinstance(node.func, ast.Attribute) and node.func.attr == "cell"
                   and isinstance(node.func.value, ast.Name) and node.func.value.id == "lesson"),
                  key=lambda c: (c.lineno, c.col_offset))


def literal_or_none(node):
    try:
        return ast.literal_eval(node)
    except ValueError:
        return None


def test_there_are_fourteen_lessons():
    assert [p.stem[:2] for p in LESSONS] == [f"{k:02d}" for k in range(1, 15)]


@pytest.mark.parametrize("path", LESSONS, ids=[p.stem for p in LESSONS])
def test_every_lesson_reads_as_a_notebook_with_its_headings(path, tmp_path):
    nb, doc = build.lesson_notebook(path, tmp_path)  # raises LessonError, naming file and line, if it cannot
    assert doc.startswith(f"Lesson {int(path.stem[:2])}:"), "the docstring is the page's opening text"
    assert nb.cells[0].metadata["tags"] == [build.SETUP_TAG]
    cells = nb.cells[1:]
    assert cells[0].cell_type == "markdown" and cells[0].source.startswith("# Lesson ")

    # the headings the build made: Markdown, or a cell that evaluates one in the kernel
    headings = [c for c in cells if build.HEADING_TAG in c.metadata.get("tags", [])]
    # what the lesson asks for: every lesson.cell call in the file, each the first statement of its cell
    calls = cell_calls(ast.parse(path.read_text(encoding="utf-8")))
    opening = []
    for cell in jupytext.read(path).cells:
        if cell.cell_type != "code":
            continue
        tree = ast.parse(cell.source)
        found = cell_calls(tree)
        first = tree.body[0] if tree.body else None
        assert all(c is (first.value if isinstance(first, ast.Expr) else None) for c in found), (
            f"{path.name}: a lesson.cell call that does not open its cell would have no heading on the page")
        opening += found
    assert len(calls) >= 2 and len(opening) == len(calls) == len(headings), (
        f"{path.name}: {len(calls)} lesson.cell calls, {len(opening)} opening a cell, {len(headings)} headings")

    for call, heading in zip(opening, headings):
        title, point = (literal_or_none(a) for a in call.args)
        if isinstance(title, str) and isinstance(point, str):
            assert heading.cell_type == "markdown" and heading.source == f"## {title}\n\n{point}"
        else:  # evaluated in the kernel: the cell is code, it compiles, and it is replaced after the run
            assert heading.cell_type == "code" and "lesson.cell" not in heading.source
            compile(heading.source, path.name, "exec")
    # no cell left that would show the call as code (or print nothing, as the call does in a kernel)
    code = [c.source for c in cells if c.cell_type == "code" and build.HEADING_TAG not in c.metadata.get("tags", [])]
    assert not any("lesson.cell(" in s for s in code)
    for source in code:
        compile(source, path.name, "exec")


def page_text(path: Path) -> str:
    return html.unescape(re.sub(r"<[^>]+>", "", path.read_text(encoding="utf-8")))


def test_the_fastest_lessons_build_to_pages(tmp_path):
    env = subprocess_env()
    proc = subprocess.run([sys.executable, "-m", "lessons.build", "--out", str(tmp_path), "--only", "05", "06"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=10 * BUILD_05_06_S,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "FAILED" not in proc.stdout + proc.stderr

    from kernels.scan import LOOKBACK

    raw = (tmp_path / "05_scan.html").read_text(encoding="utf-8")
    text = page_text(tmp_path / "05_scan.html")
    headings = [html.unescape(re.sub(r"<[^>]+>|¶", "", h)).strip() for h in re.findall(r"<h2[^>]*>(.*?)</h2>", raw)]
    assert headings == ["Counts to offsets", "The relation table: slot -> (owner i, rank B)",
                        "Several levels: more elements than one block holds",
                        "One pass, looking back one predecessor or a window at a time"]
    # the f-string point, evaluated in the lesson's kernel; the cell that did it is not on the page
    assert f"v2 reads one predecessor a round trip, v3 a window of {LOOKBACK};" in text
    assert "IPython.display" not in text and "lesson.cell(" not in text
    assert "check passed: single-pass scan v3" in text and "CHECK FAILED" not in text
    # the cells are numbered as the reader sees them: 1, 2, ... with no gap for the hidden cells
    prompts = re.findall(r"InputPrompt[^>]*>In(?:&nbsp;|\s)\[(\d+)\]:", raw)
    assert prompts == [str(k) for k in range(1, len(prompts) + 1)] and len(prompts) >= 4, prompts

    text = page_text(tmp_path / "06_emit_paper.html")
    assert "Slots to pairs" in text and "check passed" in text and "lesson.cell(" not in text

    index = (tmp_path / "index.html").read_text(encoding="utf-8")
    assert 'href="05_scan.html"' in index and 'href="06_emit_paper.html"' in index and "FAILED" not in index
