"""``unbalanced``: the split the paper argues against (Fig. 3): thread i tests every j > i; the paper's emit."""

from __future__ import annotations

from ..count import count_unbalanced
from .balanced import Balanced


class Unbalanced(Balanced):
    name = "unbalanced"
    order = 0
    count_pass = "thread i tests every j > i (Fig. 3)"
    emit_pass = "the paper's, one thread per slot"
    work = "n(n-1)/2, unbalanced"
    count_kernel = staticmethod(count_unbalanced)
    balanced = False


METHOD = Unbalanced()
