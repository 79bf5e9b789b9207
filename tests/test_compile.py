"""Every kernel the methods launch compiles for a real GPU (sm_90 PTX), checked without one.

The simulator runs kernels as Python and accepts what a GPU compiler may reject; this runs
``validation.compile_check`` in a fresh interpreter with the simulator off (no GPU needed).
"""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_kernel_compiles_for_sm90():
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="0", PYTHONPATH=str(ROOT))
    # about 20 s on an idle 2-core machine; ten times that as the limit
    proc = subprocess.run([sys.executable, "-m", "validation.compile_check"], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=300, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "kernels compile for sm_90" in proc.stdout
