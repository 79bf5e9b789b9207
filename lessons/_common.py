"""What every lesson shares: the same CLI flags, the pause between stages, figure saving, loud checks.

Lessons are scripts (``python lessons/03_unbalanced_count.py``); this module puts the
repository root on ``sys.path`` so they run from a plain checkout too.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import kernels  # noqa: E402  (picks the GPU or falls back to the simulator, before numba is imported)

FIGURES = ROOT / "figures" / "lessons"


class Lesson:
    """Parses the common flags (--n, --no-pause, --out) and prints the backend once."""

    def __init__(self, doc: str, default_n: int, gpu_n: int | None = None):
        ap = argparse.ArgumentParser(description=doc.strip().splitlines()[0])
        ap.add_argument("--n", type=int, default=None,
                        help=f"problem size (default {default_n} in the simulator, {gpu_n or default_n} on a GPU)")
        ap.add_argument("--no-pause", action="store_true", help="never wait for Enter between stages")
        ap.add_argument("--out", type=Path, default=FIGURES, help="folder for the lesson's figures")
        self.args = ap.parse_args()
        self.n = self.args.n or (default_n if kernels.IS_SIMULATOR else (gpu_n or default_n))
        self.args.out.mkdir(parents=True, exist_ok=True)
        print(kernels.backend_description())
        self._interactive = sys.stdin.isatty() and not self.args.no_pause

    def pause(self, what_next: str = ""):
        if self._interactive:
            input(f"\n[Enter] {what_next} ")

    def save(self, fig, name: str) -> Path:
        path = self.args.out / name
        fig.savefig(path, dpi=110, bbox_inches="tight")
        print(f"saved {path}")
        return path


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
