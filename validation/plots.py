"""What every figure of the suite is drawn with: matplotlib without a screen, log axes in plain numbers, one save.

The report's figures (``validation.report.figures``) and the benchmark's (``validation.bench.records``) both
draw through these, so that their conventions (checked by ``tests/test_report_figures.py``) are one code.
"""

from __future__ import annotations

import math
from pathlib import Path


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plain_numbers(axis) -> None:
    """Tick labels such as 1,000 and 0.5 instead of 10^3 and 5x10^-1 on a log axis."""
    from matplotlib.ticker import FuncFormatter, LogLocator

    if axis.get_scale() == "log":
        lo, hi = sorted(axis.get_view_interval())
        decades = math.log10(hi / lo) if lo > 0 else 99
        # short ranges get labels at 1, 2, 5, 10, ... too; long ones only at the decades (or they collide)
        axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0) if decades <= 2.5 else (1.0,)))

    def label(v, _pos):
        if v <= 0:
            return "0"
        if v >= 1:
            return f"{v:,.0f}"
        return f"{v:.{max(0, -int(math.floor(math.log10(v))))}f}"

    axis.set_major_formatter(FuncFormatter(label))
    axis.set_minor_formatter(FuncFormatter(lambda v, pos: ""))


def save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    pyplot().close(fig)
    return path
