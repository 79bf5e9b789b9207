"""python -m lessons.build renders a lesson as a page: its prose, headings, code, output, figure, and the
kernel's source from kernels/ next to the numpy reference it is checked against."""

import html
import inspect
import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

BUILD_ONE_S = 10  # measured: building lesson 03 (kernel start, the lesson, HTML export) on 2 loaded cores


def page_text(path: Path) -> str:
    """The page as a reader sees it: tags stripped (the highlighter splits code into spans), entities decoded."""
    return html.unescape(re.sub(r"<[^>]+>", "", path.read_text(encoding="utf-8")))


def test_build_renders_a_lesson_page(tmp_path):
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="1")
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
