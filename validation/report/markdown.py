"""The report's Markdown building blocks: the sections' headings (the verdicts name their section by its
heading), the link target GitHub gives a heading, and tables."""

from __future__ import annotations

import re

S_VERDICTS = "Verdicts"
S_FCL = "1. Agreement with FCL (swept spheres)"
S_SQRT2 = "2. The sqrt(2)/4 threshold (Fig. 9)"
S_TRUTH = "3. Triangle truth: what the particles catch"
S_SWEEP = "4. Table 1 measured: the radius sweep"
S_TIMING = "5. Time per frame (Fig. 12), balanced work, particles against triangles"
S_REAL = "6. Real frames (cloth-funnel, 9450 vertices)"
S_STEP = "7. The cloth step: detection's share and the rate"
S_QUADTREE = "8. The quadtree (Sec. 2.1, 3.3)"
S_DT = "9. The time step (Sec. 3.3)"
S_DESIGN = "10. Design statements and claims not tested"
S_APPENDIX = "Appendix: the stored benchmark in full"
# the section each kind of task measures for (report.json's run.section_seconds)
SECTION_OF_TASK = {"fcl": S_FCL, "worst": S_SQRT2, "truth": S_TRUTH, "sweep": S_SWEEP, "work": S_TIMING,
                   "timing": S_TIMING, "real": S_REAL, "step_timing": S_STEP, "quadtree": S_QUADTREE,
                   "time_step": S_DT}


def anchor(heading: str) -> str:
    """The link target GitHub gives a heading: lower case, punctuation dropped, spaces to hyphens."""
    return "#" + re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")


def link(heading: str) -> str:
    return f"[Section {heading.split('.')[0]}]({anchor(heading)})" if heading[0].isdigit() else \
        f"[{heading}]({anchor(heading)})"


def md_table(rows, cols, headers=None) -> str:
    headers = headers or cols
    head = "| " + " | ".join(headers) + " |\n| " + " | ".join("---" for _ in cols) + " |\n"
    def fmt(v) -> str:
        text = f"{v:.4g}" if isinstance(v, float) else "-" if v is None else str(v)
        return text.replace("|", "\\|")  # a bare | would end the cell
    return head + "".join("| " + " | ".join(fmt(r.get(c)) for c in cols) + " |\n" for r in rows)

