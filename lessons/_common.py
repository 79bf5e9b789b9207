"""What every lesson shares: the same CLI flags, cell headings, figure saving, the kernel on the page, loud checks.

Lessons are scripts (``python lessons/03_unbalanced_count.py``); this module puts the
repository root on ``sys.path`` so they run from a plain checkout too.  The same script is
also rendered as a page (``python -m lessons.build``): there each ``lesson.cell(title,
point)`` becomes a heading, each saved figure is shown in the page, and ``show_kernel``
shows the kernel's source beside its numpy reference.
"""

from __future__ import annotations

import argparse
import html
import inspect
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import kernels  # noqa: E402  (picks the GPU or falls back to the simulator, before numba is imported)

FIGURES = ROOT / "figures" / "lessons"


def in_notebook() -> bool:
    """True inside a Jupyter kernel (``lessons.build`` runs lessons there), False in a terminal."""
    ipython = sys.modules.get("IPython")  # never import IPython just to ask
    if ipython is None:
        return False
    shell = ipython.get_ipython()
    return shell is not None and type(shell).__name__ == "ZMQInteractiveShell"


class Lesson:
    """Parses the common flags (--n, --no-pause, --out), refusing bad ones before any work, and prints
    what the lesson teaches and where it runs.

    ``min_n`` is the smallest ``--n`` at which the lesson still shows what it teaches; ``why_min`` says why.
    """

    def __init__(self, doc: str, default_n: int, gpu_n: int | None = None, min_n: int = 1, why_min: str = "",
                 argv: list[str] | None = None):
        ap = argparse.ArgumentParser(description=doc.strip().splitlines()[0])
        ap.add_argument("--n", type=int, default=None,
                        help=f"problem size, at least {min_n} (default {default_n} in the simulator, "
                             f"{gpu_n or default_n} on a GPU)")
        ap.add_argument("--no-pause", action="store_true", help="never wait for Enter between cells")
        ap.add_argument("--out", type=Path, default=FIGURES, help="folder for the lesson's figures")
        self.args = ap.parse_args(argv)
        if self.args.n is not None and self.args.n < min_n:
            ap.error(f"--n must be at least {min_n}{' (' + why_min + ')' if why_min else ''}, got {self.args.n}")
        out = self.args.out
        if out.exists() and not out.is_dir():
            ap.error(f"--out {out} is a file, not a folder")
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            ap.error(f"--out {out}: cannot create the folder ({exc.strerror})")
        if not os.access(out, os.W_OK):
            ap.error(f"--out {out}: the folder is not writable")
        self.n = self.args.n if self.args.n is not None else (
            default_n if kernels.IS_SIMULATOR else (gpu_n or default_n))
        self.notebook = in_notebook()
        self._interactive = sys.stdin.isatty() and not self.args.no_pause and not self.notebook
        self._cells = 0
        if not self.notebook:  # on the page the docstring is the page's own opening text
            print(doc.strip() + "\n")
        print(kernels.backend_description())

    def cell(self, title: str, point: str):
        """Start a cell: in a terminal, pause (if interactive) and print its heading and its one-line point,
        so that the run reads in order without the source open.  On the page ``lessons.build`` turns this
        call into the cell's heading, so it prints nothing there."""
        if self.notebook:
            return
        if self._cells and self._interactive:
            input(f"\n[Enter] next: {title} ")
        self._cells += 1
        print(f"\n=== {self._cells}. {title} ===\n{point}\n")

    def pause(self, what_next: str = ""):
        if self._interactive:
            input(f"\n[Enter] {what_next} ")

    def save(self, fig, name: str) -> None:
        """Save the figure into --out and say where (returns nothing, so a notebook shows no path after it)."""
        path = self.args.out / name
        fig.savefig(path, dpi=110, bbox_inches="tight")
        self.show_file(path)

    def show_file(self, path: Path, written: bool = True) -> None:
        """Say where a figure went (or, for a stored one the lesson did not write, where it is); on the page,
        show it (embedded in the page)."""
        print(f"{'saved' if written else 'see'} {path}")
        if self.notebook:
            from IPython.display import Image, display

            display(Image(filename=str(path)))

    def show_kernel(self, *device_code, reference=(), checked_against: str = ""):
        """The kernel this cell teaches, from its one definition in ``kernels/``, next to the numpy
        reference (``kernels/reference.py``) it is checked against.

        ``device_code``: the kernel and the device functions it calls, as the objects the lesson launches
        (a GPU ``Dispatcher`` or the simulator's ``FakeCUDAKernel``: the Python function under either is
        read with ``inspect``, so the page can never drift from the code).  ``reference``: a function or a
        tuple of them; ``checked_against`` names the check in words when it is not a reference function.
        """
        refs = reference if isinstance(reference, (tuple, list)) else (reference,)
        left = [source_of(obj) for obj in device_code]
        right = [source_of(fn) for fn in refs]
        against = checked_against or ", ".join(f"{s.where} {s.name}" for s in right)
        if self.notebook:  # the page shows both sources side by side
            from IPython.display import display

            display(kernel_bundle(left, right, checked_against), raw=True)
        else:
            print(f"kernel: {', '.join(f'{s.where} {s.name}' for s in left)}; checked against {against}")


class Source:
    def __init__(self, name: str, where: str, text: str):
        self.name, self.where, self.text = name, where, text


def python_function(obj):
    """The plain Python function under a Numba CUDA kernel or device function, on a GPU and in the simulator."""
    seen = 0
    while not inspect.isfunction(obj) and seen < 5:
        for attr in ("py_func", "fn", "__wrapped__"):  # GPU Dispatcher; simulator FakeCUDAKernel; functools
            inner = getattr(obj, attr, None)
            if inner is not None and inner is not obj:
                obj = inner
                break
        else:
            raise TypeError(f"cannot find the Python function under {obj!r}")
        seen += 1
    return obj


def source_of(obj) -> Source:
    fn = python_function(obj)
    lines, first = inspect.getsourcelines(fn)
    path = Path(inspect.getsourcefile(fn)).resolve()
    try:
        where = f"{path.relative_to(ROOT)}:{first}"
    except ValueError:
        where = f"{path}:{first}"
    return Source(fn.__name__, where, "".join(lines).rstrip() + "\n")


def _highlighted(text: str) -> str:
    try:
        from pygments import highlight
        from pygments.formatters import HtmlFormatter
        from pygments.lexers import PythonLexer
    except ImportError:  # pygments comes with nbconvert; a bare page still shows the code
        return f"<pre>{html.escape(text)}</pre>"
    # inline styles, so the page needs no style sheet; no wrapping, so the code keeps its layout
    style = "font-family:monospace;font-size:85%;white-space:pre;overflow-x:auto;line-height:125%"
    return highlight(text, PythonLexer(), HtmlFormatter(noclasses=True, prestyles=style))


def kernel_bundle(left: list[Source], right: list[Source], checked_against: str = "") -> dict:
    """A display bundle: HTML with the kernel and the reference side by side, Markdown and text as fallbacks."""
    def column(title, sources, note=""):
        parts = [f"<p><b>{html.escape(title)}</b></p>"]
        for s in sources:
            parts.append(f"<p><code>{html.escape(s.where)}</code> <code>{html.escape(s.name)}</code></p>")
            parts.append(_highlighted(s.text))
        if note:
            parts.append(f"<p>{html.escape(note)}</p>")
        return "".join(parts)

    right_col = column("checked against: the float64 numpy reference" if right else "checked against",
                       right, "" if right else checked_against)
    body = ('<table class="kernel-vs-reference" style="width:100%;table-layout:fixed"><tr>'
            f'<td style="vertical-align:top;text-align:left">{column("the kernel (device code)", left)}</td>'
            f'<td style="vertical-align:top;text-align:left">{right_col}</td></tr></table>')
    md = ["**the kernel**"] + [f"`{s.where}`\n```python\n{s.text}```" for s in left]
    md += ["**checked against**"] + ([f"`{s.where}`\n```python\n{s.text}```" for s in right] or [checked_against])
    text = "\n".join(f"# {s.where}\n{s.text}" for s in left + right)
    return {"text/html": body, "text/markdown": "\n\n".join(md), "text/plain": text}


def plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as pyplot

    return pyplot


def check(ok: bool, what: str):
    """Fail loudly: a lesson whose check fails exits non-zero."""
    if not ok:
        raise SystemExit(f"CHECK FAILED: {what}")
    print(f"check passed: {what}")
