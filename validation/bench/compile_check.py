"""Compile every kernel of the ``kernels`` package for a real GPU (sm_90 PTX), without a GPU.

    NUMBA_ENABLE_CUDASIM=0 python -m validation.bench.compile_check

The simulator runs kernels as Python, so it accepts code a GPU compiler rejects (an atomic on a type the
hardware lacks, a math function libdevice does not have, a type that does not unify).  GPU time is
scarce, so this compiles each kernel for compute capability 9.0 from argument types like the ones the
methods pass (``numba.typeof`` of small host arrays: C-contiguous, as device arrays are), and exits 1
naming the kernels that fail.  ``tests/test_compile.py`` runs it in a fresh interpreter.

It also reads each kernel's PTX for float64 arithmetic.  Numba types a bare literal such as ``1.0`` as
float64, so ``rest * (1.0 + stretch)`` on float32 data compiles to float64 on a GPU (half the float32 rate on
an H100, far less on other cards), while the simulator under NumPy 2 keeps float32: the GPU would then run a
different computation from the one the tests checked.  Every kernel must be float32 only, except those in
``FLOAT64_BY_DESIGN``, which must still contain float64 (an entry that no longer does is stale, and shows
that the reading finds what it looks for).
"""

from __future__ import annotations

import sys
import time


# kernels whose float64 arithmetic is on purpose, and why
FLOAT64_BY_DESIGN = {
    "bounds_and_cell_size": "box sides in float64, where the difference of two float32 is exact (spatial_hash)",
    "hash_cells": "cell coordinates from float64 box centres, exact for float32 corners (spatial_hash)",
}


def float64_instructions(ptx: str) -> list[str]:
    """The PTX instructions (not declarations or comments) that work on float64 (``.f64`` in their type)."""
    instructions = [line.strip() for line in ptx.splitlines()]
    # an instruction starts with its opcode or a predicate (@%p); declarations start with '.', labels with '$'
    instructions = [line for line in instructions if line[:1].isalpha() or line.startswith("@")]
    return [line for line in instructions if ".f64" in line]


def cases():
    import numpy as np

    from kernels import bounds, count, count_tiled, emit, hierarchy, roofline, scan, spatial_hash as sh, toi, triangles
    from kernels.cloth import response
    from kernels.cloth import step as cloth
    from kernels.cloth import sweep_tiled as cloth_tiled

    f32 = lambda *s: np.zeros(s, np.float32)  # noqa: E731
    f64 = lambda *s: np.zeros(s, np.float64)  # noqa: E731
    i8 = lambda *s: np.zeros(s, np.int8)  # noqa: E731
    i32 = lambda *s: np.zeros(s, np.int32)  # noqa: E731
    i64 = lambda *s: np.zeros(s, np.int64)  # noqa: E731
    box, pts, rad, status = f32(4, 3), f32(4, 3), f32(4), i64(7)
    csr = (i64(5), i32(1))
    out = (i64(3, 2), f32(3))
    walk = (i32(4, 3), i64(9), i32(4), i32(4, 3), f32(4, 6), i32(4), i32(4), i32(2))
    return {
        bounds.swept_sphere_bounds: (pts, pts, rad, box, box, status),
        count.count_unbalanced: (box, box, *csr, i32(4)),
        count.count_balanced: (box, box, *csr, i32(4)),
        count.count_balanced_mapped: (box, box, i64(4), *csr, i32(4)),
        count.work_per_thread: (True, i64(4)),
        count.list_partners: (True, i64(4, 3)),
        emit.emit_paper: (box, box, pts, pts, rad, *csr, i64(5), True, *out, status),
        emit.emit_direct: (box, box, pts, pts, rad, *csr, i64(5), *out, status),
        emit.emit_direct_mapped: (box, box, pts, pts, rad, i64(4), *csr, i64(5), *out, status),
        count_tiled.count_balanced_tiled: (box, box, *csr, pts, pts, rad, *out, i32(4)),
        count_tiled.emit_balanced_tiled: (box, box, *csr, pts, pts, rad, i64(5), *out, status),
        count_tiled.count_balanced_tiled_x2: (box, box, *csr, i32(4)),
        count_tiled.count_balanced_tiled_x4: (box, box, *csr, i32(4)),
        count_tiled.count_balanced_tiled_x4_aos: (box, box, *csr, i32(4)),
        count_tiled.count_balanced_tiled_x4_split: (box, box, *csr, i32(4)),
        count_tiled.zero_counts: (i32(4),),
        scan.scan_blocks: (i32(4), 4, i64(5), i64(1)),
        scan.add_block_offsets: (i64(5), i64(1)),
        scan.scan_single_pass: (i32(4), 4, i64(5), i64(1), i32(1)),
        scan.scan_single_pass_wide: (i32(4), 4, i64(5), i64(1), i32(1)),
        scan.zero_scan_state: (i64(1), i32(1)),
        sh.reset_frame_counters: (i32(2), i32(256), i32(256), i64(1), i32(1), i64(1), i32(1)),
        sh.bounds_and_cell_size: (pts, pts, rad, box, box, status, i32(2), i32(256), i32(256), f64(2), i32(8)),
        sh.hash_cells: (box, box, f64(2), i32(4, 3), i32(4), i32(4), i32(8), i32(4), i32(2)),
        sh.scatter_to_buckets: (i32(4), i32(4), i64(9), i32(4, 3), box, box, i32(4), i32(4, 3), f32(4, 6)),
        sh.walk_scan_emit: (box, box, *walk, *csr, pts, pts, rad, i32(4), i64(5), *out, status, i64(1), i32(1)),
        sh.walk_scan_emit_layers: (box, box, *walk, *csr, pts, pts, rad, i32(4), i64(5), *out, status, i64(1),
                                   i32(1)),
        sh.walk_scan_emit_rows: (box, box, *walk, *csr, pts, pts, rad, i32(4), i64(5), *out, status, i64(1),
                                 i32(1)),
        hierarchy.flag_colliding: (box, box, *csr, box, box, i64(3, 2), i64(4), 1, 0, 1, i8(4)),
        hierarchy.refit_level: (box, box, i64(3, 2), i64(4), 1),
        hierarchy.scatter_flagged: (i8(4), i64(5), i64(4)),
        hierarchy.copy_leaves: (box, box, box, box),
        hierarchy.gather_particles: (i64(2), pts, pts, box, box, rad, f32(2, 3), f32(2, 3), f32(2, 3), f32(2, 3),
                                     f32(2)),
        triangles.swept_triangle_bounds: (pts, pts, i32(2, 3), np.float32(0.1), f32(2, 3), f32(2, 3)),
        triangles.count_triangles_balanced: (f32(2, 3), f32(2, 3), i32(2, 3), i32(2)),
        triangles.emit_triangles_direct: (f32(2, 3), f32(2, 3), i32(2, 3), i64(3), i64(1, 2)),
        roofline.aabb_test_peak: (f32(4, 6), 8, i64(4)),
        roofline.touch_one: (f32(1),),
        roofline.touch_twelve: tuple(f32(1) for _ in range(12)),
        toi.toi_kernel: (f32(4, 3), f32(4, 3), np.float32(0.1), f32(4)),
        cloth.predict: (pts, pts, i64(5), i32(8), f32(8), f32(8), f32(8), rad, np.float32(0), np.float32(0),
                        np.float32(-9.8), np.float32(1e-3),
                        np.float32(0.002), i32(4), pts, f32(1, 3, 4), pts, pts, pts),
        cloth.strain_limit_color: (pts, i32(2, 2), f32(2), np.float32(0.07), np.float32(1.0), rad),
        cloth.tether_limit: (pts, i32(4), f32(4), np.float32(0.1)),
        cloth.copy_points: (pts, pts),
        cloth_tiled.sweep_tiled: (pts, pts, 2, 2, rad, f32(8), f32(8, 2), 4, 2, i32(4), f32(4), np.float32(0.0),
                                  f32(4, 6), pts, True, f32(4, 6), pts, True),
        cloth.commit: (pts, pts, np.float32(400.0), pts, pts),
        cloth.max_strain: (pts, i32(2, 2), f32(2), i64(4), 2),
        cloth.publish_stats: (i64(4), i64(4)),
        response.project_contacts: (pts, pts, i64(3, 2), i64(5), rad, rad, f32(4, 6), pts),
        response.apply_projection: (pts, f32(4, 6), pts),
        response.freeze_colliding: (pts, i64(3, 2), f32(3), i64(5), rad, rad, i8(4)),
        response.apply_freeze: (pts, pts, i8(4), i64(4), 0),
        response.count_end_overlaps: (pts, pts, i64(3, 2), i64(5), rad, i64(4), 1),
    }


def uncovered_kernels(covered) -> list[str]:
    """Kernels (``@cuda.jit``, not device functions) of the ``kernels`` package that ``cases`` leaves out."""
    import importlib
    import pkgutil

    import kernels

    names = set()
    for info in pkgutil.walk_packages(kernels.__path__, "kernels."):
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            options = getattr(obj, "targetoptions", None)
            if (options is not None and not options.get("device") and hasattr(obj, "py_func")
                    and obj.py_func.__module__ == info.name):
                names.add(f"{info.name}.{name}")
    return sorted(names - {f"{k.py_func.__module__}.{k.py_func.__name__}" for k in covered})


def main() -> int:
    from validation.bench.ptx_inner_loop import _compile_without_a_gpu

    try:
        _compile_without_a_gpu()
    except RuntimeError as exc:
        print(exc, file=sys.stderr)
        return 2
    import numba
    from numba import cuda

    failed = []
    for name in uncovered_kernels(cases()):  # a new kernel must be compiled here too
        failed.append(name)
        print(f"FAILED {name}: a kernel that validation.bench.compile_check.cases does not compile (add its arguments)")
    for kernel, args in cases().items():
        name = kernel.py_func.__name__
        t = time.perf_counter()
        try:
            ptx, _ = cuda.compile_ptx(kernel.py_func, tuple(numba.typeof(a) for a in args), cc=(9, 0))
        except Exception as exc:  # report every kernel, not just the first
            failed.append(name)
            print(f"FAILED {name}: {type(exc).__name__}: {str(exc).splitlines()[0][:300]}")
            continue
        wide = float64_instructions(ptx)
        if wide and name not in FLOAT64_BY_DESIGN:
            failed.append(name)
            print(f"FAILED {name}: {len(wide)} float64 instructions, e.g. '{wide[0]}' (a bare float literal? use "
                  f"np.float32 constants, or add it to FLOAT64_BY_DESIGN with the reason)")
            continue
        if not wide and name in FLOAT64_BY_DESIGN:
            failed.append(name)
            print(f"FAILED {name}: listed in FLOAT64_BY_DESIGN but has no float64 instruction (a stale entry)")
            continue
        print(f"ok {name} ({time.perf_counter() - t:.1f} s{', float64 by design' if wide else ''})")
    print(f"{len(failed)} of {len(cases())} kernels failed to compile for sm_90 as float32 "
          f"({', '.join(failed)})" if failed else
          f"all {len(cases())} kernels compile for sm_90, float32 only but {len(FLOAT64_BY_DESIGN)} by design")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
