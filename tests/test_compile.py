"""Every kernel of the kernels package compiles for a real GPU (sm_90 PTX) as float32, checked without one.

The simulator runs kernels as Python and accepts what a GPU compiler may reject; this runs
``validation.bench.compile_check`` in a fresh interpreter with the simulator off (no GPU needed).
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import subprocess_env

ROOT = Path(__file__).resolve().parents[1]


def without_the_simulator(*args: str, **env: str) -> str:
    """Run ``python *args`` in a fresh interpreter with the simulator off (a process that imported Numba with it
    on cannot switch); returns its output, failing the test on a non-zero exit.  The compile check takes about
    30 s on an idle 2-core machine; ten times that is the limit."""
    env = subprocess_env(NUMBA_ENABLE_CUDASIM="0", **env)
    proc = subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc.stdout


def test_every_kernel_compiles_for_sm90():
    assert "kernels compile for sm_90" in without_the_simulator("-m", "validation.bench.compile_check")


def test_the_float64_reading_finds_float64_instructions_only():
    """compile_check's float64 rule reads PTX: it must flag an instruction on .f64 (predicated or not) and pass
    declarations, labels, comments and float32 work."""
    from validation.bench.compile_check import float64_instructions

    ptx = """
.visible .entry kernel(
\t.param .u64 kernel_param_0
)
{
\t.reg .f64 \t%fd<3>;
\t.reg .f32 \t%f<4>;
$L__BB0_1:
\t// a comment on .f64
\tfma.rn.f32 \t%f3, %f1, %f2, %f3;
\tcvt.f64.f32 \t%fd1, %f3;
\t@%p1 add.f64 \t%fd2, %fd1, 0d3FF0000000000000;
\tst.global.f32 \t[%rd1], %f3;
}
"""
    assert float64_instructions(ptx) == ["cvt.f64.f32 \t%fd1, %f3;", "@%p1 add.f64 \t%fd2, %fd1, 0d3FF0000000000000;"]
    assert float64_instructions(ptx.replace("cvt.f64.f32 \t%fd1, %f3;", "").replace("@%p1 add.f64", "@%p1 add.f32")) \
        == []


def test_a_kernel_left_out_of_the_compile_check_is_named():
    """The completeness rule: drop one kernel from ``cases`` and ``uncovered_kernels`` names exactly it (and with
    all of them in, none).  Needs the simulator off, as the check itself runs."""
    code = ("from validation.bench.ptx import compile_without_a_gpu\n"
            "compile_without_a_gpu()\n"
            "from validation.bench.compile_check import cases, uncovered_kernels\n"
            "from kernels import roofline\n"
            "all_cases = cases()\n"
            "assert uncovered_kernels(all_cases) == [], uncovered_kernels(all_cases)\n"
            "del all_cases[roofline.touch_one]\n"
            "print(uncovered_kernels(all_cases))\n")
    assert without_the_simulator("-c", code).strip() == "['kernels.roofline.touch_one']"


def test_a_method_from_a_temporary_package_compiles_for_sm90(tmp_path):
    """The compile check finds a registered method's kernel from its ``compile_examples()`` alone (the method of
    ``tests/test_detect.py``'s temporary package, registered in a fresh interpreter) and compiles it."""
    from conftest import tiny_method_package

    module = tiny_method_package(tmp_path)
    code = ("import sys\n"
            f"sys.path.insert(0, {str(tmp_path)!r})\n"
            "from validation.bench.ptx import compile_without_a_gpu\n"
            "compile_without_a_gpu()\n"
            f"import {module} as tiny\n"
            "from kernels.methods import registered\n"
            "from validation.bench.compile_check import main\n"
            "with registered(tiny.METHOD):\n"
            "    sys.exit(main(['count_pairs_above']))\n")
    out = without_the_simulator("-c", code)
    assert "ok count_pairs_above" in out and "all 1 kernels compile for sm_90" in out, out


def test_kernel_resources_reads_ptxas_and_counts_blocks_an_sm():
    """validation.bench.kernel_resources: ptxas's report parsed (registers, stack, spills, shared memory), and the
    blocks an SM holds worked out from it, each limit able to bind."""
    from validation.bench.kernel_resources import blocks_per_sm, parse_ptxas

    report = """ptxas info    : Compiling entry function 'k' for 'sm_90'
ptxas info    : Function properties for k
    128 bytes stack frame, 4 bytes spill stores, 8 bytes spill loads
ptxas info    : Used 96 registers, used 1 barriers, 128 bytes cumulative stack size, 1312 bytes smem"""
    assert parse_ptxas(report) == {"registers": 96, "stack_bytes": 128, "spill_stores": 4, "spill_loads": 8,
                                   "shared_bytes": 1312}
    assert parse_ptxas("ptxas info    : Used 30 registers, used 0 barriers")["shared_bytes"] == 0
    with pytest.raises(ValueError, match="one 'Used N registers'"):
        parse_ptxas("nothing here")
    assert blocks_per_sm(96, 128) == 5 and blocks_per_sm(69, 128) == 7  # registers bind (69 counts as 72)
    assert blocks_per_sm(16, 128) == 16  # threads bind: 2048 an SM
    assert blocks_per_sm(16, 32) == 32  # the block count binds
    assert blocks_per_sm(16, 128, shared_bytes=60 * 1024) == 3  # shared memory binds
    with pytest.raises(ValueError):
        blocks_per_sm(0, 128)


@pytest.mark.skipif(shutil.which("ptxas") is None, reason="needs CUDA's ptxas (a toolkit, not a GPU)")
def test_kernel_resources_on_the_walk():
    """With ptxas at hand: without its register cap the walk needs at most 72 registers a thread, so 7 blocks of
    128 fit an SM (its times of impact are computed after its loop: inside it, 96 and 5 blocks); with the cap of
    64, 8 blocks fit for a few spilled bytes."""
    def walk_row(out):
        row = next(line for line in out.splitlines() if line.startswith("| `walk_scan_emit` "))
        cells = [c.strip() for c in row.split("|")]
        return int(cells[2]), cells[4], int(cells[7].split()[0])

    registers, _, blocks = walk_row(without_the_simulator("-m", "validation.bench.kernel_resources", "walk_scan_emit",
                                                          KERNELS_WALK_MAX_REGISTERS="0"))
    assert registers <= 72 and blocks >= 7, (registers, blocks)
    registers, spills, blocks = walk_row(without_the_simulator("-m", "validation.bench.kernel_resources", "walk_scan_emit"))
    assert registers <= 64 and blocks == 8 and max(int(b) for b in spills.split("/")) <= 32, (registers, spills)


def test_a_register_cap_comes_from_its_default_or_the_environment(monkeypatch):
    """``kernels.backend.register_cap``: the default when the variable is unset, 0 lifts the cap, a count sets it,
    anything else is refused by name (never silently uncapped)."""
    from kernels.backend import register_cap

    monkeypatch.delenv("KERNELS_TEST_CAP", raising=False)
    assert register_cap("KERNELS_TEST_CAP", 64) == 64 and register_cap("KERNELS_TEST_CAP", None) is None
    for text, want in (("0", None), ("48", 48), ("255", 255)):
        monkeypatch.setenv("KERNELS_TEST_CAP", text)
        assert register_cap("KERNELS_TEST_CAP", 64) == want
    for text in ("8", "256", "-1", "many", ""):
        monkeypatch.setenv("KERNELS_TEST_CAP", text)
        with pytest.raises(ValueError, match="KERNELS_TEST_CAP must be 0"):
            register_cap("KERNELS_TEST_CAP", 64)
