"""Registers, stack and shared memory per kernel, and the occupancy they allow, read from ptxas without a GPU.

    NUMBA_ENABLE_CUDASIM=0 python -m validation.bench.kernel_resources [KERNEL ...]   (needs CUDA's ptxas on the PATH)

Compiles each kernel of ``validation.bench.compile_check.cases`` (or the ones named) to sm_90 PTX as the compile
check does, assembles it with ``ptxas -v``, and prints what ptxas says each thread needs and, from that and
the kernel's block size, how many of its blocks one SM can hold.  Napkin math for an H100 SM: 65536
registers, 2048 threads, 32 blocks and 228 KB of shared memory, registers allocated to a warp in steps of
256 (8 a thread); a kernel whose loop waits on memory hides that wait only with the warps that fit, so its
register count is often what bounds it.  ptxas is CUDA's own assembler, the step a GPU driver runs on
PTX; a PTX newer than this ptxas reads is relabelled to its version first (Numba writes a recent ``.version``
line whatever the kernel uses).  A kernel compiled with ``max_registers`` is assembled with that cap, as the
driver assembles it.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from validation.bench.compile_check import cases
from validation.bench.ptx import compile_ptx, compile_without_a_gpu

# one H100 (sm_90) SM
SM_REGISTERS, SM_THREADS, SM_BLOCKS, SM_SHARED = 65536, 2048, 32, 228 * 1024
REGISTER_STEP = 8  # registers a thread, as allocated (a warp's 256 in steps)

USED = re.compile(r"Used (\d+) registers.*?(?:(\d+) bytes cumulative stack size, )?(?:(\d+) bytes smem)?$")
STACK = re.compile(r"(\d+) bytes stack frame, (\d+) bytes spill stores, (\d+) bytes spill loads")


def parse_ptxas(text: str) -> dict:
    """ptxas -v's report of one kernel: registers, stack frame, spills, static shared memory (bytes)."""
    used = [m for m in (USED.search(line.strip()) for line in text.splitlines()) if m]
    stack = [m for m in (STACK.search(line) for line in text.splitlines()) if m]
    if len(used) != 1:
        raise ValueError(f"expected one 'Used N registers' line from ptxas, found {len(used)}")
    registers, _, smem = used[0].groups()
    frame, spill_st, spill_ld = stack[0].groups() if stack else (0, 0, 0)
    return {"registers": int(registers), "stack_bytes": int(frame), "spill_stores": int(spill_st),
            "spill_loads": int(spill_ld), "shared_bytes": int(smem or 0)}


def blocks_per_sm(registers: int, threads_per_block: int, shared_bytes: int = 0) -> int:
    """How many blocks of this kernel one SM holds, by its registers, threads, block count and shared memory."""
    if threads_per_block < 1 or registers < 1:
        raise ValueError(f"a block needs threads and a thread registers, got {threads_per_block}, {registers}")
    per_thread = -(-registers // REGISTER_STEP) * REGISTER_STEP
    warps = -(-threads_per_block // 32)
    by_registers = SM_REGISTERS // (per_thread * warps * 32)
    by_threads = SM_THREADS // (warps * 32)
    by_shared = SM_SHARED // shared_bytes if shared_bytes else SM_BLOCKS
    return min(by_registers, by_threads, SM_BLOCKS, by_shared)


def assemble(ptx: str, max_registers: int | None = None) -> str:
    """ptxas -v's report for this PTX (sm_90; at most ``max_registers`` a thread, as the kernel's ``max_registers``
    asks the driver), relabelling a ``.version`` newer than this ptxas reads."""
    cap = [f"-maxrregcount={max_registers}"] if max_registers else []
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "k.ptx"
        for _ in range(2):
            src.write_text(ptx)
            proc = subprocess.run(["ptxas", "-arch=sm_90", "-v", *cap, str(src), "-o", str(Path(tmp) / "k.cubin")],
                                  capture_output=True, text=True)
            newest = re.search(r"Unsupported \.version [\d.]+; current version is '([\d.]+)'", proc.stderr)
            if proc.returncode == 0 or not newest:
                break
            ptx = re.sub(r"^\.version [\d.]+", f".version {newest.group(1)}", ptx, count=1, flags=re.M)
    if proc.returncode != 0:
        raise RuntimeError(f"ptxas failed: {proc.stderr.strip()[-500:]}")
    return proc.stderr + proc.stdout


def block_size(name: str) -> int | None:
    """The block size the package launches ``name`` with, where one module constant names it."""
    from kernels import scan, spatial_hash as sh, spatial_hash_runs as runs

    sizes = {"walk_scan_emit": sh.TPB_WALK, "walk_scan_emit_layers": sh.TPB_LAYERS, "walk_scan_emit_rows": sh.TPB_ROWS,
             "walk_scan_emit_runs": runs.TPB_RUNS, "walk_scan_emit_runs_layers": runs.TPB_RUNS_LAYERS,
             "hash_cells": sh.TPB_HASH, "hash_cells_runs": sh.TPB_HASH, "bounds_and_cell_size": sh.TPB_HASH, "scatter_to_buckets": sh.TPB_HASH,
             "scan_single_pass": scan.TPB_SCAN, "scan_single_pass_wide": scan.TPB_SCAN}
    return sizes.get(name)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        compile_without_a_gpu("NUMBA_ENABLE_CUDASIM=0 python -m validation.bench.kernel_resources")
    except RuntimeError as exc:
        print(exc, file=sys.stderr)
        return 2
    if shutil.which("ptxas") is None:
        print("kernel_resources needs CUDA's ptxas on the PATH (a CUDA toolkit; no GPU needed)", file=sys.stderr)
        return 2
    chosen = {k: a for k, a in cases().items() if not argv or k.py_func.__name__ in argv}
    unknown = set(argv) - {k.py_func.__name__ for k in chosen}
    if unknown:
        print(f"no kernel called {sorted(unknown)} in validation.bench.compile_check.cases", file=sys.stderr)
        return 2
    print("| kernel | registers | stack (bytes) | spills (st/ld bytes) | shared (bytes) | block | blocks an SM |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for kernel, args in chosen.items():
        name = kernel.py_func.__name__
        ptx = compile_ptx(kernel, args)
        r = parse_ptxas(assemble(ptx, getattr(kernel, "targetoptions", {}).get("max_registers")))
        tpb = block_size(name)
        fits = f"{blocks_per_sm(r['registers'], tpb, r['shared_bytes'])} ({tpb} threads)" if tpb else "-"
        print(f"| `{name}` | {r['registers']} | {r['stack_bytes']} | {r['spill_stores']}/{r['spill_loads']} | "
              f"{r['shared_bytes']} | {tpb or '-'} | {fits} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
