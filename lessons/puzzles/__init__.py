"""Collision puzzles: write each stage's kernel yourself, against a numpy spec, in the CUDA simulator.

One file per stage of the paper's pipeline (``p1_bounds.py`` .. ``p8_grid_walk.py``).  Each holds a
kernel whose body you fill in (look for FILL ME IN), the spec it must match, and the cases it is
checked on.  ``python -m lessons.puzzles`` checks them all (or one: ``python -m lessons.puzzles
count_balanced``); ``--solutions`` runs the same checks on the project's own kernels, which are the
solutions.  The checker prints "yours vs spec" on a small case you can read, then tries fresh random
sizes, and prints what each thread read and wrote: the cost model of GPU-Puzzles (Rush), here
counted on the arrays the simulator hands your kernel.

The puzzles always run in the CUDA simulator (it is what lets the checker count every load and
store), so this package switches it on before Numba is imported.
"""

import os
import sys

if "numba" in sys.modules:
    from numba import config as _numba_config

    if not _numba_config.ENABLE_CUDASIM:
        raise ImportError("the puzzles run in the CUDA simulator, but numba was already imported for a GPU: "
                          "import lessons.puzzles first, or set NUMBA_ENABLE_CUDASIM=1")
else:
    os.environ["NUMBA_ENABLE_CUDASIM"] = "1"
