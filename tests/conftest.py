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
