"""How many instructions the tiled count passes (and the hash walk) spend per partner before its first box test.

    NUMBA_ENABLE_CUDASIM=0 python -m validation.bench.ptx_inner_loop   (no GPU needed: it compiles PTX for sm_90)

Reads the PTX Numba generates for the shared-memory count versions (``kernels/count_tiled.py``)
and counts, in the loop over a tile's partners, the instructions from the loop's head to the first
comparison: the loads of the partner's box and their address arithmetic.  v4 spends most of its
instructions there, because Numba wraps every signed index for Python's negative indexing (a shift,
an and and an add, all in 64 bits, per load); v5 reads the tile through unsigned indices, so the six
loads share one address at fixed offsets.  Also prints the roofline kernel's instructions per test.

The spatial hash's walk (``kernels.spatial_hash``) is counted the same way, per bucket entry: from the
head of the loop over a bucket's entries to the entry's first box comparison.  It indexes the sorted
arrays through unsigned indices for the same reason, so no entry pays for a sign wrap
(``shr.s64 ..., 63``).

PTX is not SASS (ptxas fuses and schedules further), but the counts show where a version's
instructions go without a GPU, which is how v5 was written when no device machine could be had.
Compiling without a GPU takes one trick: ``validation.bench.ptx.compile_without_a_gpu``.
"""

from __future__ import annotations

import os
import re
import sys

from validation.bench.ptx import CC, compile_ptx, compile_without_a_gpu

# the versions that load a partner's whole box before testing it (v2 interleaves its loads with the tests)
KERNELS = {"v3": "count_balanced_tiled_x2", "v4": "count_balanced_tiled_x4", "v5": "count_balanced_tiled_x4_aos"}
INSTRUCTION = re.compile(r"^\s+(@%p\d+\s+)?([a-z][a-z0-9._]*)")
WIDE = re.compile(r"\.(s64|u64|b64)\b")


WALK_METHODS = {"kernels.spatial_hash": "spatial-hash", "kernels.spatial_hash_runs": "spatial-hash-runs"}


def ptx_of(kernel_name: str, module: str = "kernels.count_tiled") -> str:
    import importlib

    from numba import cuda, types
    kernel = getattr(importlib.import_module(module), kernel_name)
    boxes = types.float32[:, :]
    if module == "kernels.roofline":
        sig = (boxes, types.int64, types.int64[:])
    elif module in WALK_METHODS:  # the walk's many arguments: its method's compile example
        from kernels.methods import get
        return compile_ptx(kernel, get(WALK_METHODS[module]).compile_examples()[kernel])
    else:
        sig = (boxes, boxes, types.int64[:], types.int32[:], types.int32[:])
    ptx, _ = cuda.compile_ptx(kernel.py_func, sig, cc=CC)
    return ptx


def instructions(lines: list[str]) -> list[str]:
    out = []
    for line in lines:
        m = INSTRUCTION.match(line)
        if m and not line.strip().startswith("//"):
            out.append(line.strip())
    return out


def before_first_test(ptx: str, anchor: str = "ld.shared.f32") -> list[str]:
    """The instructions from the head of the loop holding the first ``anchor`` (a tiled pass's first shared load;
    for the hash walk, its first box comparison) to the first comparison."""
    lines = ptx.splitlines()
    first = next(k for k, line in enumerate(lines) if anchor in line)
    head = max(k for k in range(first) if lines[k].startswith("$L__BB"))
    end = next(k for k in range(first, len(lines)) if "setp.gtu.f32" in lines[k] or "setp.le.f32" in lines[k])
    return instructions(lines[head + 1:end])


def loads_before_first_branch(ptx: str, anchor: str) -> int:
    """Global loads of the loop block holding the first ``anchor`` (a walk's box comparison) issued before that
    block's first branch: what one round trip to memory fetches for a bucket entry.  A chain of short-circuit
    "and"s branches after each load (1); tests combined with & put an entry's every load before one branch."""
    lines = ptx.splitlines()
    first = next(k for k, line in enumerate(lines) if anchor in line)
    head = max(k for k in range(first) if lines[k].startswith("$L__BB"))
    block = instructions(lines[head + 1:])
    branch = next(k for k, line in enumerate(block) if " bra" in line or line.startswith("bra"))
    return sum("ld.global" in line for line in block[:branch])


SIGN_WRAP = re.compile(r"shr\.s64\s+%rd\d+,\s*%rd\d+,\s*63;")


def per_test_in_roofline(ptx: str) -> float:
    """The roofline's loop: instructions per box test (its tests are six comparisons each)."""
    lines = ptx.splitlines()
    first = next(k for k, line in enumerate(lines) if "setp.le.f32" in line)
    head = max(k for k in range(first) if lines[k].startswith("$L__BB"))
    label = lines[head].rstrip(":")
    back = next(k for k in range(first, len(lines)) if re.search(r"bra\s+" + re.escape(label) + ";", lines[k]))
    body = instructions(lines[head + 1:back + 1])
    return len(body) / (sum("setp.le.f32" in i for i in body) / 6)


def counts_from_a_fresh_interpreter(timeout_s: float = 300) -> tuple[dict, str]:
    """Run this probe in a new Python with the simulator off (PTX needs the real compiler, and a process that
    imported Numba with the simulator on cannot switch); returns its counts and the table it printed."""
    import json
    import subprocess
    from pathlib import Path
    out = subprocess.run([sys.executable, "-m", "validation.bench.ptx_inner_loop", "--json"],
                         cwd=Path(__file__).resolve().parents[2], env=dict(os.environ, NUMBA_ENABLE_CUDASIM="0"),
                         capture_output=True, text=True, timeout=timeout_s)
    if out.returncode != 0:
        raise RuntimeError(f"the PTX probe failed: {out.stderr[-2000:]}")
    table, counts = out.stdout.split("JSON ", 1)
    return json.loads(counts), table


def main(argv=None) -> dict:
    import argparse
    import json
    ap = argparse.ArgumentParser(prog="python -m validation.bench.ptx_inner_loop", description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="print the counts as JSON only")
    args = ap.parse_args(argv)
    try:
        compile_without_a_gpu("NUMBA_ENABLE_CUDASIM=0 python -m validation.bench.ptx_inner_loop")
    except RuntimeError as exc:  # the wrong environment: one line, argparse's exit status
        ap.error(str(exc))
    result = {}
    print("instructions per tile partner before its first box test (PTX, sm_90):")
    print("| version | kernel | instructions | of them 64-bit | shared loads |")
    print("|---|---|---|---|---|")
    for version, name in KERNELS.items():
        pre = before_first_test(ptx_of(name))
        wide = sum(bool(WIDE.search(i)) for i in pre)
        loads = sum("ld.shared" in i for i in pre)
        result[version] = {"kernel": name, "instructions": len(pre), "wide": wide, "shared_loads": loads}
        print(f"| {version} | `{name}` | {len(pre)} | {wide} | {loads} |")
    for key, name, module, anchor in (("walk", "walk_scan_emit", "kernels.spatial_hash", "setp.gtu.f32"),
                                      ("walk_runs", "walk_scan_emit_runs", "kernels.spatial_hash_runs", "setp.le.f32")):
        ptx = ptx_of(name, module)
        walk = before_first_test(ptx, anchor=anchor)
        result[key] = {"kernel": name, "instructions": len(walk), "wide": sum(bool(WIDE.search(i)) for i in walk),
                       "global_loads": sum("ld.global" in i for i in walk),
                       "sign_wraps": sum(bool(SIGN_WRAP.search(i)) for i in walk),
                       "loads_before_branch": loads_before_first_branch(ptx, anchor)}
        print(f"spatial hash walk (`{name}`): {len(walk)} instructions per bucket entry before its first box test "
              f"({result[key]['wide']} of them 64-bit, {result[key]['sign_wraps']} sign wraps); "
              f"{result[key]['loads_before_branch']} of its loads issued before its first branch")
    roof = per_test_in_roofline(ptx_of("aabb_test_peak", "kernels.roofline"))
    result["roofline_per_test"] = roof
    print(f"roofline kernel: {roof:.1f} instructions per box test (6 of them additions standing in for loads)")
    if args.json:
        print("JSON " + json.dumps(result))
    return result


if __name__ == "__main__":
    main()
