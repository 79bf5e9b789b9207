"""What a verdict is: the words it may say, the record it writes, and the small helpers every rule shares.

A verdict says one of:

* ``holds``, ``holds in part`` (the measured sentence says which part does not), ``does not hold``: a rule over
  this run's numbers (or a stored GPU run's, named in the sentence) that can come out either way;
* ``not measured``: the run had no data for the rule (no GPU timing in the simulator, no run with contact);
* ``not measured at quick sizes``: ``--quick`` measured something, but its sizes cannot decide the claim, so it
  says so instead of giving a verdict the full run may contradict;
* ``not tested``: nothing here can measure the claim (its reason is the measured sentence);
* ``by construction``: a design statement the code enforces (``code`` names where); no rule, no mutation test.

No numba here: the rules are tested without the simulator.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

HOLDS, PARTLY, FAILS, UNMEASURED = "holds", "holds in part", "does not hold", "not measured"
UNMEASURED_QUICK = "not measured at quick sizes"
UNTESTED = "not tested"
BY_CONSTRUCTION = "by construction"
VERDICTS = (HOLDS, PARTLY, FAILS, UNMEASURED, UNMEASURED_QUICK, UNTESTED, BY_CONSTRUCTION)
JUDGED = (HOLDS, PARTLY, FAILS)  # what a rule decides from numbers

CLAIMED = math.sqrt(2) / 4  # the paper's threshold R/L (Fig. 9)


@dataclass(frozen=True)
class Verdict:
    claim: str
    measured: str
    verdict: str
    section: str  # the heading of the section the numbers come from
    id: str = ""  # the rule's stable name (report.json's readers and the mutation tests find a verdict by it)
    code: str = ""  # by construction: the code that enforces the statement (path: function)

    def __post_init__(self):
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict must be one of {VERDICTS}, got {self.verdict!r}")
        if self.verdict == BY_CONSTRUCTION and not self.code:
            raise ValueError("a 'by construction' verdict names the code that enforces it")

    def as_record(self) -> dict:
        return asdict(self)

    def sentence(self) -> str:
        """The closing sentence of a section: the measurement, then the verdict."""
        tail = f" (enforced by `{self.code}`)" if self.code else ""
        return f"**Result: {self.verdict}.** {self.claim}: {self.measured}{tail}."


def fmt(x: float) -> str:
    return f"{x:.3g}"


def runs_text(records) -> str:
    """'drape at R/L 0.25, 0.3; twist at 0.3' for a list of records."""
    by_scene: dict[str, list] = {}
    for r in records:
        by_scene.setdefault(r["scene"], []).append(fmt(r["R_over_L"]))
    return "; ".join(f"{scene} at R/L {', '.join(rs)}" for scene, rs in by_scene.items())
