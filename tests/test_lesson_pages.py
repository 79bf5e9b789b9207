"""python -m lessons.build renders a lesson as a page: its prose, headings, code, output, figure, and the
kernel's source from kernels/ next to the numpy reference it is checked against; a lesson that cannot be built
is named, with its line, and fails the build without stopping it.  (Every lesson read as a notebook, and the
fastest built: test_lesson_notebooks.py.)  Without the docs extra (the GPU machines) the builds are skipped."""

import html
import inspect
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import subprocess_env

ROOT = Path(__file__).resolve().parents[1]

BUILD_ONE_S = 10  # measured: building lesson 03 (kernel start, the lesson, HTML export) on 2 loaded cores


def needs_docs_extra():
    for module in ("jupytext", "nbformat", "nbclient", "nbconvert", "ipykernel"):
        pytest.importorskip(module, reason=f"the lesson pages need the docs extra (pip install -e '.[docs]'): "
                                           f"{module} is not installed")


def page_text(path: Path) -> str:
    """The page as a reader sees it: tags stripped (the highlighter splits code into spans), entities decoded."""
    return html.unescape(re.sub(r"<[^>]+>", "", path.read_text(encoding="utf-8")))


def test_build_renders_a_lesson_page(tmp_path):
    needs_docs_extra()
    env = subprocess_env()
    proc = subprocess.run([sys.executable, "-m", "lessons.build", "--out", str(tmp_path), "--only", "03"], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=10 * BUILD_ONE_S, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    page = tmp_path / "03_unbalanced_count.html"
    raw = page.read_text(encoding="utf-8")
    text = page_text(page)
    # the prose: the docstring, a Markdown cell, a cell's heading and its point
    assert "Lesson 3: the unbalanced count pass" in text and "What you will learn" in text
    assert "The staircase is the problem" in text and "Napkin math" in text
    assert re.search(r"<h2[^>]*>Stage 2: the unbalanced count", raw)
    assert "Thread i walks j = i+1 .. n-1" in text
    assert "lesson.cell(" not in text  # the call became the heading; the page does not show it as code
    # the code and its printed output
    assert "count_unbalanced[blocks_for(n, TPB_COUNT), TPB_COUNT]" in text
    assert "check passed: counts equal the float64 reference" in text
    # the figure, embedded in the page and saved beside it
    assert raw.count("data:image/png;base64,") >= 1
    assert (tmp_path / "figures" / "03_unbalanced_count" / "03_unbalanced_work.png").exists()
    # the kernel from its one definition, next to the reference
    from kernels import reference
    from kernels.count import count_unbalanced

    for fn in (count_unbalanced.py_func, reference.counts):
        for line in inspect.getsource(fn).splitlines():
            assert line.strip() in text, f"{fn.__name__}: {line!r} is not on the page"
    assert "kernel-vs-reference" in raw
    # the index lists it
    index = page_text(tmp_path / "index.html")
    assert "Lesson 3: the unbalanced count pass" in index and "03_unbalanced_count.html" in (
        tmp_path / "index.html").read_text()
    # the default folder is one git ignores, so a build never dirties the checkout
    ignored = subprocess.run(["git", "check-ignore", "-q", "build/lessons/index.html"], cwd=ROOT)
    assert ignored.returncode == 0


def test_build_refuses_an_unknown_lesson(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "lessons.build", "--out", str(tmp_path), "--only", "99"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2 and "no lesson 99" in proc.stderr


@pytest.mark.parametrize("module", ["lessons.build", "lessons.puzzles"])
def test_usage_names_the_command(module):
    """--help's usage line is the command a reader types, not argparse's guess (build.py, __main__.py)."""
    proc = subprocess.run([sys.executable, "-m", module, "--help"], cwd=ROOT, capture_output=True,
                          text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0 and proc.stdout.startswith(f"usage: python -m {module} "), proc.stdout[:200]


BROKEN_LESSONS = {
    # the build cannot make a heading of this call: refused before any kernel starts
    "01_no_point.py": '''"""Lesson 1: no point."""

# %%
lesson.cell("A title and nothing else")
print("never run")
''',
    # the heading is evaluated in the kernel, where the name does not exist
    "02_unknown_name.py": '''"""Lesson 2: a heading that raises."""

# %%
x = 1

# %%
lesson.cell(f"Step {missing}", "The point.")
print(x)
''',
    # a lesson after the broken ones still builds, its f-string heading evaluated
    "03_fine.py": '''"""Lesson 3: fine.

What you will learn:
* that the build goes on.
"""

# %%
SIZE = 7

# %%
lesson.cell("Sizes", f"The size is {SIZE * 6}.")
print("printed", SIZE)
''',
}


def test_a_lesson_that_fails_is_named_and_fails_the_build(tmp_path, monkeypatch, capsys):
    needs_docs_extra()
    from lessons import build

    lessons = tmp_path / "lessons"
    lessons.mkdir()
    for name, text in BROKEN_LESSONS.items():
        (lessons / name).write_text(text, encoding="utf-8")
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "01_no_point.html").write_text("a page from an earlier build")  # must not stay linked
    monkeypatch.setattr(build, "lesson_files", lambda: sorted(lessons.glob("[0-9][0-9]_*.py")))
    monkeypatch.setenv("NUMBA_ENABLE_CUDASIM", "1")
    code = build.main(["--out", str(tmp_path / "out"), "--cell-timeout", "60"])
    out, err = capsys.readouterr()
    assert code == 1, out + err
    first, second = lessons / "01_no_point.py", lessons / "02_unknown_name.py"
    assert f"FAILED: {first}:4: lesson.cell(...) must be given a title and a point" in out
    assert f"FAILED: {second}:7: NameError: name 'missing' is not defined" in out
    assert "FAILED: 01_no_point, 02_unknown_name" in out
    assert f"FAILED 01_no_point: {first}:4:" in err and f"FAILED 02_unknown_name: {second}:7:" in err
    assert "03_fine" in out and "FAILED: 03_fine" not in out
    fine = page_text(tmp_path / "out" / "03_fine.html")
    assert "Sizes" in fine and "The size is 42." in fine and "printed 7" in fine
    assert "IPython.display" not in fine and "lesson.cell(" not in fine
    # the page of a lesson that raised is still written, up to the error, which it shows
    assert "NameError" in page_text(tmp_path / "out" / "02_unknown_name.html")
    index = (tmp_path / "out" / "index.html").read_text(encoding="utf-8")
    assert index.count("<b>FAILED</b>") == 2 and "Lesson 3: fine" in index and "that the build goes on." in index
    assert not (tmp_path / "out" / "01_no_point.html").exists() and 'href="01_no_point.html"' not in index
    assert 'href="03_fine.html"' in index
