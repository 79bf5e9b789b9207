import os
import sys
from pathlib import Path

# Must happen before numba is imported anywhere: tests run in the CUDA simulator
# unless the caller explicitly set NUMBA_ENABLE_CUDASIM=0 (on a GPU machine).
os.environ.setdefault("NUMBA_ENABLE_CUDASIM", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import kernels  # noqa: E402

skip_on_cudasim = pytest.mark.skipif(kernels.IS_SIMULATOR, reason="needs a real CUDA GPU")
ROOT = Path(__file__).resolve().parents[1]
# what a script run by a test writes into its file names: where it ran (cli.device_slug of kernels.device_name)
DEVICE_SLUG = __import__("validation.cli", fromlist=["device_slug"]).device_slug(kernels.device_name())


def subprocess_env(**extra) -> dict:
    """The environment for a subprocess a test starts: the caller's choice of simulator (set above, or by the
    caller), the checkout first on the path, and whatever the caller's path held after it (on a GPU machine the
    carried wheels' folder: ipctk, fcl, meshio live there)."""
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    return dict(os.environ, PYTHONPATH=path, **extra)


@pytest.fixture
def rng(request):
    """A fresh random generator per test; its seed is printed so a failure can be replayed."""
    seed = np.random.SeedSequence().entropy % (2**32)
    print(f"{request.node.nodeid}: seed {seed}")
    return np.random.default_rng(seed)


def sparse_box(n, per_50=0.5):
    """Half-width of a cube that keeps radius-0.05 particles moving ~0.05 at a few candidates each.

    The simulator pays per candidate slot, so tests keep the density, not n, in check;
    below 10 particles everything is packed close so that pairs exist at all.
    """
    return 0.04 if n < 10 else per_50 * (n / 50) ** (1 / 3)


def random_motion(rng, n, box=1.0, step=0.1):
    x0 = rng.uniform(-box, box, (n, 3))
    x1 = x0 + rng.normal(0.0, step, (n, 3))
    return x0, x1


# A method with a kernel of its own, as a user outside this repository would write one: two files' worth (its
# kernel and its method; here one module), nothing of the project edited.  ``tiny_method_package`` writes it into
# a temporary package; the tests register it for their own duration only (``kernels.methods.registered``).
TINY_METHOD = '''"""``pairs-above``: thread i loops over every j > i itself (its own kernel); the paper's emit walks the same j."""

from numba import cuda

from kernels.count import is_candidate
from kernels.emit import TPB_EMIT, emit_paper
from kernels.example_args import BOXES, COUNTS, EXCLUSIONS
from kernels.methods import Method


@cuda.jit
def count_pairs_above(lo, hi, excl_off, excl_nbr, counts):
    i = cuda.grid(1)
    n = lo.shape[0]
    if i < n:
        hits = 0
        for j in range(i + 1, n):
            if is_candidate(lo, hi, excl_off, excl_nbr, i, j):
                hits += 1
        counts[i] = hits


class PairsAbove(Method):
    name = "pairs-above"
    order = 50
    graphable = False  # the paper's emit: a thread a slot, so m first
    emit_needs_m = True
    all_pairs = True
    block_sizes = dict(Method.block_sizes, pairs_above=64, emit=TPB_EMIT)
    count_pass = "thread i loops over every j > i"
    emit_pass = "the paper's, one thread per slot"
    work = "n(n-1)/2, unbalanced"

    def count(self, frame, counts):
        frame.launch(count_pairs_above, frame.n, frame.tpb["pairs_above"], frame.lo, frame.hi, frame.excl_off,
                     frame.excl_nbr, counts)

    def emit(self, frame, offsets, m, pairs, toi):
        if m:  # balanced=False: slot k of i is its k-th hit among j = i + 1, i + 2, ...
            frame.launch(emit_paper, m, frame.tpb["emit"], frame.lo, frame.hi, frame.x0, frame.x1, frame.radius,
                         frame.excl_off, frame.excl_nbr, offsets, False, pairs, toi, frame.status)

    def debug_buffers(self, frame):
        return {"pairs_above_block": frame.tpb["pairs_above"]}

    def compile_examples(self):
        return {**super().compile_examples(), count_pairs_above: (BOXES, BOXES, *EXCLUSIONS, COUNTS)}


METHOD = PairsAbove()
'''


def tiny_method_package(folder: Path) -> str:
    """Write ``TINY_METHOD`` as module ``pairs_above`` of a package ``tiny_methods`` in ``folder`` (put ``folder`` on
    sys.path to import it); returns the module's name."""
    (folder / "tiny_methods").mkdir()
    (folder / "tiny_methods" / "__init__.py").write_text("")
    (folder / "tiny_methods" / "pairs_above.py").write_text(TINY_METHOD)
    return "tiny_methods.pairs_above"


class ReplayByRelaunching:
    """Stands in for a recorded graph where there are none (the simulator): a replay launches the sequence again."""

    def __init__(self, captured):
        self.captured = captured

    def launch(self):
        self.captured._launch(self.captured.stream)

    def wait(self):
        self.captured.stream.synchronize()


def fake_graph_capture(monkeypatch):
    """Make every ``Captured`` "record" its graph as a relaunching stand-in, counting recordings in ``captures``,
    so that tests of when ``DetectGraph`` records run wherever the simulator does."""
    from kernels.capture import Captured

    def fake_capture(self):
        self._graph, self._replay = "recorded", ReplayByRelaunching(self)
        self.captures += 1
        self.capture_api = "fake"

    monkeypatch.setattr(Captured, "_capture", fake_capture)
